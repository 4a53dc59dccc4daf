"""One episode: build the diagram for a scenario, simulate it, write summary.json (+ recording).

The summary reports the object's initial and final pose, its lift above the desk, peak and
final total normal force on the skin (sum of taxel normal readings, N) and, for soft objects,
the compression: the deepest penetration of the hand into the object (mm), which with the
hand far stiffer than the object is how far the object is squeezed.
"""

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from hybrid_ctrl import __version__
from hybrid_ctrl.scenario import Scenario
from hybrid_ctrl.diagram import add_controller, add_logs, safety_summary
from hybrid_ctrl.excursions import force_excursions
from hybrid_ctrl.success import evaluate_grasp
from plant.station import build_sim_station


FINGER_FORCE_ORDER = ("index", "middle", "ring", "thumb", "palm")


def write_outputs(summary: dict, out_dir: Optional[Path | str], meshcat=None) -> None:
    """Write ``summary.json`` (and ``recording.html`` from ``meshcat``) into ``out_dir``."""
    if out_dir is None:
        return
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if meshcat is not None:
        from plant.meshcat_skin import save_recording
        save_recording(meshcat, out / "recording.html")
        summary["recording"] = str(out / "recording.html")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


def _quat_tilt_deg(q_wxyz: np.ndarray) -> float:
    """Angle between the object's body z axis and the world z axis (deg)."""
    w, x, y, z = q_wxyz / np.linalg.norm(q_wxyz)
    zz = 1 - 2 * (x * x + y * y)
    return float(np.degrees(np.arccos(np.clip(zz, -1, 1))))


def policy_summary(scenario: Scenario, status: Optional[np.ndarray]) -> dict:
    """The summary's policy fields (empty for the scripted controller): the checkpoint file
    and, from the policy's ``status`` log (3, T), its forward passes and held ticks."""
    if status is None:
        return {}
    from hybrid_ctrl.scenario import policy_checkpoint
    from learned_prior.policy import STATUS_HOLDS, STATUS_UPDATES

    return {"policy_checkpoint": str(policy_checkpoint(scenario.policy)),
            "policy_blend": float(scenario.policy.blend),
            "policy_updates": int(status[STATUS_UPDATES, -1]) if status.size else 0,
            "policy_holds": int(status[STATUS_HOLDS, -1]) if status.size else 0}


def _palm_share_at_peak(tactile: np.ndarray, fingers: np.ndarray, normal_total: np.ndarray) -> float:
    """The palm's part of the total normal force at the step where the total peaks (0 if none)."""
    k = int(np.argmax(normal_total))
    total = float(normal_total[k])
    return float(tactile[fingers == "palm", 2, k].sum() / total) if total > 0 else 0.0


def _unsensed_magnitudes(unsensed: np.ndarray, num_bodies: int) -> np.ndarray:
    """(B, T) magnitudes of a logged (3 B, T) per-body force."""
    return np.linalg.norm(unsensed.reshape(num_bodies, 3, -1), axis=1)


def _unsensed_summary(unsensed: Optional[np.ndarray], body_names, normal_total: np.ndarray) -> dict:
    """What the skin could not see of the object and the desk (``hand.unsensed_external_force``:
    per skinned body, the contact force away from its taxels, the hand's self-contacts left out,
    (3 B, T)): the largest sum over bodies of its magnitude, that sum at the tick of the peak
    total normal force, the body carrying most of it then, and the largest all-contact force: the
    skin's normal total plus that sum, tick by tick (None: none)."""
    if unsensed is None:
        return {"peak_unsensed_force": None, "unsensed_force_at_peak": None, "unsensed_body_at_peak": None,
                "peak_all_contact_force": None}
    per_body = _unsensed_magnitudes(unsensed, len(body_names))
    total = per_body.sum(0)
    k = int(normal_total.argmax())
    body = body_names[int(per_body[:, k].argmax())] if per_body[:, k].max() > 0 else None
    return {"peak_unsensed_force": float(total.max()), "unsensed_force_at_peak": float(total[k]),
            "unsensed_body_at_peak": body, "peak_all_contact_force": float((normal_total + total).max())}


