"""Skin layouts as data: every taxel with its body, position, outward normal, patch and segment.

A layout is a YAML file (``plant/data/layouts/<name>.yaml`` for the built-ins, any path for a
user's own). Each taxel carries a frame ``(t1, t2, n)`` in its body frame: ``n`` the outward unit
normal, ``t1`` the first shear axis (tangent, along the finger toward the tip where that is
defined), ``t2 = n x t1``. A reading is ``(s1, s2, f_n)``: shear along t1 and t2 and the pressing
normal force, newtons; the force the object applies to the hand there is ``s1 t1 + s2 t2 - f_n n``.

Built-in layouts (regenerate the YAML with ``python -m plant.skin_layout``):

- ``paper-384``: the paper's hand. 4 fingertips x 24 (a 4 x 6 grid of latitude x longitude on
  the 12 mm tip sphere, 4.7 mm arc pitch), 11 phalanx patches x 16 (4 x 4 at 4.7 mm on the pad
  face of the link boxes: PP1 and PP2 on the proximal link and MP on the middle link of index,
  middle and ring; PP1 on link_14 and MP on link_15 of the thumb), 7 palm patches x 16.
- ``xela-368``: a current XELA kit. 4 fingertips x 30 (a 6 x 6 grid on the tip sphere with six
  corner cells cut), the same 11 phalanx patches, 3 palm patches x 24 (4 x 6).
"""

import hashlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np
import yaml

from plant import allegro_figures as fig
from plant.jsonio import write_text_atomic
from plant.config import MAX_LAYOUT_BYTES, ConfigError, parse_typed, read_yaml_text
from plant.hand_geometry import signed_distances_on_hand

LAYOUT_DIR = Path(__file__).resolve().parent / "data" / "layouts"
SEGMENTS = ("DP", "MP", "PP2", "PP1", "palm")
FINGER_NAMES = fig.FINGERS + ("palm",)
PITCH = 0.0047  # m, uSkin flat-patch pitch


@dataclass(frozen=True)
class Taxel:
    id: int
    body: str
    position: Tuple[float, float, float]  # m, body frame
    normal: Tuple[float, float, float]  # outward unit normal, body frame
    tangent: Tuple[float, float, float]  # first shear axis t1, body frame
    patch: str
    finger: str
    segment: str


@dataclass
class SkinLayout:
    """An ordered list of taxels; arrays are views for vectorised use."""

    name: str
    taxels: List[Taxel]
    description: str = ""
    source: str = ""
    bodies: np.ndarray = field(init=False, repr=False)
    positions: np.ndarray = field(init=False, repr=False)
    normals: np.ndarray = field(init=False, repr=False)
    frames: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.bodies = np.array([t.body for t in self.taxels])
        self.positions = np.array([t.position for t in self.taxels], dtype=float).reshape(-1, 3)
        self.normals = np.array([t.normal for t in self.taxels], dtype=float).reshape(-1, 3)
        t1 = np.array([t.tangent for t in self.taxels], dtype=float).reshape(-1, 3)
        t2 = np.cross(self.normals, t1)
        # R_BT: columns t1, t2, n
        self.frames = np.stack([t1, t2, self.normals], axis=2)
        self.fingers = np.array([t.finger for t in self.taxels])
        self.segments = np.array([t.segment for t in self.taxels])
        self.patches = np.array([t.patch for t in self.taxels])

    @property
    def num_taxels(self) -> int:
        return len(self.taxels)

    @property
    def num_values(self) -> int:
        return 3 * len(self.taxels)

    @property
    def body_names(self) -> List[str]:
        return list(dict.fromkeys(self.bodies.tolist()))

    @property
    def fingerprint(self) -> str:
        """Hash of the geometry (ids, bodies, positions and normals to 1 um)."""
        digest = hashlib.sha256()
        for t in self.taxels:
            digest.update(f"{t.id}|{t.body}|{t.segment}|".encode())
            digest.update(np.round(np.array(t.position) * 1e6).astype(np.int64).tobytes())
            digest.update(np.round(np.array(t.normal) * 1e6).astype(np.int64).tobytes())
        return digest.hexdigest()[:16]

    def counts(self, attribute: str = "segments") -> Dict[str, int]:
        values, counts = np.unique(getattr(self, attribute), return_counts=True)
        return {str(v): int(c) for v, c in zip(values, counts)}

    def summary(self) -> dict:
        return {
            "layout": self.name,
            "taxels": self.num_taxels,
            "values": self.num_values,
            "fingerprint": self.fingerprint,
            "segments": self.counts("segments"),
            "fingers": self.counts("fingers"),
            "patches": len(set(self.patches.tolist())),
        }

    def to_yaml(self) -> str:
        def r(v):
            return [round(float(x), 7) for x in v]

        doc = {
            "name": self.name,
            "description": self.description,
            "taxels": [
                {"id": t.id, "body": t.body, "position": r(t.position), "normal": r(t.normal),
                 "tangent": r(t.tangent), "patch": t.patch, "finger": t.finger, "segment": t.segment}
                for t in self.taxels
            ],
        }
        return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=200)


