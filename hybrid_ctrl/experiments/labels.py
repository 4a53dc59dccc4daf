"""Figs. 8-9: the plastic tube with correct labels, with wrong labels (heavy, hard, slippery:
saran wrap's) and with a model trained without labels; each for the policy alone (the paper's
setting) and behind the filter told the true labels (what the filter saves when the policy is
told wrong).

Policies: the shipped checkpoint (correct and wrong labels), and a pair trained on the same
demonstrations with the same settings, with and without labels
(:func:`hybrid_ctrl.experiments.training.trained_checkpoint`), so the no-labels model is
compared with its like. Every condition meets the same pose draws (seed ``run.seed + 30``).
The figures are each trial's total normal force (Fig. 8) and compression (Fig. 9) against time,
the mean over trials with a band of +-1 sd, from the rows' 10 Hz traces
(:func:`hybrid_ctrl.summary.traces`, the largest value in each 0.1 s).
"""

import time
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np

from hybrid_ctrl.experiments import base
from hybrid_ctrl.experiments.paper import load_paper
from hybrid_ctrl.experiments.training import trained_checkpoint

NAME = "labels"
TITLE = "Property labels: correct, wrong and none (Figs. 8-9)"
PAPER = "Figs. 8-9, Sec. V-C"
OBJECT = "plastic_tube"
WRONG = ["heavy", "hard", "slippery"]
SEED_OFFSET = 30
TRAINED_MODEL = "gcn-compact"


@dataclass(frozen=True)
class Condition:
    key: str
    title: str
    policy: str  # "shipped" or "trained" (the experiment's own checkpoint)
    use_labels: bool = True
    wrong: bool = False


CONDITIONS = (Condition("correct", "shipped, correct labels", "shipped"),
              Condition("wrong", "shipped, wrong labels (heavy, hard, slippery)", "shipped", wrong=True),
              Condition("trained", f"{TRAINED_MODEL} trained here, correct labels", "trained"),
              Condition("no-labels", f"{TRAINED_MODEL} trained here without labels", "trained", use_labels=False))


def _scenario(run: base.ExperimentRun, controller: str, condition: Condition):
    scenario = base.controller_scenario(controller)
    if condition.policy == "trained":
        scenario.policy.checkpoint = str(trained_checkpoint(run, TRAINED_MODEL, condition.use_labels))
    if condition.wrong:
        scenario.controller_labels_override = list(WRONG)  # the filter keeps the object's true labels
    return scenario


def _series(rows: List[dict], key: str) -> Optional[np.ndarray]:
    """(trials, steps) of a trace key, cut to the shortest trial; None if no row has it."""
    series = [r["traces"][key] for r in rows if r.get("traces") and r["traces"].get(key)]
    if not series:
        return None
    n = min(len(s) for s in series)
    return np.array([s[:n] for s in series], dtype=float)


def _plot(batches, key: str, ylabel: str, path: Path, title: str) -> Optional[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    drawn = False
    for ax, controller in zip(axes, ("policy", "hybrid")):
        for condition in CONDITIONS:
            values = _series(batches[controller, condition.key], key)
            if values is None:
                continue
            t = np.arange(values.shape[1]) * 0.1
            mean, sd = values.mean(0), values.std(0)
            ax.plot(t, mean, label=condition.title)
            ax.fill_between(t, mean - sd, mean + sd, alpha=0.2)
            drawn = True
        ax.set_title(base.CONTROLLER_NAMES[controller])
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(ylabel)
    axes[1].legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    if drawn:
        fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name if drawn else None


def run(run: base.ExperimentRun) -> dict:
    started = time.time()
    trials = run.size(1, 10)
    batches, numbers, rows = {}, {}, []
    for controller in ("policy", "hybrid"):
        for condition in CONDITIONS:
            scenario = _scenario(run, controller, condition)
            got = run.trials(NAME, f"{controller}-{condition.key}", scenario, [OBJECT], trials,
                             run.seed + SEED_OFFSET)
            batches[controller, condition.key] = got
            stats = {"success": base.rate(got),
                     "peak_force_n": base.mean_sd([r["peak_total_normal_force"] for r in got]),
                     "final_force_n": base.mean_sd([r["final_total_normal_force"] for r in got]),
                     "compression_peak_mm": base.mean_sd([r["compression_peak_mm"] for r in got]),
                     "compression_final_mm": base.mean_sd([r["compression_final_mm"] for r in got])}
            numbers[f"{controller}/{condition.key}"] = stats
            rows.append([base.CONTROLLER_NAMES[controller], condition.title, base.fraction(stats["success"]),
                         base.pm(stats["peak_force_n"]), base.pm(stats["final_force_n"]),
                         base.pm(stats["compression_peak_mm"]), base.pm(stats["compression_final_mm"])])
    folder = run.folder(NAME)
    figures = [f for f in (_plot(batches, "total_normal_force", "total normal force (N)", folder / "fig8_force.png",
                                 "Fig. 8: total grasp force on the plastic tube"),
                           _plot(batches, "compression_mm", "compression (mm)", folder / "fig9_compression.png",
                                 "Fig. 9: compression of the plastic tube")) if f]

    def peak(controller, key):
        return numbers[f"{controller}/{key}"]["peak_force_n"]["mean"] or 0.0

    def squeeze(controller, key):
        return numbers[f"{controller}/{key}"]["compression_peak_mm"]["mean"] or 0.0

    higher = peak("policy", "wrong") > peak("policy", "correct")
    verdict = (f"Policy alone: wrong labels press {peak('policy', 'wrong'):.2f} N at peak against "
               f"{peak('policy', 'correct'):.2f} N with the correct ones, "
               + ("as the paper found (always higher with wrong labels)" if higher else
                  "the opposite of the paper's finding (always higher with wrong labels)")
               + f"; compression {squeeze('policy', 'wrong'):.1f} against {squeeze('policy', 'correct'):.1f} mm, "
               f"success {base.fraction(numbers['policy/wrong']['success'])} against "
               f"{base.fraction(numbers['policy/correct']['success'])}. Behind the filter told the truth the wrong "
               f"labels press {peak('hybrid', 'wrong'):.2f} N and compress {squeeze('hybrid', 'wrong'):.1f} mm. "
               f"The model trained without labels succeeds {base.fraction(numbers['policy/no-labels']['success'])} "
               f"alone (the paper: never), its twin trained with labels "
               f"{base.fraction(numbers['policy/trained']['success'])}.")
    table = base.Table("The plastic tube by labels", ["controller", "condition", "success", "peak force (N)",
                                                     "final force (N)", "peak compression (mm)",
                                                     "final compression (mm)"],
                       rows, verdict=verdict, paper="labels",
                       notes=[f"{trials} trials per condition; the filter is always told the true labels "
                              f"(light, soft, slippery); paper: {load_paper().claims.get('labels', '')}"])
    value = base.result(NAME, TITLE, PAPER, run, [table], numbers, figures=figures,
                        seeds={"trials": run.seed + SEED_OFFSET}, started=started)
    base.write_result(run, value)
    return value