def run_episode(scenario: Scenario, out_dir: Optional[Path | str] = None, trial: int = 0,
                meshcat=None, record: bool = False) -> dict:
    """Simulate ``scenario`` once (trial ``trial`` of its pose randomisation) and return the
    summary; with ``out_dir`` also write ``summary.json`` and ``recording.html`` there.

    With ``record`` the summary also holds ``trajectory``: arrays sampled at the control
    period (``time`` (T,), ``q_measured`` and ``q_commanded`` (T,16), ``tactile`` (T,3N),
    ``object_pose`` (T,7) as [qw qx qy qz x y z], ``finger_force`` (T,5) total normal force on
    index, middle, ring, thumb, palm), ``unsensed_force`` (T,B) the magnitude of the force away from
    the taxels per skinned body (``layout.body_names``; simulation only) — not written to summary.json. With
    ``scenario.scripted.command_noise`` > 0, ``q_commanded`` is the demonstrator's undisturbed
    command (noise injection: the label of a demonstration), not the disturbed one the hand got."""
    if scenario.station_type == "hardware":
        from hybrid_ctrl.hardware_run import run_hardware_episode
        return run_hardware_episode(scenario, out_dir, meshcat=meshcat)
    st = scenario.station
    if meshcat is None and (scenario.meshcat or (out_dir is not None and scenario.recording)):
        from plant.meshcat_skin import start_meshcat
        meshcat = start_meshcat()
    station = build_sim_station(st, meshcat=meshcat)
    spec = station.object_spec
    x, y, yaw = scenario.randomization.sample(spec, st.object_position, st.object_yaw, trial)

    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    handles = add_controller(builder, station.diagram, scenario, spec, (x, y, yaw), station.layout, meshcat,
                             noise_seed=1_000_003 * scenario.randomization.seed + trial)
    knots, ik_ok = [handles.initial_positions], handles.ik_converged
    ports = {p: station.diagram.GetOutputPort(p) for p in
             ("hand.tactile", "object.state", "object.penetration", "hand.state", "hand.position_commanded")}
    if station.diagram.HasOutputPort("hand.unsensed_external_force"):
        ports["hand.unsensed_external_force"] = station.diagram.GetOutputPort("hand.unsensed_external_force")
    ports.update(handles.status_ports())
    if handles.undisturbed is not None:
        ports["controller.undisturbed"] = handles.undisturbed
    logs = add_logs(builder, ports, scenario.control_period)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, x, y, yaw)
    station.set_hand_positions(context, knots[0])
    if meshcat is not None and scenario.recording:
        meshcat.StartRecording(set_visualizations_while_recording=scenario.meshcat)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(scenario.duration)
    wall = time.perf_counter() - start

    def log(port):
        return logs[port].FindLog(context).data()

    tactile = log("hand.tactile").reshape(station.layout.num_taxels, 3, -1)
    normal_total = tactile[:, 2, :].sum(0)
    obj = log("object.state")
    penetration = log("object.penetration")[0]
    final_q = obj[:7, -1]
    outcome = evaluate_grasp(spec, final_q[4:7], final_q[:4], st.hand_height)
    summary = {
        "version": __version__,
        "object": spec.name,
        "labels": list(spec.labels),
        "label_class": spec.label_class,
        "controller": scenario.controller,
        "trial": trial,
        "seed": scenario.randomization.seed,
        "contact_model": st.contact_model,
        "skin_layout": station.layout.name,
        "duration": scenario.duration,
        "wall_time": wall,
        "real_time_factor": scenario.duration / wall,
        "ik_converged": ik_ok,
        "initial_pose": {"xyz": [x, y, float(spec.half_height)], "yaw_deg": yaw},
        "final_pose": {"xyz": final_q[4:7].tolist(), "quaternion_wxyz": final_q[:4].tolist(),
                       "tilt_deg": _quat_tilt_deg(final_q[:4])},
        "lift": float(final_q[6] - spec.half_height),
        **outcome.as_dict(),
        "peak_total_normal_force": float(normal_total.max()),
        "peak_taxel_normal_force": float(tactile[:, 2, :].max()),
        "palm_share_at_peak": _palm_share_at_peak(tactile, station.layout.fingers, normal_total),
        **_unsensed_summary(log("hand.unsensed_external_force") if "hand.unsensed_external_force" in logs else None,
                            station.layout.body_names, normal_total),
        "final_total_normal_force": float(normal_total[-1]),
        "soft": spec.soft,
        "compression_peak_mm": float(penetration.max() * 1e3) if spec.soft else None,
        "compression_final_mm": float(penetration[-1] * 1e3) if spec.soft else None,
        **safety_summary(scenario, spec, handles, normal_total,
                         log("safety.status") if handles.safety is not None else None),
        **policy_summary(scenario, log("policy.status") if scenario.controller == "policy" else None),
        "scenario": asdict(scenario),
    }
    fingers = station.layout.fingers
    part_forces = np.stack([tactile[fingers == f, 2, :].sum(0) for f in FINGER_FORCE_ORDER], 1)  # (T, 5)
    times = logs["hand.state"].FindLog(context).sample_times()
    summary["safety_excursions"] = force_excursions(part_forces, summary["safety_total_limit"], FINGER_FORCE_ORDER,
                                                    times)
    write_outputs(summary, out_dir, meshcat if scenario.recording else None)
    if record:
        summary["trajectory"] = {
            "time": times,
            "q_measured": log("hand.state")[:16].T,
            "q_commanded": log("controller.undisturbed" if handles.undisturbed is not None
                               else "hand.position_commanded").T,
            "tactile": log("hand.tactile").T,
            "object_pose": obj[:7].T,
            "finger_force": part_forces,
        }
        if "hand.unsensed_external_force" in logs:  # (T, B) N, per skinned body (layout.body_names)
            summary["trajectory"]["unsensed_force"] = _unsensed_magnitudes(
                log("hand.unsensed_external_force"), len(station.layout.body_names)).T
    return summary
