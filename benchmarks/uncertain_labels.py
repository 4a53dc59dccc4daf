"""The cautious row while the labels are unsure: what its grip floor does for heavy and light objects.

    python benchmarks/uncertain_labels.py [--trials 3] [--workers 2] [--controller scripted|policy]
                                          [--heavy NAMES] [--light NAMES] [--out FILE]

The filter is told per-label probabilities with the weight unsure (0.5 light, 0.5 heavy; the
other pairs 0.97 sure of the object's), so the row in force is the cautious row over the light
and the heavy class (``safety_qp.row_in_force``). Each object runs under three filters:

- ``sure``: the object's own 0/1 labels (its class's row);
- ``cautious``: weight unsure, the shipped rule (the grip floor ``min(max_k G_k, T)``);
- ``min_floor``: weight unsure, the same cautious row with the floor of the lowest plausible
  class instead (0 here: a light class is plausible), the rule not chosen.

The proposals come from the scripted demonstrator (``--controller scripted``, the default),
which plans with 0/1 labels at the start, so the probabilities reach the filter alone, or from
the learned policy (``--controller policy``, the shipped checkpoint), which reads labels every
tick: told other labels than the filter's (the heavy objects) it reads its own 0/1 source, but
where it is told the object's labels (the light objects) it reads the filter's source, so the
probabilities then reach it too, as an estimator's would. Heavy objects
(``--heavy``) run with the demonstrator told the light class of the same hardness
and slipperiness (``controller_labels_override``): it squeezes as for a light object, so the
filter's floor is what holds the weight. Light objects (``--light``) run with the demonstrator
told their own labels: the cost of the heavy floor on an object that did not need it. Per
object and filter: successes, the peak total normal force over the object's own class's total
limit (``peak_over_true_limit``), the peak compression of soft objects (mm) and the clamped
fraction. Prints JSON (and writes it to ``--out``); nothing else is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import platform
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.scenario import load_scenario
from hybrid_ctrl.summary import episode_summary
from plant.labels import LABEL_PAIRS
from plant.objects import load_catalog
from safety_qp.limits import LimitsTable, load_limits

FILTERS = ("sure", "cautious", "min_floor")


class MinFloorTable(LimitsTable):
    """The shipped table with the rule not chosen: a cautious row's floor is the lowest plausible one."""

    def cautious_row(self, keys, object_name=None, unset=None):
        row = super().cautious_row(keys, object_name, unset)
        return dataclasses.replace(row, min_grip=min(self.row(k, object_name).min_grip for k in keys))


def weight_unsure(labels) -> np.ndarray:
    """The object's labels as probabilities: weight 0.5 / 0.5, the other pairs 0.97 sure."""
    p = np.where(np.asarray(labels, float) > 0.5, 0.97, 0.03)
    p[:2] = 0.5
    return p


def _light_names(spec) -> list:
    names = spec.label_names
    return [LABEL_PAIRS[0][0]] + names[1:]


def run_one(task) -> dict:
    name, kind, filt, trial, seed, controller = task
    scenario = load_scenario()
    scenario.recording, scenario.meshcat = False, False
    scenario.controller = controller
    scenario.station.object = name
    scenario.randomization.seed = seed
    scenario.safety.enabled = True
    spec = load_catalog().get(name)
    if kind == "heavy":
        scenario.controller_labels_override = _light_names(spec)
    hd = build_diagram(scenario, trial=trial)
    simulator = Simulator(hd.diagram)
    context = simulator.get_mutable_context()
    hd.setup_context(context)
    if filt != "sure":
        source = hd.controller.labels
        source.get_mutable_source_value(source.GetMyMutableContextFromRoot(context)).SetFromVector(
            weight_unsure(spec.labels))
    if filt == "min_floor":
        table = load_limits(scenario.safety.limits or None)
        hd.controller.safety.core.limits = MinFloorTable(dict(table.classes), table.taxel_max,
                                                         {k: dict(v) for k, v in table.objects.items()}, table.source)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(scenario.duration)
    summary = episode_summary(hd, context, time.perf_counter() - start)
    true_limit = load_limits(scenario.safety.limits or None).row(spec.label_class, name).total_max
    return {"object": name, "kind": kind, "filter": filt, "trial": trial, "success": bool(summary["success"]),
            "row": summary["safety_limits_row"], "total_limit": summary["safety_total_limit"],
            "peak_over_true_limit": summary["peak_total_normal_force"] / true_limit,
            "final_total": summary["final_total_normal_force"], "compression_peak_mm": summary["compression_peak_mm"],
            "clamped_fraction": summary["safety_clamped_fraction"]}


def summarise(rows) -> dict:
    out = {}
    for name in dict.fromkeys(r["object"] for r in rows):
        entry = {}
        for filt in FILTERS:
            mine = [r for r in rows if r["object"] == name and r["filter"] == filt]
            comp = [r["compression_peak_mm"] for r in mine if r["compression_peak_mm"] is not None]
            entry[filt] = {"success": f"{sum(r['success'] for r in mine)}/{len(mine)}",
                           "row": mine[0]["row"], "total_limit": mine[0]["total_limit"],
                           "peak_over_true_limit_max": round(max(r["peak_over_true_limit"] for r in mine), 3),
                           "final_total_mean": round(float(np.mean([r["final_total"] for r in mine])), 3),
                           "compression_peak_mm_mean": round(float(np.mean(comp)), 2) if comp else None,
                           "clamped_fraction_mean": round(float(np.mean([r["clamped_fraction"] for r in mine])), 3)}
        out[name] = {"kind": next(r["kind"] for r in rows if r["object"] == name), **entry}
    return out


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--controller", choices=("scripted", "policy"), default="scripted")
    parser.add_argument("--heavy", default="mayonnaise,saran_wrap")
    parser.add_argument("--light", default="plastic_tube,sponge")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    tasks = [(name, kind, filt, k, args.seed, args.controller)
             for kind, names in (("heavy", args.heavy), ("light", args.light)) for name in names.split(",") if name
             for filt in FILTERS for k in range(args.trials)]
    start = time.perf_counter()
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
            rows = list(pool.imap(run_one, tasks))
    else:
        rows = [run_one(t) for t in tasks]
    report = {"benchmark": "uncertain_labels", "machine": f"{platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} CPUs", "trials": args.trials, "seed": args.seed, "controller": args.controller,
              "objects": summarise(rows), "wall_s": round(time.perf_counter() - start, 1)}
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return report


if __name__ == "__main__":
    main()
