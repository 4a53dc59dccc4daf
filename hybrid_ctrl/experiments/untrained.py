"""Table II: the untrained objects, per label class, for the policy alone, the hybrid and the
demonstrator, beside the paper's Model I; the same table for a user catalog (``--catalog``).

Table II's layout: rows soft / hard, columns light-slippery, light-non-slippery,
heavy-slippery, heavy-non-slippery; each cell lists its objects with ``k/n`` (ours, then the
paper's where it has the object). Trials of object o use pose draws 0..n-1 of seed
``run.seed + 10`` for every controller, so the controllers meet the same poses.
"""

import time
from typing import Dict, List, Sequence

from hybrid_ctrl.experiments import base
from hybrid_ctrl.experiments.paper import load_paper
from plant.objects import load_catalog

NAME = "untrained"
TITLE = "Untrained objects (Table II)"
PAPER = "Table II, Sec. V-E"
SEED_OFFSET = 10
COLUMNS = [("light", "slippery"), ("light", "non_slippery"), ("heavy", "slippery"), ("heavy", "non_slippery")]


def class_cells(rows_by_object: Dict[str, List[dict]], classes: Dict[str, str], paper=None) -> List[List[str]]:
    """Table II's cells: one row per stiffness (soft, hard), one column per (weight, slip)."""
    table = []
    for stiffness in ("soft", "hard"):
        cells = [stiffness]
        for weight, slip in COLUMNS:
            key = f"{weight}-{stiffness}-{slip}"
            parts = []
            for name, cls in classes.items():
                if cls != key:
                    continue
                rows = rows_by_object[name]
                cell = f"{name} {sum(bool(r['success']) for r in rows)}/{len(rows)}"
                theirs = paper.table_2_of(name) if paper is not None else None
                if theirs is not None:
                    cell += f" (paper {theirs.successes}/{theirs.trials})"
                parts.append(cell)
            cells.append("; ".join(parts) or "-")
        table.append(cells)
    return table


def _batch(run: base.ExperimentRun, controller: str, objects: Sequence[str], trials: int, catalog=None,
           tag: str = "") -> List[dict]:
    scenario = base.controller_scenario(controller, catalog)
    return run.trials(NAME, f"{controller}{tag}", scenario, objects, trials, run.seed + SEED_OFFSET)


def _tables(run, objects, trials, catalog, paper, tag: str, label: str):
    classes = {n: load_catalog(catalog).get(n).label_class for n in objects}
    summary_rows, layouts, numbers = [], [], {}
    for controller in base.CONTROLLERS:
        rows = _batch(run, controller, objects, trials, catalog, tag)
        by_object = {n: [r for r in rows if r["object"] == n] for n in objects}
        overall = base.rate(rows)
        numbers[controller] = {"overall": overall, "objects": {n: base.rate(by_object[n]) for n in objects},
                               "peak_force_mean": base.mean_sd([r["peak_total_normal_force"] for r in rows])}
        cells = [base.CONTROLLER_NAMES[controller], base.fraction(overall)]
        if paper is not None:
            cells.append(f"{paper.table_2_total.successes}/{paper.table_2_total.trials} "
                         f"({paper.table_2_total.rate:.4f})")
        summary_rows.append(cells)
        layouts.append(base.Table(f"{label}: {base.CONTROLLER_NAMES[controller]}, per class",
                                  ["", *(f"{w}, {s.replace('_', '-')}" for w, s in COLUMNS)],
                                  class_cells(by_object, classes, paper), paper="table_2" if paper else ""))
    columns = ["controller", "success (k/n, rate, 95 % interval)"] + (["paper (Model I)"] if paper else [])
    return summary_rows, columns, layouts, numbers


def run(run: base.ExperimentRun) -> dict:
    started = time.time()
    paper = load_paper()
    trials = run.size(1, 5)
    objects = run.objects(load_catalog().names("untrained"))
    rows, columns, layouts, numbers = _tables(run, objects, trials, None, paper, "", "Untrained objects")
    hybrid = numbers["hybrid"]["overall"]
    gap = hybrid["rate"] - paper.table_2_total.rate
    lo, hi = hybrid["interval_95"]
    verdict = (f"The hybrid: {hybrid['rate']:.3f} ({lo:.3f}-{hi:.3f}) against the paper's "
               f"{paper.table_2_total.rate:.4f}: {'ahead' if gap > 0 else 'behind'} by {abs(gap) * 100:.1f} points"
               f"{'' if lo > paper.table_2_total.rate or hi < paper.table_2_total.rate else ' (the interval holds the paper’s rate)'}; "
               f"the demonstrator {numbers['demonstrator']['overall']['rate']:.3f}, the policy alone "
               f"{numbers['policy']['overall']['rate']:.3f}.")
    tables = [base.Table("Untrained objects: success per controller", columns, rows, verdict=verdict,
                         paper="table_2_total",
                         notes=[f"{len(objects)} objects x {trials} trials; the paper's Table II cells sum to "
                                f"{sum(r.successes for r in paper.table_2)}/80, its total says "
                                f"{paper.table_2_total.successes}/80"]),
              *layouts]
    all_numbers = {"catalog": "built-in", "trials_per_object": trials, "controllers": numbers}
    if run.catalog:
        user = load_catalog(run.catalog)
        user_objects = run.objects(user.names())
        urows, ucolumns, ulayouts, unumbers = _tables(run, user_objects, trials, run.catalog, None, "-catalog",
                                                      f"Catalog {user.source}")
        tables += [base.Table(f"Catalog {user.source}: success per controller", ucolumns, urows), *ulayouts]
        all_numbers["user_catalog"] = {"catalog": str(user.source), "controllers": unumbers}
    value = base.result(NAME, TITLE, PAPER, run, tables, all_numbers,
                        seeds={"trials": run.seed + SEED_OFFSET}, started=started)
    base.write_result(run, value)
    return value