# ----------------------------------------------------------------------------- loading


def available_layouts() -> List[str]:
    return sorted(p.stem for p in LAYOUT_DIR.glob("*.yaml"))


def _vector(value, source: str, key: str) -> np.ndarray:
    if len(value) != 3:
        raise ConfigError(source, key, f"expected a list of 3 numbers, got {value!r}")
    out = np.array(value, dtype=float)
    if not np.all(np.isfinite(out)):
        raise ConfigError(source, key, f"expected finite numbers, got {value!r}")
    return out


_BODIES = tuple(link.name for link in fig.LINKS)


@dataclass
class TaxelEntry:
    """One taxel as written in a layout YAML (the module docstring); ``tangent`` may be left out."""

    id: int = -1
    body: str = ""
    position: List[float] = field(default_factory=list)
    normal: List[float] = field(default_factory=list)
    tangent: List[float] = field(default_factory=list)
    patch: str = ""
    finger: str = ""
    segment: str = ""


@dataclass
class LayoutFile:
    name: str = ""
    description: str = ""
    taxels: List[TaxelEntry] = field(default_factory=list)


def _taxel_of(i: int, item: TaxelEntry, source: str) -> Taxel:
    """The checked taxel ``i`` of a layout file."""
    key = f"taxels[{i}]"
    if item.id != i:
        raise ConfigError(source, f"{key}.id", f"ids must run 0..N-1 in order; expected {i}, got {item.id!r}")
    if item.body not in _BODIES:
        raise ConfigError(source, f"{key}.body", f"unknown body {item.body!r}; known: {', '.join(_BODIES)}")
    if item.finger not in FINGER_NAMES:
        raise ConfigError(source, f"{key}.finger", f"unknown finger {item.finger!r}; known: {', '.join(FINGER_NAMES)}")
    if fig.finger_of_link(item.body) != item.finger:
        raise ConfigError(source, f"{key}.finger", f"{item.finger!r} does not own body {item.body!r}")
    if item.segment not in SEGMENTS:
        raise ConfigError(source, f"{key}.segment", f"unknown segment {item.segment!r}; known: {', '.join(SEGMENTS)}")
    if not item.patch:
        raise ConfigError(source, f"{key}.patch", "missing")
    position = _vector(item.position, source, f"{key}.position")
    normal = _vector(item.normal, source, f"{key}.normal")
    if abs(np.linalg.norm(normal) - 1.0) > 1e-3:
        raise ConfigError(source, f"{key}.normal", f"expected a unit vector, got {item.normal!r}")
    normal = normal / np.linalg.norm(normal)
    tangent = _vector(item.tangent, source, f"{key}.tangent") if item.tangent else _default_tangent(normal)
    tangent = tangent - normal * (tangent @ normal)
    if np.linalg.norm(tangent) < 1e-6:
        raise ConfigError(source, f"{key}.tangent", f"parallel to the normal: {item.tangent!r}")
    tangent /= np.linalg.norm(tangent)
    return Taxel(i, item.body, tuple(position), tuple(normal), tuple(tangent), item.patch, item.finger, item.segment)


def parse_layout(text: str, source: str) -> SkinLayout:
    """Build a layout from layout YAML ``text`` (:class:`LayoutFile`), validating every field."""
    doc = parse_typed(text, LayoutFile, source, max_bytes=MAX_LAYOUT_BYTES)
    if not doc.name:
        raise ConfigError(source, "name", f"expected a non-empty string, got {doc.name!r}")
    if not doc.taxels:
        raise ConfigError(source, "taxels", f"expected a non-empty list, got {doc.taxels!r}")
    taxels = [_taxel_of(i, item, source) for i, item in enumerate(doc.taxels)]
    return SkinLayout(name=doc.name, taxels=taxels, description=doc.description, source=source)


