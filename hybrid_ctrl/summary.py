"""The episode summary, one module for sim and hardware runs.

Every run reports what both stations measure: the object and its labels, the controller, the
real-time factor, the skin's peak and final total normal force (sum of the taxel normals, N)
and hardest taxel, the safety filter's figures against the total limit of the row it reports
in force (:func:`safety_summary`; with the filter off, the row it would use), the policy's
(:func:`policy_summary`) and the excursions over 1.1x the limit
(:func:`hybrid_ctrl.excursions.force_excursions`). A sim run adds the object's initial and
final pose, its lift, the success verdict (:mod:`hybrid_ctrl.success`), the compression of
soft objects (the deepest penetration of the hand into the object, mm), the contact force the
skin could not see and, with ``station.pull`` enabled, the ``pull`` block (:func:`pull_summary`;
``null`` without a pull); a hardware run adds the loop's jitter, the faults and the commands sent.

Written JSON is strict: a value that does not exist or is not finite is ``null``.
"""

from dataclasses import asdict
from pathlib import Path
from typing import Optional

import numpy as np

from hybrid_ctrl import __version__
from hybrid_ctrl.controller import ControllerHandles, load_safety_limits, planning_spec
from hybrid_ctrl.diagram import HybridDiagram
from hybrid_ctrl.excursions import force_excursions
from hybrid_ctrl.expert import PHASES
from hybrid_ctrl.scenario import Scenario, policy_checkpoint
from hybrid_ctrl.success import MAX_PALM_DISTANCE, evaluate_grasp
from learned_prior.policy import STATUS_HOLDS, STATUS_UPDATES
from plant import ports
from plant.allegro_figures import PARTS
from plant.config import ConfigError
from plant.jsonio import write_json_atomic
from plant.labels import LABEL_PAIRS, label_names_of
from plant.meshcat_skin import save_recording
from plant.object_pull import ObjectPullConfig, pull_direction
from plant.objects import ObjectSpec
from plant.watchdog import reason_names
from safety_qp.row_in_force import describe, row_in_force
from safety_qp.system import (STATUS_CLAMPED, STATUS_CLASS, STATUS_FALLBACKS, STATUS_LIMIT, STATUS_PLAUSIBLE,
                              STATUS_HELD, STATUS_SOLVER)

FINGER_FORCE_ORDER = PARTS  # per-part force columns: index, middle, ring, thumb, palm


SUMMARY_NAME = "summary.json"
RECORDING_NAME = "recording.html"


