"""The safety layer's closed-loop claims, with the scripted demonstrator in the default scenario.

    python benchmarks/safety_closed_loop.py [--trials 3] [--workers 2] [--limits FILE] [--out FILE]
                                            [--parts ratio,wrong_label,force_model]
                                            [--controller scripted|policy] [--scenario FILE]

Prints JSON (and writes it to ``--out`` if given; nothing else is written):

- ``ratio`` (claims a and b), the 8 training objects x ``--trials`` randomised trials, each with
  and without the filter, the proposals from the scripted demonstrator or, with ``--controller
  policy``, from the learned policy (the scenario's checkpoint; default the shipped one):
  ``max_force_ratio`` is the largest measured total normal force on the
  skin (sum of the taxel normals, at every control step) over the total limit of the object's
  limits row (goal <= 1.1, filter on); ``success_rate`` with and without it (goal: the filter
  costs at most 5 points). Per object too. ``max_all_contact_ratio`` is the same over all the
  contact force on skinned bodies, the taxels' and what lands away from them (simulation only).
  ``excursions_over_1_1``: the runs' excursions over 1.1x the limit, how fast they peak and
  what rose at their onset (``hybrid_ctrl/excursions.py``).
- ``wrong_label`` (claim c), the paper's wrong-label test: the plastic tube (light, soft,
  slippery) with the demonstrator told [heavy, hard, slippery] (``controller_labels_override``:
  it squeezes as for a heavy, hard, slippery object), once without the filter and once with the
  filter given the tube's true limits (``safety.labels_override`` empty): peak compression of the
  tube (``compression_peak_mm``, the deepest penetration of the hand into it) in both; the
  filtered one must be lower.
- ``force_model`` (claim d): the force model against the simulator. The demonstrator's motion
  is frozen at its lift keyframe (``t_hold`` 6 s: the object held in the pinch), and from 6.5 s
  one finger's flexion joints (4i+1..4i+3) get a step of +0.02, +0.035, +0.05 rad, each followed
  by the step back, ``dwell`` s apart, for the index, middle and thumb. For each step the force
  model linearised at the reading just before it predicts the finger's normal force at the new
  command; the measured one is the skin ``settle`` s (0.1) later. ``median_relative_error`` is
  median |F_pred - F_meas| / F_meas over the steps whose finger touched before and after (goal
  <= 0.2); ``median_relative_error_of_change`` the same for the change F - F_before, a stricter
  figure. The contact stiffness is the limits row's (``safety_qp/data/limits.yaml``).

``--trials 3`` and ``--workers 2`` take about 3 minutes on 2 busy cores.
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing
import os
import platform
import time
from collections import Counter
from typing import Dict, List, Optional, Sequence

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from hybrid_ctrl.controller import load_safety_limits
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import load_scenario
from hybrid_ctrl.scripted import scripted_keyframes
from plant.objects import load_catalog
from plant.station import build_sim_station
from safety_qp.force_model import FINGERS, ForceModel
from safety_qp.limits import load_limits

WRONG_LABELS = ["heavy", "hard", "slippery"]
RUN_KEYS = ("object", "trial", "success", "peak_total_normal_force", "peak_taxel_normal_force", "palm_share_at_peak",
            "peak_unsensed_force", "unsensed_force_at_peak", "unsensed_body_at_peak", "peak_all_contact_force",
            "compression_peak_mm",
            "safety_max_force_ratio", "safety_total_limit", "safety_fallbacks", "safety_clamped_fraction",
            "safety_limits_row", "controller_labels", "safety_labels", "safety_excursions")


def _base_scenario(limits: Optional[str], path: Optional[str] = None):
    scenario = load_scenario(path)
    scenario.recording = False
    scenario.meshcat = False
    if limits:
        scenario.safety.limits = limits
    return scenario


def _run_one(task) -> dict:
    tag, scenario, trial = task

    try:
        summary = run_episode(scenario, trial=trial)
        row = {k: summary.get(k) for k in RUN_KEYS}
    except RuntimeError as error:  # a diverged simulation: a failed trial, as in hybrid-ctrl evaluate
        row = {k: None for k in RUN_KEYS}
        row.update(object=scenario.station.object, trial=trial, success=False,
                   error=str(error).splitlines()[0][:300])
    row["tag"] = tag
    return row


def _values(rows, key):
    return [r[key] for r in rows if r[key] is not None]


def _all_contact_ratios(rows) -> list:
    """Per run: the largest all-contact force (skin normals plus force away from the taxels) over
    the total limit."""
    return [r["peak_all_contact_force"] / r["safety_total_limit"] for r in rows
            if r.get("peak_all_contact_force") is not None and r.get("safety_total_limit")]


def _run_all(tasks, workers: int) -> List[dict]:
    if workers > 1 and len(tasks) > 1:
        with multiprocessing.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
            return list(pool.imap(_run_one, tasks))
    return [_run_one(t) for t in tasks]


def _variant(base, name: str, filtered: bool, controller_labels=(), seed: int = 0):
    s = copy.deepcopy(base)
    s.station.object = name
    s.randomization.seed = seed
    s.safety.enabled = filtered
    s.safety.labels_override = []
    s.controller_labels_override = list(controller_labels)
    return s


def closed_loop_tasks(base, objects: Sequence[str], trials: int, seed: int) -> list:
    tasks = []
    for name in objects:
        for filtered in (False, True):
            s = _variant(base, name, filtered, seed=seed)
            tasks += [(("ratio", filtered), s, k) for k in range(trials)]
    return tasks


def wrong_label_tasks(base, trials: int, seed: int, name: str = "plastic_tube") -> list:
    tasks = []
    for filtered in (False, True):
        s = _variant(base, name, filtered, WRONG_LABELS, seed=seed)
        tasks += [(("wrong_label", filtered), s, k) for k in range(trials)]
    return tasks


def _within_taxel_limit(row: dict, taxel_max: float) -> bool:
    return row["peak_taxel_normal_force"] is not None and row["peak_taxel_normal_force"] <= taxel_max


def summarise_ratio(rows: List[dict], objects: Sequence[str], taxel_max: float = 3.0) -> dict:
    """Claims a and b, plus the skin's own limit: ``taxel_max`` (N normal on one taxel, the
    uSkin manual's) against each run's largest taxel reading, and where the peak total came
    from (``palm_share_at_peak``: the palm's part of it, which no joint command sets directly;
    ``unsensed_force_at_peak``: contact force on skinned bodies away from every taxel at that
    tick, which neither the filter nor the ratio sees, and the body carrying most of it;
    ``max_all_contact_ratio``: the same ratio over all contact force on the skinned bodies, the
    skin's normal total plus that unsensed force, tick by tick: a figure only the simulator has)."""
    out = {"goal": {"max_force_ratio_filtered": 1.1, "success_cost_points": 5}, "taxel_limit": taxel_max}
    for filtered, key in ((True, "filtered"), (False, "unfiltered")):
        mine = [r for r in rows if r["tag"] == ("ratio", filtered)]
        all_contact = _all_contact_ratios(mine)
        worst = max((r for r in mine if r["safety_max_force_ratio"] is not None),
                    key=lambda r: r["safety_max_force_ratio"])
        out[key] = {
            "runs": len(mine),
            "success_rate": sum(bool(r["success"]) for r in mine) / len(mine),
            "errors": sum(1 for r in mine if r.get("error")),
            "max_force_ratio": max(_values(mine, "safety_max_force_ratio")),
            "median_force_ratio": float(np.median(_values(mine, "safety_max_force_ratio"))),
            "max_all_contact_ratio": max(all_contact, default=None),
            "median_all_contact_ratio": float(np.median(all_contact)) if all_contact else None,
            "worst_run": {"object": worst["object"], "trial": worst["trial"],
                          "palm_share_at_peak": worst["palm_share_at_peak"],
                          "unsensed_force_at_peak": worst.get("unsensed_force_at_peak"),
                          "unsensed_body_at_peak": worst.get("unsensed_body_at_peak")},
            "max_taxel_force": max(_values(mine, "peak_taxel_normal_force"), default=None),
            "runs_over_taxel_limit": sum(1 for r in mine if not _within_taxel_limit(r, taxel_max)),
            "success_within_taxel_limit_rate": sum(bool(r["success"]) and _within_taxel_limit(r, taxel_max)
                                                   for r in mine) / len(mine),
        }
        out[key]["excursions_over_1_1"] = summarise_excursions(mine)
        if filtered:
            out[key]["fallbacks"] = sum(r["safety_fallbacks"] or 0 for r in mine)
            out[key]["clamped_fraction_mean"] = float(np.mean([r["safety_clamped_fraction"] for r in mine]))
    out["success_cost_points"] = 100.0 * (out["unfiltered"]["success_rate"] - out["filtered"]["success_rate"])
    out["success_cost_points_against_unfiltered_within_taxel_limit"] = 100.0 * (
        out["unfiltered"]["success_within_taxel_limit_rate"] - out["filtered"]["success_rate"])
    per_object = {}
    for name in objects:
        entry = {}
        for filtered, key in ((True, "filtered"), (False, "unfiltered")):
            mine = [r for r in rows if r["tag"] == ("ratio", filtered) and r["object"] == name]
            entry[key] = {"success": f"{sum(bool(r['success']) for r in mine)}/{len(mine)}",
                          "max_force_ratio": round(max(_values(mine, "safety_max_force_ratio"), default=np.nan), 3),
                          "peak_total_normal_force": round(max(_values(mine, "peak_total_normal_force"),
                                                               default=np.nan), 3),
                          "max_taxel_force": round(max(_values(mine, "peak_taxel_normal_force"), default=np.nan), 3),
                          "runs_over_taxel_limit": sum(1 for r in mine if not _within_taxel_limit(r, taxel_max)),
                          "max_unsensed_force_at_peak": round(max(_values(mine, "unsensed_force_at_peak"),
                                                                  default=np.nan), 3),
                          "max_all_contact_ratio": round(max(_all_contact_ratios(mine), default=np.nan), 3)}
        entry["total_limit"] = max(_values(mine, "safety_total_limit"), default=None)
        per_object[name] = entry
    out["objects"] = per_object
    out["meets_goals"] = bool(out["filtered"]["max_force_ratio"] <= 1.1 and out["success_cost_points"] <= 5.0)
    return out


def summarise_excursions(rows: List[dict]) -> dict:
    """The runs' excursions over 1.1x the total limit (``hybrid_ctrl.excursions``): how many,
    how fast they peak, how much the onset step adds, which part rose most and which contacts
    appeared at onset, and each run's worst one."""

    runs = [r for r in rows if r.get("safety_excursions")]
    every = [e for r in runs for e in r["safety_excursions"]]
    jumps = [e["onset"] - e["before"] for e in every if e["before"] is not None]
    worst = []
    for r in runs:
        w = max(r["safety_excursions"], key=lambda e: e["peak"])
        worst.append({"object": r["object"], "trial": r["trial"], **{k: w[k] for k in (
            "before", "onset", "peak", "steps_to_peak", "steps_over", "largest_riser", "new_contact")}})
    return {"runs_with_excursions": len(runs), "excursions": len(every),
            "peak_at_onset": sum(e["steps_to_peak"] == 0 for e in every),
            "peak_within_2_steps": sum(e["steps_to_peak"] <= 2 for e in every),
            "onset_jump_median": float(np.median(jumps)) if jumps else None,
            "steps_over_median": float(np.median([e["steps_over"] for e in every])) if every else None,
            "steps_over_max": max((e["steps_over"] for e in every), default=None),
            "largest_riser": dict(Counter(e["largest_riser"] for e in every if e["largest_riser"])),
            "new_contact": dict(Counter(p for e in every for p in e["new_contact"])),
            "worst_per_run": worst}


def summarise_wrong_label(rows: List[dict]) -> dict:
    out = {"object": "plastic_tube", "controller_labels": WRONG_LABELS,
           "filter_limits_row": None}
    for filtered, key in ((False, "unfiltered"), (True, "filtered_true_limits")):
        mine = [r for r in rows if r["tag"] == ("wrong_label", filtered)]
        comp = _values(mine, "compression_peak_mm")
        out[key] = {"runs": len(mine),
                    "compression_peak_mm": [round(c, 3) for c in comp],
                    "compression_peak_mm_mean": float(np.mean(comp)),
                    "compression_peak_mm_max": float(np.max(comp)),
                    "peak_total_normal_force_max": float(max(_values(mine, "peak_total_normal_force"))),
                    "success_rate": sum(bool(r["success"]) for r in mine) / len(mine)}
        if filtered:
            out["filter_limits_row"] = next(iter(_values(mine, "safety_limits_row")), None)
            out["filter_total_limit"] = next(iter(_values(mine, "safety_total_limit")), None)
            out[key]["max_force_ratio"] = float(max(_values(mine, "safety_max_force_ratio")))
    out["filtered_lower"] = bool(out["filtered_true_limits"]["compression_peak_mm_mean"]
                                 < out["unfiltered"]["compression_peak_mm_mean"]
                                 and max(out["filtered_true_limits"]["compression_peak_mm"])
                                 < min(out["unfiltered"]["compression_peak_mm"]))
    return out


# ----------------------------------------------------------------------------- force model


def _step_source_class():
    class StepCommandSource(LeafSystem):
        """The demonstrator's joint targets frozen at ``t_hold``, plus a piecewise-constant
        offset: ``schedule`` [(t, offset (16))], the last entry with t <= now applies."""

        def __init__(self, times, knots, t_hold: float, schedule, period: float):
            super().__init__()
            self._trajectory = PiecewisePolynomial.FirstOrderHold(np.asarray(times), np.column_stack(knots))
            self._t_hold = float(t_hold)
            self._schedule = [(float(t), np.asarray(o, float)) for t, o in schedule]
            self._state = self.DeclareDiscreteState(np.asarray(knots[0], float))
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            self.DeclareVectorOutputPort("joint_targets", BasicVector(16), self._output, {self.xd_ticket()})

        def command_at(self, t: float) -> np.ndarray:
            q = self._trajectory.value(min(t, self._t_hold)).ravel()
            offset = np.zeros(16)
            for ts, o in self._schedule:
                if t >= ts - 1e-9:
                    offset = o
            return q + offset

        def _update(self, context, state):
            state.get_mutable_vector().SetFromVector(self.command_at(context.get_time()))

        def _output(self, context, output):
            output.SetFromVector(context.get_discrete_state_vector().value())

    return StepCommandSource


def force_model_check(base, name: str = "potato_chip_cylinder", t_hold: float = 6.0, t_first: float = 6.5,
                      dwell: float = 0.3, settle: float = 0.1, magnitudes=(0.02, 0.035, 0.05),
                      fingers=(0, 1, 3), min_force: float = 0.05, trial: int = 0) -> dict:
    """Commanded flexion steps on a held object: force model's prediction vs the simulator."""

    scenario = copy.deepcopy(base)
    scenario.station.object = name
    station = build_sim_station(scenario.station)
    spec = station.object_spec
    x, y, yaw = scenario.randomization.sample(spec, scenario.station.object_position, scenario.station.object_yaw,
                                              trial)
    times, knots, _ = scripted_keyframes(spec, np.array([x, y, spec.half_height]), scenario.station.hand_height,
                                         yaw, scenario.scripted)
    schedule, steps = [], []
    t = t_first
    for f in fingers:
        for mag in magnitudes:
            offset = np.zeros(16)
            offset[4 * f + 1:4 * f + 4] = mag
            schedule.append((t, offset))
            steps.append((t, f, +mag))
            t += dwell
            schedule.append((t, np.zeros(16)))
            steps.append((t, f, -mag))
            t += dwell
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station.diagram)
    source = builder.AddNamedSystem("steps", _step_source_class()(times, knots, t_hold, schedule,
                                                                   scenario.control_period))
    builder.Connect(source.get_output_port(), station.diagram.GetInputPort("hand.position_command"))
    logs = {}
    for port_name in ("hand.tactile", "hand.state", "hand.position_commanded"):
        port = station.diagram.GetOutputPort(port_name)
        logs[port_name] = builder.AddSystem(VectorLogSink(port.size(), scenario.control_period))
        builder.Connect(port, logs[port_name].get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station.set_object_pose(context, x, y, yaw)
    station.set_hand_positions(context, knots[0])
    simulator.Initialize()
    simulator.AdvanceTo(t + 0.05)
    log = {k: v.FindLog(context) for k, v in logs.items()}
    sample_t = log["hand.tactile"].sample_times()
    tactile = log["hand.tactile"].data().T
    q = log["hand.state"].data().T[:, :16]
    commanded = log["hand.position_commanded"].data().T

    row = load_safety_limits(scenario).for_labels(spec.labels, spec.name)
    model = ForceModel(station.layout, kp=scenario.station.gains.kp)
    fingers_of = station.layout.fingers

    def finger_force(reading):
        normal = reading[2::3]
        return np.array([normal[fingers_of == f].sum() for f in FINGERS])

    records = []
    for ts, f, mag in steps:
        before = int(np.searchsorted(sample_t, ts - 1e-9)) - 1  # the last reading under the old command
        after = int(np.searchsorted(sample_t, ts + settle - 1e-9))
        lin = model.linearise(q[before], tactile[before], row.contact_stiffness)
        predicted = float(lin.predict(commanded[after], commanded[before])[f])
        f_before, f_after = float(finger_force(tactile[before])[f]), float(finger_force(tactile[after])[f])
        records.append({"t": round(ts, 3), "finger": FINGERS[f], "step_rad": mag, "before": round(f_before, 4),
                        "measured": round(f_after, 4), "predicted": round(predicted, 4)})
    used = [r for r in records if r["before"] > min_force and r["measured"] > min_force]
    rel = [abs(r["predicted"] - r["measured"]) / r["measured"] for r in used]
    rel_change = [abs((r["predicted"] - r["before"]) - (r["measured"] - r["before"]))
                  / max(abs(r["measured"] - r["before"]), 1e-3) for r in used]
    ratio = [(r["measured"] - r["before"]) / (r["predicted"] - r["before"]) for r in used
             if abs(r["predicted"] - r["before"]) > 1e-3]
    per_finger = {}
    for finger in FINGERS:
        mine = [i for i, r in enumerate(used) if r["finger"] == finger]
        if mine:
            per_finger[finger] = {"steps": len(mine), "median_relative_error": float(np.median([rel[i] for i in mine])),
                                  "median_relative_error_of_change": float(np.median([rel_change[i] for i in mine]))}
    return {"object": name, "limits_row": spec.label_class, "contact_stiffness": row.contact_stiffness,
            "t_hold": t_hold, "settle_s": settle, "steps": len(records), "steps_in_contact": len(used),
            "median_relative_error": float(np.median(rel)) if rel else None,
            "median_relative_error_of_change": float(np.median(rel_change)) if rel_change else None,
            "median_measured_over_predicted_change": float(np.median(ratio)) if ratio else None,
            "per_finger": per_finger, "records": records}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limits", default=None, help="limits YAML (default: safety_qp/data/limits.yaml)")
    parser.add_argument("--objects", default="train")
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: sims/default.yaml), e.g. "
                                                        "one with safety: {contact_memory: 0}")
    parser.add_argument("--parts", default="ratio,wrong_label,force_model")
    parser.add_argument("--controller", choices=("scripted", "policy"), default="scripted",
                        help="the proposal's source in the ratio part (policy: the scenario's checkpoint, "
                             "default the shipped one); the other parts use the demonstrator")
    parser.add_argument("--force-model-objects", default="potato_chip_cylinder,plastic_tube,sponge,mayonnaise,"
                                                          "kitchen_paper",
                        help="objects of the step test (the first is the headline figure)")
    parser.add_argument("--records", action="store_true", help="include every step of the force-model test")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args(argv)

    parts = {p.strip() for p in args.parts.split(",") if p.strip()}
    base = _base_scenario(args.limits, args.scenario)
    objects = load_catalog().names(args.objects)
    start = time.perf_counter()
    report: Dict = {"benchmark": "safety_closed_loop", "machine": f"{platform.processor() or platform.machine()}, "
                    f"{os.cpu_count()} CPUs", "load_average": [round(x, 2) for x in os.getloadavg()],
                    "trials": args.trials, "seed": args.seed, "workers": args.workers,
                    "limits": args.limits or "safety_qp/data/limits.yaml", "duration": base.duration,
                    "scenario": args.scenario or "sims/default.yaml",
                    "controller": args.controller,
                    "safety": {k: getattr(base.safety, k) for k in
                               ("horizon", "contact_memory", "force_rise_time", "free_finger_speed",
                                "free_finger_engage", "free_finger_ramp", "max_joint_speed",
                                "contact_finger_speed")}}
    tasks = []
    if "ratio" in parts:
        ratio_base = copy.deepcopy(base)
        ratio_base.controller = args.controller
        tasks += closed_loop_tasks(ratio_base, objects, args.trials, args.seed)
    if "wrong_label" in parts:
        tasks += wrong_label_tasks(base, args.trials, args.seed)
    rows = _run_all(tasks, args.workers)
    if "ratio" in parts:
        report["ratio"] = summarise_ratio(rows, objects, load_limits(base.safety.limits or None).taxel_max)
    if "wrong_label" in parts:
        report["wrong_label"] = summarise_wrong_label(rows)
    if "force_model" in parts:
        checks = [force_model_check(base, name) for name in args.force_model_objects.split(",") if name]
        if not args.records:
            for c in checks:
                c.pop("records")
        report["force_model"] = {"goal_median_relative_error": 0.2, "headline": checks[0]["object"],
                                 "median_relative_error": checks[0]["median_relative_error"],
                                 "objects": {c["object"]: c for c in checks}}
    report["wall_s"] = round(time.perf_counter() - start, 1)
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return report


if __name__ == "__main__":
    main()
