"""TactileSkin: the plant's contact results as 3-axis force per taxel, sampled at the skin rate.

Every contact force acting on a skinned hand body is split over that body's taxels by a
Gaussian spread of the silicone layer. For a contact at point ``p`` (body frame) carrying force
``f`` (on the hand),

    w_k = exp(-|p - p_k|^2 / (2 sigma^2))   for taxels k on the body with |p - p_k| < r_cut
    f_k = f * w_k / sum_j w_j

so ``sum_k f_k = f`` exactly: the force on each body is conserved. Contacts farther than
``r_cut`` from every taxel of the body (the back of a link, a gap between patches) are not
sensed; their force is reported on the ``unsensed_force`` output. Point contacts contribute
one point each. A hydroelastic contact surface larger than ``face_detail_area`` is split by
face, in proportion to pressure x area, before the spread; a smaller one (a fingertip patch:
< 1 cm^2 by default) is one point at its area centroid whose spread is widened by the patch's
own extent, the variance of a uniform disc of area A added per axis:

    sigma_m^2 = sigma^2 + A / (4 pi)

(the convolution of the patch with the kernel has that variance). Its force and centroid are
exact, its shape is taken as round; the reason is cost: Drake exposes polygon surfaces face by
face, ~2 us of Python per face, which made the skin cost ~20 % of the step time; a small patch
costs 3 calls in all. ``face_detail_area = 0`` splits every surface by face. A taxel reads its force in its own frame as
``(s1, s2, f_n) = (f_k . t1, f_k . t2, -f_k . n)``: shear along t1, t2 and the pressing normal
force (positive when pushed into the skin), newtons.
"""


import math
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex as _BodyIndex
from pydrake.systems.framework import LeafSystem

from plant.config import bounded


@dataclass
class SkinConfig:
    """Sampling and sensor model of the skin (noise, bias and saturation off by default)."""

    rate: float = bounded(100.0, 1.0, 1000.0, "Hz")
    sigma: float = bounded(0.003, 0.0, 0.02, "m", low_open=True)  # spread of a contact over neighbouring taxels
    face_detail_area: float = bounded(1e-4, 0.0, 1e-2, "m^2")  # contact surfaces above this are split face by face (0: all)
    cutoff: float = bounded(0.0075, 0.0, 0.05, "m", low_open=True)  # beyond this distance from every taxel a contact is not sensed
    noise_std: float = bounded(0.0, 0.0, 10.0, "N")  # white noise per axis and sample
    bias_std: float = bounded(0.0, 0.0, 10.0, "N")  # constant offset per axis drawn once per run
    saturation: float = bounded(0.0, 0.0, 1000.0, "N")  # clip per axis (0: none)
    seed: int = bounded(0, 0, 2**32 - 1)


def spread_over_taxels(points: np.ndarray, forces: np.ndarray, taxel_positions: np.ndarray,
                       sigma, cutoff: float, point_body: np.ndarray | None = None,
                       taxel_body: np.ndarray | None = None,
                       taxel_sq_norms: np.ndarray | None = None) -> Tuple[np.ndarray, np.ndarray]:
    """Split forces (M,3) at points (M,3) over taxels (K,3), all in body frames.

    With ``point_body`` (M,) and ``taxel_body`` (K,) a contact only reaches taxels of its own
    body. ``sigma`` is one width or one per
    point (M,). ``taxel_sq_norms`` (K,) may hold
    ``|p_k|^2`` precomputed. Returns (taxel forces (K,3), mask (M,) of the contacts no taxel sensed).
    """
    if taxel_sq_norms is None:
        taxel_sq_norms = (taxel_positions * taxel_positions).sum(1)
    p2 = np.add.reduce(points * points, axis=1)  # |p|^2: ndarray.sum's ufunc without its Python wrapper
    d2 = p2[:, None] + taxel_sq_norms[None, :] - 2.0 * points @ taxel_positions.T  # (M, K)
    near = d2 >= cutoff * cutoff  # far: beyond the cutoff or on another body; the kernel only where near
    if point_body is not None:
        near |= point_body[:, None] != taxel_body[None, :]
    np.logical_not(near, out=near)
    scale = -0.5 / np.square(np.asarray(sigma, dtype=float))
    w = np.zeros_like(d2)
    np.multiply(d2, scale if scale.ndim == 0 else scale[:, None], out=w, where=near)
    np.exp(w, out=w, where=near)
    total = np.add.reduce(w, axis=1)
    sensed = total > 0
    np.divide(w, total[:, None], out=w, where=sensed[:, None])
    return w.T @ forces, ~sensed


