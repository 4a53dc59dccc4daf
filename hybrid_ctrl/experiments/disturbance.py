"""The disturbance test (the paper's Sec. V-D): during the hold an experimenter pulls the held
object down or sideways; the grasp has recovered when the episode ends in success.

For each compared controller (:data:`hybrid_ctrl.experiments.base.CONTROLLERS`), each pull
direction (``down``: -z world, away from the palm; ``sideways``: +y world, across the hand:
:mod:`plant.object_pull`) and each magnitude of :data:`MAGNITUDES`, a batch of trials on the
training objects pulls the object at its centre of mass for :data:`PULL_DURATION` s from
:data:`ONSET` s of a :data:`EPISODE_DURATION` s episode (``station.pull``). A trial *recovers*
when the object was held at the onset (off the desk, within the success distance of the palm)
and the episode ends in success (:func:`hybrid_ctrl.summary.pull_summary`). Each controller
also runs a no-pull baseline: a 0 N pull, so that nothing pushes and the same held-at-onset and
displacement figures are measured.

The onset: the shipped hybrid and the policy alone hold every training object from 0.4-0.9 s;
the demonstrator (the state-feedback expert) reaches the palm at 4.6-5.5 s and its object
stops rising by 6.4 s (docs/station.md, "Pulling the object"). 6.5 s is in the hold of all
three, and the 10 s episode leaves 3.2 s after the pull to recover.

Recovery is reported as ``k/n (rate, lo-hi)`` with the 95 % Wilson interval, over all trials
(a trial not held at the onset counts as not recovered) and over the trials held at the onset.
The paper reports no number (a qualitative "recovered from a large pull"); the verdict holds
the hybrid's recovery at :data:`KEY_MAGNITUDE` N against :data:`GOAL`.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Sequence

from hybrid_ctrl.experiments import base
from hybrid_ctrl.scenario import validate
from plant.object_pull import ObjectPullConfig
from plant.objects import load_catalog

NAME = "disturbance"
TITLE = "Recovery from a pull on the held object"
PAPER = "Sec. V-D"

MAGNITUDES = (0.5, 1.0, 2.0, 3.0, 4.0)  # N (the catalog's heavy objects weigh 0.98 N)
DIRECTIONS = ("down", "sideways")
CONTROLLERS = base.CONTROLLERS
KEY_MAGNITUDE = 2.0  # N, the cells with the most trials and the verdict's
GOAL = 0.80  # the hybrid's recovery rate at KEY_MAGNITUDE the verdict is held against
EPISODE_DURATION = 10.0  # s
ONSET = ObjectPullConfig().onset  # s, 6.5: in the hold of every compared controller
PULL_DURATION = ObjectPullConfig().duration  # s, 0.3
FULL_TRIALS = 1  # per training object and cell (8 a cell) ...
FULL_KEY_TRIALS = 2  # ... and at KEY_MAGNITUDE and in the baseline (16 a cell)
QUICK_MAGNITUDES = (2.0, 4.0)  # N, the cells a quick run gives the other controllers than the hybrid
FIGURE = "recovery.png"


@dataclass
class Batch:
    """One trial batch: a controller, a pull (``magnitude`` 0: the no-pull baseline), the
    objects, trials per object and the pose seed."""

    name: str
    controller: str
    direction: str
    magnitude: float
    objects: List[str]
    trials: int
    seed: int

    @property
    def baseline(self) -> bool:
        return self.magnitude == 0.0


def training_objects() -> List[str]:
    return load_catalog().names("train")


def plan(run: base.ExperimentRun, objects: Sequence[str]) -> List[Batch]:
    """The batches of ``run``, each with its own seed ``run.seed + offset``.

    Full: every object in every batch, :data:`FULL_KEY_TRIALS` trials per object at
    :data:`KEY_MAGNITUDE` and in the baseline (16 trials a cell on the 8 training objects),
    :data:`FULL_TRIALS` elsewhere (8). Quick (about 2 minutes on one core): one trial of one
    object per batch, the object cycled over the cells (the same object for every controller
    in a cell, so the quick run touches every object); every cell of the hybrid, and of the
    other controllers the baseline and :data:`QUICK_MAGNITUDES` (their other cells stay empty)."""
    objects = list(objects)
    batches = []
    for c, controller in enumerate(CONTROLLERS):
        cells = [("down", 0.0)] + [(d, m) for d in DIRECTIONS for m in MAGNITUDES]
        for cell, (direction, magnitude) in enumerate(cells):
            key = magnitude == KEY_MAGNITUDE or magnitude == 0.0
            if run.quick and controller != "hybrid" and magnitude not in (0.0,) + QUICK_MAGNITUDES:
                continue
            if run.quick:
                names, trials = [objects[cell % len(objects)]], 1
            else:
                names, trials = objects, FULL_KEY_TRIALS if key else FULL_TRIALS
            name = f"{controller}-no-pull" if magnitude == 0.0 else f"{controller}-{direction}-{magnitude:g}N"
            batches.append(Batch(name, controller, direction, magnitude, names, trials,
                                 run.seed + 100 * (c + 1) + cell))
    return batches


def pull_scenario(controller: str, direction: str, magnitude: float, catalog=None):
    """The compared controller's scenario (:func:`base.controller_scenario`) with a
    :data:`EPISODE_DURATION` s episode and the pull at :data:`ONSET` s."""
    scenario = base.controller_scenario(controller, catalog)
    scenario.duration = EPISODE_DURATION
    scenario.station.pull = ObjectPullConfig(enabled=True, direction=direction, magnitude=float(magnitude),
                                             onset=ONSET, duration=PULL_DURATION)
    return validate(scenario, f"experiment {NAME} controller {controller}")


def _pull(row: dict) -> dict:
    return row.get("pull") or {}


def recovery(rows: Sequence[dict]) -> Dict[str, dict]:
    """:func:`base.rate` of recovery over ``all`` rows (not held at the onset: not recovered)
    and over the rows ``held`` at the onset (recovered: success at the end)."""
    held = [r for r in rows if _pull(r).get("held_at_onset")]
    return {"all": base.rate([{"success": bool(_pull(r).get("recovered"))} for r in rows]),
            "held": base.rate([{"success": bool(r["success"])} for r in held]),
            "held_at_onset": len(held),
            "max_displacement_mm": base.mean_sd([1e3 * _pull(r)["max_displacement"] for r in held
                                                 if _pull(r).get("max_displacement") is not None]),
            "errors": sum(1 for r in rows if r.get("error"))}


def plot_recovery(numbers: dict, path: Path) -> Path:
    """Recovery (over all trials) against the pull's magnitude, one panel per direction, one
    line per controller with its 95 % Wilson interval as error bars; 0 N is the baseline, and a
    cell without trials (a quick run's) is left out."""
    import matplotlib  # heavy, and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(DIRECTIONS), figsize=(5.2 * len(DIRECTIONS), 3.8), squeeze=False, sharey=True)
    for ax, direction in zip(axes[0], DIRECTIONS):
        for k, controller in enumerate(CONTROLLERS):
            cells = [numbers["baseline"][controller]] + [numbers["cells"][controller][direction][f"{m:g}"]
                                                         for m in MAGNITUDES]
            shift = 0.05 * (k - (len(CONTROLLERS) - 1) / 2)  # keep the error bars apart
            points = [(m + shift, c["all"]) for m, c in zip((0.0,) + tuple(MAGNITUDES), cells) if c["all"]["trials"]]
            rate = [c["rate"] for _, c in points]
            ax.errorbar([x for x, _ in points], rate, marker="o", capsize=3, label=base.CONTROLLER_NAMES[controller],
                        yerr=[[r - c["interval_95"][0] for r, (_, c) in zip(rate, points)],
                              [c["interval_95"][1] - r for r, (_, c) in zip(rate, points)]])
        ax.axhline(GOAL, color="grey", ls=":", lw=1)
        ax.set_xlabel("pull (N; 0: no pull)")
        ax.set_title(f"{direction} ({'-z' if direction == 'down' else '+y'} world), {PULL_DURATION:g} s at {ONSET:g} s",
                     fontsize=9)
        ax.set_ylim(-0.02, 1.05)
    axes[0][0].set_ylabel("recovered (success at the end, held at the onset)")
    axes[0][-1].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    path = Path(path)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    fig.savefig(partial, dpi=110)
    plt.close(fig)
    os.replace(partial, path)
    return path


def _against_goal(cell: dict) -> str:
    """Where a :func:`base.rate` cell stands against :data:`GOAL`."""
    if cell["rate"] is None:
        return "no trials"
    lo, hi = cell["interval_95"]
    where = "ahead of" if cell["rate"] >= GOAL else "behind"
    sure = (" (its interval clears it)" if lo >= GOAL else " (its interval lies below it)" if hi < GOAL
            else " (the goal lies inside its interval)")
    return f"{where} the goal {GOAL:.2f}{sure}"


def run(run: base.ExperimentRun) -> dict:
    started = time.time()
    objects = training_objects()
    batches = plan(run, objects)
    rows = {}
    for b in batches:
        scenario = pull_scenario(b.controller, b.direction, b.magnitude)  # the built-in catalog's objects
        rows[b.name] = run.trials(NAME, b.name, scenario, b.objects, b.trials, b.seed)
    numbers = {"onset_s": ONSET, "pull_duration_s": PULL_DURATION, "episode_duration_s": EPISODE_DURATION,
               "magnitudes_n": list(MAGNITUDES), "directions": list(DIRECTIONS), "controllers": list(CONTROLLERS),
               "objects": objects, "goal": GOAL, "key_magnitude_n": KEY_MAGNITUDE,
               "baseline": {}, "cells": {c: {d: {} for d in DIRECTIONS} for c in CONTROLLERS}}
    for c in CONTROLLERS:  # a cell the plan left out (a quick run's): no trials, shown as "-"
        for d in DIRECTIONS:
            for m in MAGNITUDES:
                numbers["cells"][c][d][f"{m:g}"] = {**recovery([]), "trials_per_object": 0, "objects": [], "seed": None}
    for b in batches:
        cell = {**recovery(rows[b.name]), "trials_per_object": b.trials, "objects": b.objects, "seed": b.seed}
        if b.baseline:
            numbers["baseline"][b.controller] = {**cell, "success": base.rate(rows[b.name])}
        else:
            numbers["cells"][b.controller][b.direction][f"{b.magnitude:g}"] = cell
    columns = ["controller", "direction"] + [f"{m:g} N" for m in MAGNITUDES]

    def table_rows(which: str) -> list:
        return [[base.CONTROLLER_NAMES[c], d] + [base.fraction(numbers["cells"][c][d][f"{m:g}"][which])
                                                for m in MAGNITUDES]
                for c in CONTROLLERS for d in DIRECTIONS]

    key = f"{KEY_MAGNITUDE:g}"
    hybrid = {d: numbers["cells"]["hybrid"][d][key]["all"] for d in DIRECTIONS} if "hybrid" in CONTROLLERS else {}
    numbers["hybrid_key_recovery"] = hybrid
    verdict = "; ".join(f"hybrid at {KEY_MAGNITUDE:g} N {d}: {base.fraction(cell)}, {_against_goal(cell)}"
                        for d, cell in hybrid.items())
    notes = [f"a {PULL_DURATION:g} s pull at the object's centre of mass from {ONSET:g} s of a "
             f"{EPISODE_DURATION:g} s episode; down: -z world (away from the palm), sideways: +y world "
             f"(across the hand, along the pads)",
             "recovered: held at the onset (off the desk, within 2 cm of the palm) and success at the end; "
             "cells: k/n (rate, 95 % Wilson interval)",
             f"the goal: the hybrid recovers from {KEY_MAGNITUDE:g} N in {GOAL:.0%} of trials (the paper: "
             f"qualitative, recovered from a large pull)"]
    tables = [
        base.Table("Recovery from a pull, all trials", columns, table_rows("all"), verdict=verdict,
                   paper="disturbance", notes=notes),
        base.Table("Recovery from a pull, trials held at the onset", columns, table_rows("held"),
                   paper="disturbance",
                   notes=["success at the end among the trials whose object was held when the pull began"]),
        base.Table("No-pull baseline (a 0 N pull)", ["controller", "held at the onset", "success",
                                                     "success, held at the onset"],
                   [[base.CONTROLLER_NAMES[c], f"{numbers['baseline'][c]['held_at_onset']}/"
                                               f"{numbers['baseline'][c]['all']['trials']}",
                     base.fraction(numbers["baseline"][c]["success"]), base.fraction(numbers["baseline"][c]["held"])]
                    for c in CONTROLLERS],
                   notes=["the same episodes and figures with nothing pulling: what the pull changes is "
                          "the difference"]),
        base.Table("Largest displacement during the pull and 0.5 s after (mm, trials held at the onset)",
                   columns, [[base.CONTROLLER_NAMES[c], d] + [base.pm(numbers["cells"][c][d][f"{m:g}"]
                                                                      ["max_displacement_mm"], 1)
                                                              for m in MAGNITUDES]
                             for c in CONTROLLERS for d in DIRECTIONS],
                   notes=["mean +- sd of the object's largest distance from its position at the onset"]),
    ]
    plot_recovery(numbers, run.folder(NAME) / FIGURE)
    value = base.result(NAME, TITLE, PAPER, run, tables, numbers, figures=[FIGURE],
                        seeds={"first": run.seed, "batches": {b.name: b.seed for b in batches}}, started=started)
    base.write_result(run, value)
    return value
