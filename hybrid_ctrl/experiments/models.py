"""Table I (Sec. V-A): models I-IV and gcn-compact, trained on the same demonstrations, in the
closed loop behind the safety filter.

Every model is trained by :func:`hybrid_ctrl.experiments.training.trained_checkpoint` (one
recipe, one seed, the expert's demonstrations of the 8 training objects; models I-III with a
CPU-sized FC head, named so in the table) and run as the shipped hybrid scenario
(``base.controller_scenario("hybrid")``) with ``policy.checkpoint`` set to it; the shipped
checkpoint is a reference row. The paper's test: the potato chip cylinder, success = palm to
object under 2 cm and orientation under 15 deg at the final posture, with the height error (the
palm distance) and orientation error as mean +- sd; 20 trials per model here (the paper: 5).
A second table runs every training object. All rows meet the same pose draws (seed
``run.seed + 20``); the chip cylinder's cell of the second table is the first trials of its
Table I batch (the same draws), so it is not run twice.

Trial batches are named by the checkpoint's content digest, so a retrained checkpoint never
reuses another's trials.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from hybrid_ctrl.experiments import base, training
from hybrid_ctrl.scenario import validate
from plant.objects import load_catalog

NAME = "models"
TITLE = "Graph layers against an MLP (Table I)"
PAPER = "Table I, Sec. V-A"
MODELS = ("model-i", "model-ii", "model-iii", "model-iv", "gcn-compact")
SHIPPED = "shipped"
OBJECT = "potato_chip_cylinder"
OBJECTS = "train"  # the catalog selection of the second table (the 8 training objects)
SEED_OFFSET = 20
CHIP_TRIALS = (2, 20)  # (quick, full) per model on the chip cylinder
OBJECT_TRIALS = (1, 5)  # (quick, full) per model on every training object
# the paper's Table I results (Sec. V-A), used when hybrid_ctrl.experiments.paper is absent
PAPER_TABLE_1 = {"model-i": (5, 5), "model-ii": (1, 5), "model-iii": (0, 5), "model-iv": (0, 5)}
PAPER_ERRORS = {"model-iv": "5 +- 0 cm, 0 +- 0 deg"}  # the only errors the paper states (never pinched)


def paper_table_1() -> Dict[str, tuple]:
    """model -> (successes, trials) of the paper's Table I (``data/paper.yaml`` where present)."""
    try:
        from hybrid_ctrl.experiments.paper import load_paper
    except ImportError:
        return dict(PAPER_TABLE_1)
    return {row.model: (row.successes, row.trials) for row in load_paper().table_1}


def _objects(run: base.ExperimentRun, names: Sequence[str]) -> List[str]:
    """``names``, cut as the run says (``ExperimentRun.objects`` where it has it)."""
    cut = getattr(run, "objects", None)
    return list(cut(names)) if callable(cut) else list(names)