def load_layout(name_or_path: str | Path, check_surface: bool = True) -> SkinLayout:
    """A built-in layout by name (``paper-384``, ``xela-368``) or a layout YAML file.

    With ``check_surface`` every taxel is checked to lie on its body's collision surface
    (|signed distance| < 0.5 mm) with its normal outward (see :func:`check_on_hand`).
    """
    text = str(name_or_path)
    builtin = LAYOUT_DIR / f"{text}.yaml"
    if builtin.is_file() and not text.endswith(".yaml"):
        path = builtin
    else:
        path = Path(text)
        if not path.is_file():
            raise ConfigError(text, "", f"no such skin layout; built-in layouts: {', '.join(available_layouts())}")
    return _load_cached(str(path.resolve()), path.stat().st_mtime, check_surface)


@lru_cache(maxsize=16)
def _load_cached(path: str, mtime: float, check_surface: bool) -> SkinLayout:
    layout = parse_layout(read_yaml_text(path, MAX_LAYOUT_BYTES), path)
    if check_surface:
        check_on_hand(layout)
    return layout


def check_on_hand(layout: SkinLayout, tolerance: float = 5e-4) -> None:
    """Check each taxel against the hand's collision geometry with Drake's signed distance.

    At the hand's default (straight) posture, a taxel must lie within ``tolerance`` of its own
    body's collision surface, with the surface's outward gradient within 25 degrees of the
    taxel normal, and must not be buried inside another body's geometry.
    """

    own, grad, other, other_name = signed_distances_on_hand(layout)
    for k, t in enumerate(layout.taxels):
        where = f"taxels[{k}]"
        if abs(own[k]) > tolerance:
            raise ConfigError(layout.source or layout.name, f"{where}.position",
                              f"taxel {k} on {t.body} is {own[k] * 1e3:.2f} mm from that body's collision "
                              f"surface (tolerance {tolerance * 1e3:.1f} mm); got {list(t.position)}")
        if grad[k] @ np.array(t.normal) < np.cos(np.radians(25)):
            raise ConfigError(layout.source or layout.name, f"{where}.normal",
                              f"taxel {k} normal {list(t.normal)} does not point out of {t.body}'s surface "
                              f"(outward direction {np.round(grad[k], 3).tolist()})")
        if other[k] < -tolerance:
            raise ConfigError(layout.source or layout.name, f"{where}.position",
                              f"taxel {k} on {t.body} lies {-other[k] * 1e3:.2f} mm inside {other_name[k]}")


# ----------------------------------------------------------------------------- built-ins


def _default_tangent(normal: np.ndarray) -> np.ndarray:
    z = np.array([0.0, 0.0, 1.0])
    t = z - normal * (z @ normal)
    if np.linalg.norm(t) < 1e-6:
        t = np.array([1.0, 0.0, 0.0]) - normal * normal[0]
    return t / np.linalg.norm(t)


def _flat_patch(body: str, centre: Sequence[float], rows: int, cols: int, patch: str,
                finger: str, segment: str) -> List[dict]:
    """A rows x cols grid on the +x pad face: rows along +z (toward the tip), cols along y."""
    out = []
    cy, cz = centre[1], centre[2]
    for r in range(rows):
        for c in range(cols):
            z = cz + (r - (rows - 1) / 2) * PITCH
            y = cy + ((cols - 1) / 2 - c) * PITCH
            out.append(dict(body=body, position=(centre[0], y, z), normal=(1.0, 0.0, 0.0),
                            tangent=(0.0, 0.0, 1.0), patch=patch, finger=finger, segment=segment))
    return out


def _tip_patch(body: str, finger: str, latitudes_deg, longitudes_deg, cut=()) -> List[dict]:
    """Taxels on the fingertip sphere at (latitude toward the tip +z, longitude from +x)."""
    radius = fig.link(body).size[0]
    out = []
    for r, lat in enumerate(latitudes_deg):
        for c, lon in enumerate(longitudes_deg):
            if (r, c) in cut:
                continue
            a, b = np.radians(lat), np.radians(lon)
            n = np.array([np.cos(a) * np.cos(b), np.cos(a) * np.sin(b), np.sin(a)])
            out.append(dict(body=body, position=tuple(radius * n), normal=tuple(n),
                            tangent=tuple(_default_tangent(n)), patch=f"{finger}_DP",
                            finger=finger, segment="DP"))
    return out