def to_taxel_frames(taxel_forces_B: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(K,3) forces on the hand in the body frame -> (K,3) readings (s1, s2, f_n)."""
    local = np.matmul(taxel_forces_B[:, None, :], frames)[:, 0, :]  # (R_BT^T f)^T = f^T R_BT
    local[:, 2] *= -1.0
    return local


def from_taxel_frames(readings: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_taxel_frames`: readings (K,3) -> forces on the hand, body frame."""
    local = np.array(readings, dtype=float).reshape(-1, 3).copy()
    local[:, 2] *= -1.0
    return np.einsum("kij,kj->ki", frames, local)


class TactileSkin(LeafSystem):
    """Drake system: ``contact_results`` and ``body_poses`` in, ``tactile`` (3N) out.

    Output ``tactile`` holds the last sample (discrete state updated at ``config.rate``);
    ``unsensed_force`` (3 per skinned body, world frame) holds force that reached a skinned
    body away from its taxels at the last sample; ``unsensed_external_force`` the part of it
    from contacts with anything but the hand itself (the object, the desk), without the hand's
    self-contacts (measured: the thumb's middle link pressing the palm with 22 N).
    """

    def __init__(self, plant, layout, config: SkinConfig | None = None, hand_model=None):
        super().__init__()
        self._config = config or SkinConfig()
        self._layout = layout
        self._frames = layout.frames
        self._body_taxels: Dict[int, np.ndarray] = {}
        self._body_order: List[int] = []
        for name in layout.body_names:
            body = plant.GetBodyByName(name, hand_model) if hand_model is not None else plant.GetBodyByName(name)
            index = int(body.index())
            self._body_taxels[index] = np.flatnonzero(layout.bodies == name)
            self._body_order.append(index)
        self._body_slot = {b: i for i, b in enumerate(self._body_order)}
        self._taxel_slot = np.empty(layout.num_taxels, dtype=int)
        for b, taxels in self._body_taxels.items():
            self._taxel_slot[taxels] = self._body_slot[b]
        self._slot_taxels = [self._body_taxels[b] for b in self._body_order]
        self._sq_norms = (layout.positions * layout.positions).sum(1)
        self._touched_cache: Dict[tuple, tuple] = {}
        self._body_of_geometry = {
            geometry: index for index in self._body_order
            for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(_BodyIndex(index)))}
        # the hand's own bodies (all of hand_model's, else the skinned ones): a contact between
        # two of them is the hand touching itself, not the object or the desk
        hand_bodies = ([int(b) for b in plant.GetBodyIndices(hand_model)] if hand_model is not None
                       else list(self._body_order))
        self._hand_bodies = set(hand_bodies)
        self._hand_geometries = {geometry for index in hand_bodies
                                 for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(_BodyIndex(index)))}
        n = layout.num_values
        self._rng = np.random.default_rng(self._config.seed)
        self._bias = self._rng.normal(0.0, self._config.bias_std, n) if self._config.bias_std > 0 else np.zeros(n)
        self._contacts = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self._tactile_state = self.DeclareDiscreteState(n)
        self._unsensed_state = self.DeclareDiscreteState(3 * len(self._body_order))
        self._unsensed_external_state = self.DeclareDiscreteState(3 * len(self._body_order))
        period = 1.0 / self._config.rate
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        # state output ports: the sample is copied out in C++, no Python call per evaluation
        self.DeclareStateOutputPort("tactile", self._tactile_state)
        self.DeclareStateOutputPort("unsensed_force", self._unsensed_state)
        self.DeclareStateOutputPort("unsensed_external_force", self._unsensed_external_state)

    @property
    def layout(self):
        return self._layout

    # ------------------------------------------------------------------ contact gathering
    def _gather(self, results: ContactResults):
        """Contacts on skinned bodies as lists of chunks: world points (M,3), forces on the body
        (M,3), spread widths (M,), the body slot of each chunk and whether its partner is outside
        the hand (the object, the desk)."""
        points, forces, widths, slots, external = [], [], [], [], []
        hand_bodies, hand_geometries = self._hand_bodies, self._hand_geometries
        slot_of = self._body_slot
        sigma, detail = self._config.sigma, self._config.face_detail_area
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            f_B = np.asarray(info.contact_force())  # on body B
            body_a, body_b = int(info.bodyA_index()), int(info.bodyB_index())
            for body, f, partner in ((body_a, -f_B, body_b), (body_b, f_B, body_a)):
                slot = slot_of.get(body)
                if slot is not None:
                    points.append(np.asarray(info.contact_point()).reshape(1, 3))
                    forces.append(f.reshape(1, 3))
                    widths.append(np.array([sigma]))
                    slots.append(slot)
                    external.append(partner not in hand_bodies)
        body_of_geometry = self._body_of_geometry
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            id_M, id_N = surface.id_M(), surface.id_N()
            body_A = body_of_geometry.get(id_M)
            body_B = body_of_geometry.get(id_N)
            if body_A is None and body_B is None:  # e.g. object on the desk
                continue
            f_A = np.asarray(info.F_Ac_W().translational())
            area = surface.total_area()
            if area <= detail:  # one point, widened by the patch (module docstring)
                where = np.asarray(surface.centroid()).reshape(1, 3)
                share = f_A.reshape(1, 3)
                width = np.array([math.sqrt(sigma * sigma + area / (4.0 * math.pi))])
            else:
                where, weights = _face_centroids_and_weights(surface)
                total = np.add.reduce(weights)
                if total <= 0:
                    continue
                share = weights[:, None] * (f_A / total)
                width = np.empty(len(where))
                width.fill(sigma)
            for body, sign, partner in ((body_A, 1.0, id_N), (body_B, -1.0, id_M)):
                if body is not None:
                    points.append(where)
                    forces.append(share if sign > 0 else -share)
                    widths.append(width)
                    slots.append(slot_of[body])
                    external.append(partner not in hand_geometries)
        return points, forces, widths, slots, external

    # ------------------------------------------------------------------ events
    def compute(self, results: ContactResults, poses) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tactile readings (N,3), unsensed forces (bodies,3) in the world frame, the part of
        them from contacts outside the hand (bodies,3)).

        Contacts go to their body's frame and are spread (:func:`spread_over_taxels`, one call)
        over the taxels of the touched bodies, each reaching only its own body's taxels."""
        readings = np.zeros((self._layout.num_taxels, 3))
        unsensed = np.zeros((len(self._body_order), 3))
        unsensed_external = np.zeros((len(self._body_order), 3))
        points, forces, widths, slots, external = self._gather(results)
        if not points:
            return readings, unsensed, unsensed_external
        points_W, forces_W, width = np.concatenate(points), np.concatenate(forces), np.concatenate(widths)
        counts = [len(p) for p in points]
        slot = np.array(slots).repeat(counts)
        present = tuple(sorted(set(slots)))
        R_BW = np.empty((len(present), 3, 3))
        p_WB = np.empty((len(present), 3))
        row = np.empty(len(self._body_order), dtype=int)
        for i, k in enumerate(present):
            X = poses[self._body_order[k]].GetAsMatrix34()  # [R_WB | p_WB]
            R_BW[i], p_WB[i], row[k] = X[:, :3].T, X[:, 3], i
        r = row[slot]
        points_B = np.matmul(R_BW[r], (points_W - p_WB[r])[:, :, None])[:, :, 0]
        forces_B = np.matmul(R_BW[r], forces_W[:, :, None])[:, :, 0]
        taxels, positions, taxel_slot, sq_norms, frames = self._touched(present)
        taxel_forces, lost = spread_over_taxels(points_B, forces_B, positions, width, self._config.cutoff, slot,
                                                taxel_slot, sq_norms)
        readings[taxels] = to_taxel_frames(taxel_forces, frames)
        if np.logical_or.reduce(lost):
            np.add.at(unsensed, slot[lost], forces_W[lost])
            outside = lost & np.array(external, dtype=bool).repeat(counts)
            np.add.at(unsensed_external, slot[outside], forces_W[outside])
        return readings, unsensed, unsensed_external

    def _touched(self, present: tuple):
        """The taxels of the touched bodies (slots ``present``, in order) and their positions,
        body slots, squared norms and frames; made once per set of bodies (a few dozen sets)."""
        hit = self._touched_cache.get(present)
        if hit is None:
            taxels = np.concatenate([self._slot_taxels[k] for k in present])
            hit = (taxels, self._layout.positions[taxels], self._taxel_slot[taxels], self._sq_norms[taxels],
                   self._frames[taxels])
            if len(self._touched_cache) < 256:
                self._touched_cache[present] = hit
        return hit

    def _update(self, context, discrete_state):
        readings, unsensed, unsensed_external = self.compute(self._contacts.Eval(context), self._poses.Eval(context))
        values = readings.reshape(-1)
        c = self._config
        if c.noise_std > 0 or c.bias_std > 0 or c.saturation > 0:
            values = values + self._bias
            if c.noise_std > 0:
                values = values + self._rng.normal(0.0, c.noise_std, values.shape)
            if c.saturation > 0:
                values = np.clip(values, -c.saturation, c.saturation)
        discrete_state.set_value(self._tactile_state, values)
        discrete_state.set_value(self._unsensed_state, unsensed.reshape(-1))
        discrete_state.set_value(self._unsensed_external_state, unsensed_external.reshape(-1))


def _face_centroids_and_weights(surface) -> Tuple[np.ndarray, np.ndarray]:
    """Face centroids (M,3) and pressure x area weights (M,) of a hydroelastic contact surface."""
    if surface.is_triangle():
        mesh, field = surface.tri_mesh_W(), surface.tri_e_MN()
    else:
        mesh, field = surface.poly_mesh_W(), surface.poly_e_MN()
    faces = range(mesh.num_elements())
    centroid, area, pressure = mesh.element_centroid, mesh.area, field.EvaluateCartesian
    points = [centroid(f) for f in faces]
    weights = [pressure(f, p) * area(f) for f, p in zip(faces, points)]
    return np.array(points).reshape(-1, 3), np.maximum(np.array(weights), 0.0)
