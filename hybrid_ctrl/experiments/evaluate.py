"""Evaluation: N randomised trials per object, per-object and overall success rates.

Trial k of object o uses the scenario's randomisation with trial index k, so a run is
reproducible from (scenario, seed). The episodes run on a backend (:mod:`hybrid_ctrl.parallel`:
spawned processes or a Ray cluster), with equal results on each.
"""

import sys
from pathlib import Path
from typing import Dict, List, Optional

from hybrid_ctrl.controller import load_safety_limits
from hybrid_ctrl.parallel import Backend
from hybrid_ctrl.scenario import Scenario, estimator_checkpoint, policy_checkpoint
from hybrid_ctrl.trials import (finished_in_partial, wilson_interval, long_excursions, max_present, mean_present, median_present,
                                partial_path, run_trials)
from plant.jsonio import write_json_atomic


def evaluate(scenario: Scenario, objects: List[str], trials: int, seed: int, workers: int = 1,
             progress: bool = True, backend: Optional[Backend] = None,
             report_path: Optional[Path | str] = None) -> Dict:
    """Run ``trials`` episodes per object on ``backend`` (default: ``workers`` local processes);
    returns per-trial results (in the order object, trial) and success rates.

    ``report_path``: where the report will be written; finished trials are kept beside it
    (:func:`hybrid_ctrl.trials.partial_path`) as they finish, so an interrupted evaluation
    (Ctrl-C, SIGTERM) keeps them and the same command resumes; :func:`write_report` removes
    that file once the report is written."""
    taxel_max = load_safety_limits(scenario).taxel_max  # the skin's own limit, N on one taxel
    partial = partial_path(report_path) if report_path else None
    try:
        results = run_trials(scenario, objects, trials, seed, backend or workers, progress, "evaluate", partial)
    except KeyboardInterrupt:
        if partial is not None:
            print(f"\ninterrupted: {partial} holds {finished_in_partial(partial)} finished trial(s); "
                  f"run the same command again to resume", file=sys.stderr)
        else:
            print("\ninterrupted (add --json PATH to keep finished trials and resume)", file=sys.stderr)
        raise
    per_object = {}
    for name in objects:
        rows = [r for r in results if r["object"] == name]
        per_object[name] = {
            "label_class": rows[0]["label_class"],
            "trials": len(rows),
            "successes": sum(r["success"] for r in rows),
            "success_rate": sum(r["success"] for r in rows) / len(rows),
            "errors": sum(1 for r in rows if r.get("error")),
            "peak_total_normal_force_mean": mean_present(r["peak_total_normal_force"] for r in rows),
            # the skin's total plus the force that landed away from its taxels (simulation only)
            "peak_all_contact_force_mean": mean_present(r.get("peak_all_contact_force") for r in rows),
            "compression_peak_mm_mean": mean_present(r["compression_peak_mm"] for r in rows),
            "peak_taxel_normal_force_max": max_present(r["peak_taxel_normal_force"] for r in rows),
            "trials_over_taxel_limit": sum(1 for r in rows if r["peak_taxel_normal_force"] is not None
                                           and r["peak_taxel_normal_force"] > taxel_max),
            "peak_ratio_mean": mean_present(r["safety_max_force_ratio"] for r in rows),
            "clamped_fraction_mean": mean_present(r["safety_clamped_fraction"] for r in rows),
            "long_excursions": sum(long_excursions(r) for r in rows),
            **estimate_rates(rows),
        }
    return {
        "controller": scenario.controller,
        **({"policy_checkpoint": str(policy_checkpoint(scenario.policy)), "policy_blend": scenario.policy.blend}
           if scenario.controller == "policy" else {}),
        "seed": seed,
        "trials_per_object": trials,
        "taxel_limit": taxel_max,
        "objects": per_object,
        "success_rate": sum(r["success"] for r in results) / max(1, len(results)),
        "success_interval_95": list(wilson_interval(sum(bool(r["success"]) for r in results), len(results))),
        "median_peak_ratio": median_present(r["safety_max_force_ratio"] for r in results),
        "runs_with_long_excursions": sum(1 for r in results if long_excursions(r)),
        "labels": scenario.labels,
        **({"label_estimator": str(estimator_checkpoint(scenario.label_estimator)), **estimate_rates(results)}
           if scenario.labels == "estimated" else {}),
        "results": results,
    }


