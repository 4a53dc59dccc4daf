"""The safety filter on and off for every label class: the shipped policy behind the OSQP filter
(the hybrid) against the same policy alone, on one training object per class.

Per class: success, the peak total normal force against the class's total limit (mean of each
trial's peak over the limit), the peak of all contact force (the skin's total plus the force that
landed away from its taxels), trials with a long excursion over 1.1x the limit, and for the soft
classes the peak compression. Both controllers meet the same pose draws (seed ``run.seed + 20``).
"""

import time

from hybrid_ctrl.experiments import base
from hybrid_ctrl.trials import long_excursions
from plant.objects import load_catalog

NAME = "safety"
TITLE = "The safety filter on and off, per label class"
PAPER = "no counterpart (the paper has no filter)"
SEED_OFFSET = 20
COMPARED = (("hybrid", "filter on (hybrid)"), ("policy", "filter off (policy alone)"))


def one_per_class(names, catalog=None):
    """The first object of each label class among ``names``, in the order met."""
    seen = {}
    for name in names:
        seen.setdefault(load_catalog(catalog).get(name).label_class, name)
    return seen


def _cell(value, digits=2, unit=""):
    return "-" if value is None else f"{value:.{digits}f}{unit}"


def run(run: base.ExperimentRun) -> dict:
    started = time.time()
    trials = run.size(1, 10)
    classes = dict(list(one_per_class(load_catalog().names("train")).items())[:run.max_objects or None])
    objects = list(classes.values())
    numbers, rows = {}, []
    batches = {c: run.trials(NAME, c, base.controller_scenario(c), objects, trials, run.seed + SEED_OFFSET)
               for c, _ in COMPARED}
    for cls, name in classes.items():
        numbers[cls] = {"object": name}
        for controller, label in COMPARED:
            mine = [r for r in batches[controller] if r["object"] == name]
            limit = next((r["safety_total_limit"] for r in mine if r["safety_total_limit"] is not None), None)
            ratio = base.mean_sd([r["safety_max_force_ratio"] for r in mine])
            everything = base.mean_sd([r["peak_all_contact_force"] for r in mine])
            squeeze = base.mean_sd([r["compression_peak_mm"] for r in mine])
            long_runs = sum(1 for r in mine if long_excursions(r))
            numbers[cls][controller] = {"success": base.rate(mine), "total_limit_n": limit,
                                        "peak_over_limit": ratio, "peak_all_contact_n": everything,
                                        "compression_peak_mm": squeeze, "runs_with_long_excursions": long_runs}
            rows.append([cls, name, label, base.fraction(base.rate(mine)), _cell(limit, 1, " N"),
                         base.pm(ratio), base.pm(everything), f"{long_runs}/{len(mine)}",
                         base.pm(squeeze) if "soft" in cls.split("-") else "-"])
    on = [r for r in batches["hybrid"]]
    off = [r for r in batches["policy"]]
    over = lambda rows: sum(1 for r in rows if (r["safety_max_force_ratio"] or 0) > 1.1)
    verdict = (f"Filter on: {base.fraction(base.rate(on))}, {over(on)}/{len(on)} trials peaking over 1.1x their "
               f"class limit; off: {base.fraction(base.rate(off))}, {over(off)}/{len(off)} over 1.1x.")
    table = base.Table("Filter on and off per label class",
                       ["class", "object", "controller", "success", "total limit", "peak / limit (mean +- sd)",
                        "all contact peak (N)", "long excursions", "compression peak (mm)"],
                       rows, verdict=verdict, paper="safety",
                       notes=[f"{trials} trials per object and controller; a long excursion: over 1.1x the "
                              f"class limit for more than 2 ticks"])
    value = base.result(NAME, TITLE, PAPER, run, [table], numbers, seeds={"trials": run.seed + SEED_OFFSET},
                        started=started)
    base.write_result(run, value)
    return value