def claim_output_dir(out: Path | str, force: bool = False) -> Path:
    """Make ``out`` this run's: refuse a folder holding an earlier run's summary unless ``force``;
    with ``force`` remove that summary and recording first, so that an interrupted run leaves no
    summary that looks like its own (this run's is written atomically at its end)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("command line", "--out", f"expected a folder, got the file {str(out)!r}")
    earlier = out / SUMMARY_NAME
    if earlier.exists() and not force:
        raise ConfigError("command line", "--out", f"{str(out)!r} holds an earlier run's {SUMMARY_NAME}; "
                                                   f"pass --force to replace it, or choose another --out")
    for name in (SUMMARY_NAME, RECORDING_NAME):
        (out / name).unlink(missing_ok=True)
    return out


def write_outputs(summary: dict, out_dir: Optional[Path | str], meshcat=None) -> None:
    """Write ``summary.json`` (and ``recording.html`` from ``meshcat``) into ``out_dir``."""
    if out_dir is None:
        return
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if meshcat is not None:
        save_recording(meshcat, out / RECORDING_NAME)
        summary["recording"] = str(out / RECORDING_NAME)
    write_json_atomic(out / SUMMARY_NAME, summary)


def limits_in_force(scenario: Scenario, handles: ControllerHandles, status: Optional[np.ndarray], steps: int):
    """``(class index, plausible bitmask, total limit at the last step, (steps,) total limit
    per step)`` of the row in force: as the filter's ``status`` log (8, T) reports it (a step
    before its first tick takes the first tick's row); with no filter (or no tick logged) the
    row it would use for the labels (:func:`safety_qp.row_in_force.row_in_force` on the
    scenario's limits table)."""
    if status is not None and status.shape[1] == steps:
        known = np.flatnonzero(np.isfinite(status[STATUS_LIMIT]))  # ticks that chose a row (not before the first)
        if known.size:  # after its first tick the status always holds a row (a held tick keeps it)
            limit = status[STATUS_LIMIT].copy()
            limit[:known[0]] = limit[known[0]]
            last = known[-1]
            return (int(status[STATUS_CLASS, last]), int(status[STATUS_PLAUSIBLE, last]), float(limit[last]), limit)
    row, index, plausible = row_in_force(load_safety_limits(scenario), handles.label_values,
                                         handles.limits_object, scenario.safety.label_confidence)
    return index, plausible, float(row.total_max), np.full(steps, float(row.total_max))


def safety_summary(scenario: Scenario, spec: ObjectSpec, handles: ControllerHandles,
                   normal_total: np.ndarray, status: Optional[np.ndarray], in_force: Optional[tuple] = None) -> dict:
    """The summary's safety fields.

    ``normal_total``: (T,) measured total normal force at the control steps; ``status``: (8, T)
    the filter's status at the same steps (None: safety disabled). The row is the one the
    filter reports (:func:`limits_in_force`): ``safety_limits_row`` its class key, or
    ``cautious`` for the cautious row of uncertain labels, ``safety_limits_class_index`` and
    ``safety_limits_plausible`` (the class keys of its bitmask) as on the status port, and
    ``safety_total_limit`` its total limit, all at the last tick. ``safety_max_force_ratio`` is
    max over the steps of measured total / the total limit in force at that step (with safety
    disabled, the row the filter would use), so runs with and without the filter compare.
    ``in_force``: :func:`limits_in_force`'s answer where the caller has it."""
    normal_total = np.asarray(normal_total, float)
    index, plausible, total_limit, limits = in_force or limits_in_force(scenario, handles, status, normal_total.size)
    name, plausible_keys = describe(index, plausible)
    out = {
        "safety_enabled": bool(scenario.safety.enabled),
        "safety_labels": label_names_of(handles.label_values) if scenario.labels == "given" else scenario.labels,
        "controller_labels": planning_spec(scenario, spec).label_names,
        "safety_limits_row": name,
        "safety_limits_class_index": index,
        "safety_limits_plausible": list(plausible_keys),
        "safety_total_limit": total_limit,
        "safety_max_force_ratio": float(np.max(normal_total / limits)) if normal_total.size else None,
        "safety_fallbacks": None,
        "safety_clamped_fraction": None,
        "safety_ticks": 0,
        "safety_held_ticks": 0,
    }
    if status is not None and status.size:
        ran = status[STATUS_SOLVER] != 0
        out["safety_ticks"] = int(ran.sum())
        out["safety_held_ticks"] = int((status[STATUS_SOLVER] == STATUS_HELD).sum())  # a fault, or waiting for labels
        out["safety_fallbacks"] = int(status[STATUS_FALLBACKS, -1])
        out["safety_clamped_fraction"] = float(status[STATUS_CLAMPED, ran].mean()) if ran.any() else 0.0
    return out


def policy_summary(scenario: Scenario, status: Optional[np.ndarray]) -> dict:
    """The summary's policy fields (empty for the scripted controller): the checkpoint file
    and, from the policy's ``status`` log (3, T), its forward passes and held ticks."""
    if status is None:
        return {}
    return {"policy_checkpoint": str(policy_checkpoint(scenario.policy)),
            "policy_blend": float(scenario.policy.blend),
            "policy_updates": int(status[STATUS_UPDATES, -1]) if status.size else 0,
            "policy_holds": int(status[STATUS_HOLDS, -1]) if status.size else 0}


def part_forces(tactile: np.ndarray, fingers: np.ndarray) -> np.ndarray:
    """(T, 5) total normal force per part (:data:`FINGER_FORCE_ORDER`) of tactile (N, 3, T)."""
    return np.stack([tactile[fingers == part, 2, :].sum(0) for part in FINGER_FORCE_ORDER], 1)


def palm_share_at_peak(tactile: np.ndarray, fingers: np.ndarray, normal_total: np.ndarray) -> float:
    """The palm's part of the total normal force at the step where the total peaks (0 if none)."""
    if not normal_total.size:
        return 0.0
    k = int(np.argmax(normal_total))
    total = float(normal_total[k])
    return float(tactile[fingers == "palm", 2, k].sum() / total) if total > 0 else 0.0


def unsensed_magnitudes(unsensed: np.ndarray, num_bodies: int) -> np.ndarray:
    """(B, T) magnitudes of a logged (3 B, T) per-body force."""
    return np.linalg.norm(unsensed.reshape(num_bodies, 3, -1), axis=1)


def unsensed_summary(unsensed: Optional[np.ndarray], body_names, normal_total: np.ndarray) -> dict:
    """What the skin could not see of the object and the desk (``hand.unsensed_external_force``:
    per skinned body, the contact force away from its taxels, the hand's self-contacts left out,
    (3 B, T)): the largest sum over bodies of its magnitude, that sum at the tick of the peak
    total normal force, the body carrying most of it then, and the largest all-contact force: the
    skin's normal total plus that sum, tick by tick (None: none)."""
    if unsensed is None or not normal_total.size:
        return {"peak_unsensed_force": None, "unsensed_force_at_peak": None, "unsensed_body_at_peak": None,
                "peak_all_contact_force": None}
    per_body = unsensed_magnitudes(unsensed, len(body_names))
    total = per_body.sum(0)
    k = int(normal_total.argmax())
    body = body_names[int(per_body[:, k].argmax())] if per_body[:, k].max() > 0 else None
    return {"peak_unsensed_force": float(total.max()), "unsensed_force_at_peak": float(total[k]),
            "unsensed_body_at_peak": body, "peak_all_contact_force": float((normal_total + total).max())}


def quat_tilt_deg(q_wxyz: np.ndarray) -> float:
    """Angle between the object's body z axis and the world z axis (deg)."""
    w, x, y, z = q_wxyz / np.linalg.norm(q_wxyz)
    zz = 1 - 2 * (x * x + y * y)
    return float(np.degrees(np.arccos(np.clip(zz, -1, 1))))


def episode_summary(hd: HybridDiagram, context, wall: float) -> dict:
    """The summary of a finished run of ``hd`` (its root ``context``), ``wall`` s of wall time."""
    scenario, spec, layout, handles = hd.scenario, hd.spec, hd.layout, hd.controller
    tactile = hd.log(ports.HAND_TACTILE, context).reshape(layout.num_taxels, 3, -1)
    normal_total = tactile[:, 2, :].sum(0)
    forces = part_forces(tactile, layout.fingers)
    sim_time = context.get_time()
    status = hd.log("safety.status", context) if handles.safety is not None else None
    in_force = limits_in_force(scenario, handles, status, normal_total.size)
    summary = {
        "version": __version__,
        "station_type": scenario.station_type,
        "object": spec.name,
        "labels": list(spec.labels),
        "label_class": spec.label_class,
        "controller": scenario.controller,
        "skin_layout": layout.name,
        "duration": scenario.duration,
        "sim_time": sim_time,
        "wall_time": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "ik_converged": handles.ik_converged,
        "peak_total_normal_force": float(normal_total.max()) if normal_total.size else 0.0,
        "final_total_normal_force": float(normal_total[-1]) if normal_total.size else 0.0,
        "peak_taxel_normal_force": float(tactile[:, 2, :].max()) if normal_total.size else 0.0,
        "palm_share_at_peak": palm_share_at_peak(tactile, layout.fingers, normal_total),
        **safety_summary(scenario, spec, handles, normal_total, status, in_force),
        **policy_summary(scenario, hd.log("policy.status", context) if "policy.status" in hd.logs else None),
        **driver_summary(scenario, hd.log_times(context),
                         hd.log("expert.phase", context)[0] if "expert.phase" in hd.logs else None),
        **label_estimate_summary(spec.labels, hd.log("labels.status", context) if "labels.status" in hd.logs else None,
                                 hd.log("labels.labels", context) if "labels.labels" in hd.logs else None),
    }
    summary.update(_sim_fields(hd, context, normal_total) if hd.emulator is None and hd.station_type == "sim"
                   else _hardware_fields(hd, context))
    summary["safety_excursions"] = force_excursions(forces, in_force[3], FINGER_FORCE_ORDER, hd.log_times(context))
    summary["scenario"] = asdict(scenario)
    return summary


def label_estimate_summary(truth, status: Optional[np.ndarray], labels: Optional[np.ndarray]) -> dict:
    """The ``label_estimate`` block of a ``labels: estimated`` run ({} otherwise), from the
    estimator's logged ``status`` (8, T) and ``labels`` (6, T) (:mod:`learned_prior.label_system`):
    ``first_contact`` (s, None without one), per pair (``weight``, ``hardness``, ``slipperiness``)
    the estimate at the end (``estimate``: the pair's name on the side of the larger probability,
    ``probability`` of that name), ``confident_at`` (s after first contact at which it latched,
    None if never), ``correct`` (estimate equals the object's label); ``all_correct`` and
    ``all_confident`` over the three, and ``passes`` (network evaluations)."""
    if status is None or labels is None or not status.size:
        return {}
    end, last = status[:, -1], labels[:, -1]
    truth = np.asarray(truth, float)
    pairs = {}
    for j, (key, names) in enumerate(zip(("weight", "hardness", "slipperiness"), LABEL_PAIRS)):
        a, b = float(last[2 * j]), float(last[2 * j + 1])
        pick = 1 if b > a else 0
        pairs[key] = {"estimate": names[pick], "probability": max(a, b),
                      "confident_at": float(end[1 + j]) if end[1 + j] >= 0 else None,
                      "correct": bool(truth[2 * j + pick] == 1.0)}
    return {"label_estimate": {"first_contact": float(end[0]) if end[0] >= 0 else None, **pairs,
                               "all_correct": all(p["correct"] for p in pairs.values()),
                               "all_confident": all(p["confident_at"] is not None for p in pairs.values()),
                               "passes": int(end[5])}}


def driver_summary(scenario: Scenario, times: np.ndarray, phase: Optional[np.ndarray]) -> dict:
    """Who drove when, and the expert's phases where one ran: ``drivers`` [{controller, from,
    to}] (s) and ``expert_phases`` [{phase, from}] (the expert's phase changes; with a takeover
    it watched the other controller's states until ``takeover``)."""
    end = float(scenario.duration)
    if scenario.takeover > 0:
        drivers = [{"controller": scenario.controller, "from": 0.0, "to": float(scenario.takeover)},
                   {"controller": "expert", "from": float(scenario.takeover), "to": end}]
    else:
        drivers = [{"controller": scenario.controller, "from": 0.0, "to": end}]
    out = {"drivers": drivers}
    if phase is not None and phase.size:
        changes = np.flatnonzero(np.diff(phase) != 0) + 1
        out["expert_phases"] = [{"phase": PHASES[int(phase[k])], "from": float(times[k])}
                                for k in np.concatenate([[0], changes])]
    return out


PULL_WATCH = 0.5  # s after the pull's end over which its displacement is measured


def pull_summary(spec: ObjectSpec, pull: ObjectPullConfig, hand_height: float, times: np.ndarray,
                 pose: np.ndarray, success: bool) -> dict:
    r"""The summary's ``pull`` block of a run with a pull enabled (``station.pull``).

    ``times`` (T,) s and ``pose`` (7, T) ``[qw qx qy qz x y z]`` are the object's logged pose at
    the control steps; ``success`` the verdict at the episode's end. The onset sample k0 is the
    last one at or before the onset (the state the pull starts from: the force first acts in
    the plant step that begins at the onset). Over the samples k with t_onset <= t_k <=
    t_onset + duration + :data:`PULL_WATCH`, with :math:`\Delta p_k = p_k - p_{k0}` and
    :math:`\hat d` the pull's direction:

    - ``held_at_onset``: at k0 the object is off the desk and within the success distance of
      the palm (:mod:`hybrid_ctrl.success`: bottom above the desk by more than 3 mm, top
      within :data:`hybrid_ctrl.success.MAX_PALM_DISTANCE` of the palm's pad surface);
    - ``max_displacement``: :math:`\max_k \lVert \Delta p_k \rVert` (m);
    - ``max_displacement_along_pull``: :math:`\max_k \Delta p_k \cdot \hat d` (m);
    - ``final_displacement``: :math:`\lVert p_{T-1} - p_{k0} \rVert` at the episode's end (m);
    - ``recovered``: ``success`` and ``held_at_onset`` (a grasp it never had is no recovery).

    The measured entries are None when the run ended before the onset."""
    direction = pull_direction(pull.direction)
    out = {"direction": pull.direction, "axis": direction.tolist(), "magnitude": float(pull.magnitude),
           "onset": float(pull.onset), "duration": float(pull.duration), "held_at_onset": None,
           "onset_palm_distance": None, "max_displacement": None, "max_displacement_along_pull": None,
           "final_displacement": None, "recovered": None}
    times = np.asarray(times, float)
    eps = 1e-9
    before = np.flatnonzero(times <= pull.onset + eps)
    if not before.size or times[-1] < pull.onset - eps:
        return out
    k0 = int(before[-1])
    grasp = evaluate_grasp(spec, pose[4:7, k0], pose[:4, k0], hand_height)
    held = bool(grasp.off_desk and grasp.palm_distance < MAX_PALM_DISTANCE)
    window = (times >= times[k0] - eps) & (times <= pull.onset + pull.duration + PULL_WATCH + eps)
    delta = pose[4:7, window] - pose[4:7, k0:k0 + 1]
    out.update(held_at_onset=held, onset_palm_distance=float(grasp.palm_distance),
               max_displacement=float(np.linalg.norm(delta, axis=0).max()),
               max_displacement_along_pull=float((direction @ delta).max()),
               final_displacement=float(np.linalg.norm(pose[4:7, -1] - pose[4:7, k0])),
               recovered=bool(success and held))
    return out


def _sim_fields(hd: HybridDiagram, context, normal_total: np.ndarray) -> dict:
    spec, st = hd.spec, hd.scenario.station
    obj = hd.log(ports.OBJECT_STATE, context)
    penetration = hd.log(ports.OBJECT_PENETRATION, context)[0]
    final_q = obj[:7, -1]
    x, y, yaw = hd.object_pose
    unsensed = hd.log(ports.HAND_UNSENSED_EXTERNAL_FORCE, context) \
        if ports.HAND_UNSENSED_EXTERNAL_FORCE in hd.logs else None
    grasp = evaluate_grasp(spec, final_q[4:7], final_q[:4], st.hand_height)
    pull = pull_summary(spec, st.pull, st.hand_height, hd.log_times(context), obj[:7], grasp.success) \
        if st.pull.enabled else None
    return {
        "trial": hd.trial,
        "seed": hd.scenario.randomization.seed,
        "contact_model": st.contact_model,
        "initial_pose": {"xyz": [x, y, float(spec.half_height)], "yaw_deg": yaw},
        "final_pose": {"xyz": final_q[4:7].tolist(), "quaternion_wxyz": final_q[:4].tolist(),
                       "tilt_deg": quat_tilt_deg(final_q[:4])},
        "lift": float(final_q[6] - spec.half_height),
        **grasp.as_dict(),
        **unsensed_summary(unsensed, hd.layout.body_names, normal_total),
        "soft": spec.soft,
        "compression_peak_mm": float(penetration.max() * 1e3) if spec.soft else None,
        "compression_final_mm": float(penetration[-1] * 1e3) if spec.soft else None,
        "traces": traces(hd.log_times(context), normal_total, penetration * 1e3 if spec.soft else None),
        "pull": pull,
    }


TRACE_PERIOD = 0.1  # s, the sampling of the traces a summary carries (batch rows keep them: 10 per s)


def traces(times: np.ndarray, normal_total: np.ndarray, compression_mm: Optional[np.ndarray] = None,
           period: float = TRACE_PERIOD) -> dict:
    """The skin's total normal force (N) and, for a soft object, its compression (mm) over the
    episode, each the largest value in every ``period`` s window (so a peak is never sampled
    away): ``{"period", "total_normal_force": [...], "compression_mm": [...] or None}``."""
    times = np.asarray(times, dtype=float)
    if times.size == 0:
        return {"period": period, "total_normal_force": [], "compression_mm": None}
    windows = max(1, int(round(times[-1] / period)))  # the last sample (t = duration) joins the last window
    bins = np.minimum(np.floor(times / period + 1e-9).astype(int), windows - 1)
    edges = np.flatnonzero(np.diff(bins)) + 1
    starts = np.concatenate([[0], edges])

    def window_max(values):
        return [round(float(v), 4) for v in np.maximum.reduceat(np.asarray(values, dtype=float), starts)]

    return {"period": period, "total_normal_force": window_max(normal_total),
            "compression_mm": window_max(compression_mm) if compression_mm is not None else None}


def _hardware_fields(hd: HybridDiagram, context) -> dict:
    fault = hd.log(ports.HARDWARE_FAULT, context)
    q = hd.log(ports.HAND_STATE, context)[:16]
    hw = hd.hardware
    return {
        "lcm_url": hd.scenario.hardware.lcm_url,
        "object_pose_planned": dict(zip(("x", "y", "yaw_deg"), hd.object_pose)),
        "loop_jitter": hw.jitter.stats(),
        "fault_fraction": float(np.mean(fault[0] > 0)) if fault.size else None,
        "commands_published": int(hw.systems["publisher"].num_published),
        "status_received": bool(np.any(fault[0] == 0)) if fault.size else False,
        # every fault reason seen during the run (plant.watchdog.REASONS), e.g. status_clock: a second sender
        "fault_reasons": reason_names(np.bitwise_or.reduce(fault[1].astype(np.int64))) if fault.size else [],
        "final_q": q[:, -1].tolist() if q.size else None,
    }


def unit_quaternions(pose: np.ndarray) -> np.ndarray:
    """``pose`` (T, 7) [qw qx qy qz x y z] with each quaternion scaled to unit norm: a free
    body's state quaternion drifts off the unit sphere between steps (|q| up to ~1.002), and
    the pose it stands for is the normalised one; a zero quaternion is left as it is."""
    out = np.array(pose, dtype=float, copy=True)
    norms = np.linalg.norm(out[:, :4], axis=1, keepdims=True)
    np.divide(out[:, :4], norms, out=out[:, :4], where=norms > 0)
    return out


def trajectory(hd: HybridDiagram, context) -> dict:
    """The run's arrays at the control period: ``time`` (T,), ``q_measured`` and ``q_commanded``
    (T,16), ``tactile`` (T,3N), ``finger_force`` (T,5); sim only: ``object_pose`` (T,7)
    [qw qx qy qz x y z] and ``unsensed_force`` (T,B) per skinned body. With
    ``scripted.command_noise`` > 0, ``q_commanded`` is the demonstrator's undisturbed command;
    with ``expert_labels`` the expert's label for each visited state; ``q_applied`` (T,16) is
    always the command the hand got."""
    handles = hd.controller
    forces = part_forces(hd.log(ports.HAND_TACTILE, context).reshape(hd.layout.num_taxels, 3, -1),
                         hd.layout.fingers)
    out = {
        "time": hd.log_times(context),
        "q_measured": hd.log(ports.HAND_STATE, context)[:16].T,
        "q_commanded": hd.log("controller.label_command" if handles.label_command is not None
                              else ports.HAND_POSITION_COMMANDED, context).T,
        "q_applied": hd.log(ports.HAND_POSITION_COMMANDED, context).T,  # what the hand got
        "tactile": hd.log(ports.HAND_TACTILE, context).T,
        "finger_force": forces,
    }
    if ports.OBJECT_STATE in hd.logs:
        out["object_pose"] = unit_quaternions(hd.log(ports.OBJECT_STATE, context)[:7].T)
    if ports.HAND_UNSENSED_EXTERNAL_FORCE in hd.logs:  # (T, B) N, per skinned body (layout.body_names)
        out["unsensed_force"] = unsensed_magnitudes(hd.log(ports.HAND_UNSENSED_EXTERNAL_FORCE, context),
                                                    len(hd.layout.body_names)).T
    return out