def digest(path: Path) -> str:
    """The first 10 hex digits of the file's SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            h.update(block)
    return h.hexdigest()[:10]


def scenario_for(checkpoint: Optional[Path]):
    """The shipped hybrid scenario with ``policy.checkpoint`` = ``checkpoint`` (None: the shipped one)."""
    scenario = base.controller_scenario("hybrid")
    if checkpoint is not None:
        scenario.policy.checkpoint = str(checkpoint)
    return validate(scenario, f"experiment {NAME}: {checkpoint or 'shipped checkpoint'}")


def _parameters(checkpoint: Path) -> int:
    from learned_prior.checkpoint import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    return int(sum(p.numel() for p in model.parameters()))


def _training(info: Optional[dict]) -> Optional[dict]:
    """What the table shows of a ``training.json`` (None for the shipped checkpoint)."""
    if info is None:
        return None
    summary = info.get("summary") or {}
    return {"epoch_seconds": info.get("epoch_seconds"), "epochs": info.get("epochs"), "wall_s": info.get("wall_s"),
            "best_val": summary.get("best_val"), "best_epoch": summary.get("best_epoch"),
            "parameters": summary.get("parameters"), "recipe": info.get("recipe")}


def _verdict(stats: Dict[str, dict], paper: Dict[str, tuple]) -> str:
    ahead, behind, level = [], [], []
    for model, (k, n) in paper.items():
        if model not in stats:
            continue
        cell = stats[model]["chip"]
        lo, hi = cell["interval_95"]
        said = f"{training.PAPER_NAMES.get(model, model)} {cell['successes']}/{cell['trials']} (paper {k}/{n})"
        (level if lo <= k / n <= hi else ahead if cell["rate"] > k / n else behind).append(said)
    rates = [stats[m]["chip"]["rate"] for m in ("model-i", "model-ii", "model-iii", "model-iv") if m in stats]
    order = ("holds" if all(a >= b for a, b in zip(rates, rates[1:])) else "does not hold")
    parts = [f"{what}: {', '.join(items)}" for what, items in
             (("ahead of the paper", ahead), ("behind it", behind), ("level with it (inside our 95 % interval)",
                                                                        level)) if items]
    return "; ".join(parts) + f"; the paper's order (I >= II >= III >= IV) {order} on the chip cylinder."


def _plot(labels: List[str], stats: List[dict], paper: List[Optional[float]], path: Path) -> str:
    import matplotlib  # heavy, and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = [s["rate"] or 0.0 for s in stats]
    low = [r - s["interval_95"][0] for r, s in zip(rates, stats)]
    high = [s["interval_95"][1] - r for r, s in zip(rates, stats)]
    x = range(len(labels))
    fig, ax = plt.subplots(figsize=(8, 4.2), dpi=110)
    ax.bar(x, rates, yerr=[low, high], capsize=4, color="tab:blue", alpha=0.8, label="ours (95 % Wilson interval)")
    px = [i for i, p in enumerate(paper) if p is not None]
    if px:
        ax.scatter(px, [paper[i] for i in px], marker="D", color="black", zorder=3, label="paper (5 trials)")
    ax.set_xticks(list(x))
    ax.set_xticklabels(labels, rotation=20, ha="right", fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"success on the {OBJECT.replace('_', ' ')}")
    ax.set_title("Table I: success per model, behind the safety filter")
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path.name


def run(run: base.ExperimentRun) -> dict:
    started = time.time()
    paper = paper_table_1()
    chip_trials, object_trials = run.size(*CHIP_TRIALS), run.size(*OBJECT_TRIALS)
    objects = _objects(run, load_catalog().names(OBJECTS))
    others = [o for o in objects if o != OBJECT]
    seed = run.seed + SEED_OFFSET
    checkpoints = {m: training.trained_checkpoint(run, m) for m in MODELS}
    checkpoints[SHIPPED] = None
    stats, numbers, table_1, table_2, titles = {}, {}, [], [], []
    for key, checkpoint in checkpoints.items():
        scenario = scenario_for(checkpoint)
        path = checkpoint if checkpoint is not None else _shipped()
        stamp = digest(path)
        tag = f"{key}-{stamp}"
        chip = run.trials(NAME, f"{tag}-chip", scenario, [OBJECT], chip_trials, seed)
        rest = run.trials(NAME, f"{tag}-objects", scenario, others, object_trials, seed) if others else []
        by_object = {o: (chip[:object_trials] if o == OBJECT else [r for r in rest if r["object"] == o])
                     for o in objects}
        trained = _training(training.training_info(run, key)) if checkpoint is not None else None
        cell = {"chip": base.rate(chip),
                "height_error_cm": base.mean_sd([None if r["palm_distance"] is None else 100 * r["palm_distance"]
                                                 for r in chip]),
                "orientation_error_deg": base.mean_sd([r["orientation_error_deg"] for r in chip]),
                "objects": {o: base.rate(rows) for o, rows in by_object.items()},
                "all_objects": base.rate([r for rows in by_object.values() for r in rows]),
                "checkpoint": str(path), "digest": stamp,
                "parameters": trained["parameters"] if trained else _parameters(path),
                "training": trained}
        stats[key] = numbers[key] = cell
        title = training.model_title(key) if key != SHIPPED else "shipped checkpoint (gcn-compact, reference)"
        titles.append(title)
        theirs = paper.get(key)
        seconds = trained["epoch_seconds"] if trained else None
        loss = trained["best_val"] if trained else None
        table_1.append([title, f"{cell['parameters'] / 1e6:.1f} M" if cell["parameters"] else "-",
                        "-" if seconds is None else f"{seconds:.0f}", "-" if loss is None else f"{loss:.4f}",
                        base.fraction(cell["chip"]), base.pm(cell["height_error_cm"]),
                        base.pm(cell["orientation_error_deg"], 1),
                        f"{theirs[0]}/{theirs[1]}" if theirs else "-", PAPER_ERRORS.get(key, "-")])
        table_2.append([title] + [f"{v['successes']}/{v['trials']}" for v in cell["objects"].values()]
                       + [base.fraction(cell["all_objects"])])
    folder = run.folder(NAME)
    figure = _plot(titles, [stats[k]["chip"] for k in checkpoints],
                   [paper[k][0] / paper[k][1] if k in paper else None for k in checkpoints], folder / "success.png")
    epochs = run.size(*training.EPOCHS)
    recipe = (f"trained on the expert's demonstrations of the {len(load_catalog().names(training.DEMO_OBJECTS))} "
              f"training objects "
              f"({run.size(*training.DEMO_TRIALS)} per object, {training.DEMO_DURATION:g} s, pose seed "
              f"{training.DEMO_SEED}) with one recipe: {epochs} epochs, Adam lr {training.LR:g}, batch 100, target "
              f"{training.TARGET} 10 steps ahead, seed {training.SEED}; the paper: 5,000 epochs at lr 1e-5 on a V100")
    notes = [recipe,
             "CPU head: the paper's FC 8000-1000-120-50 on 384 x 112 node features is 344 M weights in its first layer "
             "alone (352 M parameters); models I-III keep the paper's graph layers with FC 500-120-50",
             "training (s): the summed epoch times (training and validation) on this machine's CPU",
             f"height error: the palm-to-object distance at the final posture (cm); {chip_trials} trials per model "
             f"on the {OBJECT} (the paper: 5), pose seed {seed}, every model behind the shipped safety filter"]
    trained_keys = [k for k in checkpoints if k != SHIPPED]
    best = max(trained_keys, key=lambda k: stats[k]["all_objects"]["rate"] or 0.0)
    overall = (f"Over the training objects the best model trained here is {training.model_title(best)}, "
               f"{base.fraction(stats[best]['all_objects'])}, against the shipped checkpoint's "
               f"{base.fraction(stats[SHIPPED]['all_objects'])}; the paper ran Table I on the chip cylinder alone.")
    tables = [base.Table(f"Table I: success on the {OBJECT}", ["model", "parameters", "training (s)",
                                                               "validation loss", "success", "height error (cm)",
                                                               "orientation error (deg)", "paper success",
                                                               "paper height / orientation error"],
                         table_1, verdict=_verdict(stats, paper), paper="table_1", notes=notes),
              base.Table("Every training object", ["model"] + objects + ["all"], table_2, verdict=overall,
                         notes=[f"{object_trials} trial(s) per object and model (pose seed {seed}); the "
                                f"{OBJECT}'s cell is the first {object_trials} of its Table I trials"])]
    value = base.result(NAME, TITLE, PAPER, run, tables, numbers, figures=[figure],
                        seeds={"trials": seed, "demonstrations": training.DEMO_SEED, "training": training.SEED},
                        started=started)
    base.write_result(run, value)
    return value


def _shipped() -> Path:
    from learned_prior.config import DEFAULT_CHECKPOINT

    return DEFAULT_CHECKPOINT