_X_PAD = fig.LINKS[1].size[0] / 2  # finger pad face, x = +9.8 mm
_X_PALM = fig.link("palm_link").origin[0] + fig.link("palm_link").size[0] / 2  # +11.1 mm

_PHALANX_PATCHES = (
    # finger, body, segment, centre z along the link
    ("index", "link_1", "PP1", 0.0135), ("index", "link_1", "PP2", 0.0405), ("index", "link_2", "MP", 0.0192),
    ("middle", "link_5", "PP1", 0.0135), ("middle", "link_5", "PP2", 0.0405), ("middle", "link_6", "MP", 0.0192),
    ("ring", "link_9", "PP1", 0.0135), ("ring", "link_9", "PP2", 0.0405), ("ring", "link_10", "MP", 0.0192),
    ("thumb", "link_14", "PP1", 0.0257), ("thumb", "link_15", "MP", 0.0200),
)


def _phalanges() -> List[dict]:
    out = []
    for finger, body, segment, z in _PHALANX_PATCHES:
        out += _flat_patch(body, (_X_PAD, 0.0, z), 4, 4, f"{finger}_{segment}", finger, segment)
    return out


def _paper_384() -> List[dict]:
    lat = [5.0 + 22.4 * i for i in range(4)]
    lon = [-56.0, -33.6, -11.2, 11.2, 33.6, 56.0]
    out = []
    for finger, body in zip(fig.FINGERS, fig.FINGERTIP_LINKS):
        out += _tip_patch(body, finger, lat, lon)
    out += _phalanges()
    palm_centres = [(-0.016, 0.0435), (-0.016, 0.0), (-0.016, -0.0435),
                    (-0.040, 0.0435), (-0.040, 0.0), (-0.040, -0.0435), (-0.066, -0.030)]
    for i, (z, y) in enumerate(palm_centres):
        out += _flat_patch("palm_link", (_X_PALM, y, z), 4, 4, f"palm_{i}", "palm", "palm")
    return out


def _xela_368() -> List[dict]:
    lat = [2.0 + 16.0 * i for i in range(6)]
    lon = [-60.0, -36.0, -12.0, 12.0, 36.0, 60.0]
    cut = {(0, 0), (0, 5), (5, 0), (5, 5), (5, 1), (5, 4)}
    out = []
    for finger, body in zip(fig.FINGERS, fig.FINGERTIP_LINKS):
        out += _tip_patch(body, finger, lat, lon, cut)
    out += _phalanges()
    for i, y in enumerate((0.0370, 0.0, -0.0370)):
        out += _flat_patch("palm_link", (_X_PALM, y, -0.035), 6, 4, f"palm_{i}", "palm", "palm")
    return out


BUILTIN_GENERATORS = {
    "paper-384": (_paper_384, "The paper's uSkin hand: 4 x 24 fingertip, 11 x 16 phalanx, 7 x 16 palm taxels."),
    "xela-368": (_xela_368, "A current XELA Allegro kit: 4 x 30 fingertip, 11 x 16 phalanx, 3 x 24 palm taxels."),
}


def generate_builtin(name: str) -> SkinLayout:
    generator, description = BUILTIN_GENERATORS[name]
    items = generator()
    doc = {"name": name, "description": description,
           "taxels": [{"id": i, **{k: ([float(x) for x in v] if isinstance(v, (tuple, list, np.ndarray)) else v)
                                   for k, v in item.items()}} for i, item in enumerate(items)]}
    return parse_layout(yaml.safe_dump(doc, sort_keys=False), f"<generated {name}>")


def write_builtins(directory: Path = LAYOUT_DIR) -> List[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in BUILTIN_GENERATORS:
        path = directory / f"{name}.yaml"
        write_text_atomic(path, "# Generated by `python -m plant.skin_layout`; copy and edit for your own kit.\n"
                          + generate_builtin(name).to_yaml())
        paths.append(path)
    return paths


if __name__ == "__main__":
    for written in write_builtins():
        print(written)