ESTIMATE_PAIRS = ("weight", "hardness", "slipperiness")


def estimate_rates(rows: List[Dict]) -> Dict:
    """With estimated labels: ``estimate_correct`` and ``estimate_confident`` (fractions of the
    rows, per pair and ``all``) and ``estimate_confident_at_median`` (s after first contact,
    per pair); {} when no row has a ``label_estimate``."""
    blocks = [r["label_estimate"] for r in rows if r.get("label_estimate")]
    if not blocks:
        return {}
    correct = {k: sum(b[k]["correct"] for b in blocks) / len(blocks) for k in ESTIMATE_PAIRS}
    correct["all"] = sum(b["all_correct"] for b in blocks) / len(blocks)
    confident = {k: sum(b[k]["confident_at"] is not None for b in blocks) / len(blocks) for k in ESTIMATE_PAIRS}
    confident["all"] = sum(b["all_confident"] for b in blocks) / len(blocks)
    at = {k: median_present(b[k]["confident_at"] for b in blocks) for k in ESTIMATE_PAIRS}
    return {"estimate_correct": correct, "estimate_confident": confident, "estimate_confident_at_median": at}


def write_report(report: Dict, path: Optional[Path | str]) -> None:
    if path:
        write_json_atomic(path, report)
        partial_path(path).unlink(missing_ok=True)  # the report holds every trial now


def format_table(report: Dict) -> str:
    lines = [f"{'object':24s} {'class':32s} {'success':>8s} {'peak F (N)':>11s} {'all contact (N)':>16s} "
             f"{'squeeze (mm)':>13s} {'taxel max (N)':>14s} {'over taxel limit':>17s}"]
    for name, row in report["objects"].items():
        squeeze = f"{row['compression_peak_mm_mean']:.1f}" if row["compression_peak_mm_mean"] is not None else "-"
        force = f"{row['peak_total_normal_force_mean']:.2f}" if row["peak_total_normal_force_mean"] is not None else "-"
        everything = row.get("peak_all_contact_force_mean")
        everything = f"{everything:.2f}" if everything is not None else "-"
        taxel = row.get("peak_taxel_normal_force_max")
        taxel = f"{taxel:.2f}" if taxel is not None else "-"
        over = f"{row.get('trials_over_taxel_limit', 0)}/{row['trials']}"
        errors = f"  ({row['errors']} failed to simulate)" if row["errors"] else ""
        lines.append(f"{name:24s} {row['label_class']:32s} {row['successes']:>3d}/{row['trials']:<4d} "
                     f"{force:>11s} {everything:>16s} {squeeze:>13s} {taxel:>14s} {over:>17s}{errors}")
    lines.append("peak F: the skin's total normal force; all contact: plus the force that landed away from "
                 "the taxels (simulation only); both means of each trial's peak")
    if "taxel_limit" in report:
        lines.append(f"taxel max: the hardest-pressed taxel of any trial (the skin's limit: {report['taxel_limit']:g} N)")
    if report.get("estimate_correct"):
        right, sure = report["estimate_correct"], report["estimate_confident"]
        lines.append("labels estimated from touch: right at the end " +
                     ", ".join(f"{k} {right[k]:.3f}" for k in (*ESTIMATE_PAIRS, "all")) + "; confident " +
                     ", ".join(f"{k} {sure[k]:.3f}" for k in (*ESTIMATE_PAIRS, "all")))
    lo, hi = report.get("success_interval_95", (None, None))
    interval = f" (95 % Wilson interval {lo:.3f}-{hi:.3f})" if lo is not None else ""
    lines.append(f"overall success rate: {report['success_rate']:.3f}{interval}")
    return "\n".join(lines)
