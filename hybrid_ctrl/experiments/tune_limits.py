"""Limit tuning: per label class, the lowest contact-force limits that still grasp.

For each label class that the chosen objects cover, the class row's ``finger_max`` and
``total_max`` (and those of any per-object override of an object of that class) are scaled by
each factor of ``scales``; every object of the class runs ``trials`` randomised episodes with
the safety filter on and those limits. A scale *reaches* the target when the class's success
rate (over its objects and trials) is at least ``target_success``. The scale kept is the lowest
one from which every larger swept scale reaches the target too (so a lucky low scale below a
failing one is not kept); where none does, the scale with the best success rate (the lowest of
equals) is kept and the class is flagged ``reached_target: false``. Other rows (the
``default`` row, classes without an object) keep their values; ``min_grip`` is capped at the
scaled ``total_max`` and ``contact_stiffness`` is never changed.

Outputs, next to ``out`` (``limits.yaml``): the tuned table (same schema as
``safety_qp/data/limits.yaml``, loadable by :func:`safety_qp.limits.load_limits`), ``<stem>.json``
(the whole sweep: every run's success, peak force and force ratio) and ``<stem>.png`` (per
class: success rate and the peak measured total force against the total limit).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.parallel import Backend, parallel_map, text_file
from hybrid_ctrl.scenario import Scenario
from hybrid_ctrl.trials import max_present, mean_present, trial_scenario
from plant.jsonio import write_json_atomic, write_text_atomic
from plant.objects import load_catalog
from safety_qp.limits import CLASS_KEYS, DEFAULT_KEY, LimitsTable, load_limits

DEFAULT_SCALES = (0.5, 0.7, 0.85, 1.0, 1.3)
SCALED_FIELDS = ("finger_max", "total_max")
RUN_KEYS = ("object", "label_class", "trial", "success", "peak_total_normal_force", "peak_taxel_normal_force",
            "compression_peak_mm",
            "safety_max_force_ratio", "safety_total_limit", "safety_fallbacks", "safety_clamped_fraction")


# ----------------------------------------------------------------------------- tables

def scale_table(table, key: str, factor: float, object_names: Sequence[str] = ()):
    """``table`` with class ``key``'s ``finger_max``/``total_max`` (and those of the per-object
    overrides of ``object_names``) multiplied by ``factor``; ``min_grip`` capped at the new
    ``total_max``."""

    if not factor > 0:
        raise ValueError(f"scale: expected a positive factor, got {factor!r}")
    classes = dict(table.classes)
    row = classes[key]
    total = row.total_max * factor
    classes[key] = dataclasses.replace(row, finger_max=row.finger_max * factor, total_max=total,
                                       min_grip=min(row.min_grip, total))
    objects = {name: dict(fields) for name, fields in table.objects.items()}
    for name in object_names:
        fields = objects.get(name)
        if not fields:
            continue
        for f in SCALED_FIELDS:
            if f in fields:
                fields[f] = fields[f] * factor
        if "min_grip" in fields and "total_max" in fields:
            fields["min_grip"] = min(fields["min_grip"], fields["total_max"])
    return LimitsTable(classes=classes, taxel_max=table.taxel_max, objects=objects, source=table.source)


def _num(value: float) -> str:
    """A plain YAML number (never exponent notation, which PyYAML reads as a string)."""
    text = f"{float(value):.6f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _fields_text(fields: Dict[str, float]) -> str:
    return "{" + ", ".join(f"{k}: {_num(v)}" for k, v in fields.items()) + "}"


def limits_yaml(table, header: str = "") -> str:
    """The table as YAML text in the schema of ``safety_qp/data/limits.yaml``."""

    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [f"taxel_max: {_num(table.taxel_max)}", "", "default:",
              f"  {_fields_text(table.classes[DEFAULT_KEY].fields())}", "", "classes:"]
    width = max(len(k) for k in CLASS_KEYS) + 1
    for key in CLASS_KEYS:
        lines.append(f"  {key + ':':{width}s} {_fields_text(table.classes[key].fields())}")
    lines.append("")
    if table.objects:
        lines.append("objects:")
        for name, fields in table.objects.items():
            lines.append(f"  {name}: {_fields_text(fields)}")
    else:
        lines.append("objects: {}")
    return "\n".join(lines) + "\n"


def write_limits(table, path: Path | str, header: str = "") -> Path:
    return write_text_atomic(path, limits_yaml(table, header))


# ----------------------------------------------------------------------------- selection

def choose_scale(rates: Dict[float, float], target: float) -> Tuple[float, bool]:
    """``(scale, reached)``: the lowest scale from which every larger scale's success rate is at
    least ``target``; if even the largest misses it, the best rate's lowest scale and False."""
    scales = sorted(rates)
    if not scales:
        raise ValueError("no scales")
    chosen = None
    for s in reversed(scales):
        if rates[s] >= target:
            chosen = s
        else:
            break
    if chosen is not None:
        return chosen, True
    best = max(rates.values())
    return min(s for s in scales if rates[s] == best), False


# ----------------------------------------------------------------------------- runs

def _run_one(task) -> dict:
    """One run's results; a simulation that fails (e.g. diverges) is a failed run carrying its
    error, as in :func:`hybrid_ctrl.evaluate.evaluate`. The task carries its scaled limits table
    as YAML text (the worker may be on another machine), written here to a local file."""
    scenario, trial, key, scale, limits_text = task
    scenario.safety.limits = str(text_file(limits_text, ".yaml"))

    try:
        summary = run_episode(scenario, trial=trial)
        row = {k: summary.get(k) for k in RUN_KEYS}
    except RuntimeError as error:
        row = {k: None for k in RUN_KEYS}
        row.update(object=scenario.station.object, trial=trial, success=False,
                   error=str(error).splitlines()[0][:300])
    row.update(class_key=key, scale=scale)
    return row


def _tasks(scenario: Scenario, classes: Dict[str, List[str]], scales, trials: int, seed: int, base) -> list:
    tasks = []
    for key, names in classes.items():
        for scale in scales:
            text = limits_yaml(scale_table(base, key, scale, names))
            for name in names:
                s = trial_scenario(scenario, name, seed)
                s.safety.enabled = True
                s.safety.labels_override = []
                tasks += [(s, k, key, float(scale), text) for k in range(trials)]
    return tasks


def sweep(scenario: Scenario, objects: Sequence[str], trials: int, seed: int = 0,
          scales: Sequence[float] = DEFAULT_SCALES, target_success: float = 0.9, workers: int = 1,
          base_limits: Optional[str] = None, progress: bool = False, backend: Optional[Backend] = None) -> dict:
    """Run the sweep on ``backend`` (default: ``workers`` local processes); returns the report
    (``classes``: per class the runs, rates and the kept scale; ``table``: the tuned
    :class:`safety_qp.limits.LimitsTable`, not JSON)."""

    if trials < 1:
        raise ValueError(f"trials: expected at least 1, got {trials}")
    scales = sorted({float(s) for s in scales})
    if not scales or min(scales) <= 0:
        raise ValueError(f"scales: expected positive factors, got {scales}")
    base_path = base_limits if base_limits is not None else (scenario.safety.limits or None)
    base = load_limits(base_path)
    catalog = load_catalog(scenario.station.catalog or None)
    classes: Dict[str, List[str]] = {}
    for name in objects:
        classes.setdefault(catalog.get(name).label_class, []).append(name)
    tasks = _tasks(scenario, classes, scales, trials, seed, base)
    results = parallel_map(_run_one, tasks, backend or workers, progress, "tune-limits", "run")
    report_classes = {}
    table = base
    for key, names in classes.items():
        rows = [r for r in results if r["class_key"] == key]
        per_scale = {}
        for scale in scales:
            runs = [r for r in rows if r["scale"] == scale]
            scaled = scale_table(base, key, scale, names)
            per_scale[scale] = {
                "scale": scale,
                "finger_max": scaled.classes[key].finger_max,
                "total_max": scaled.classes[key].total_max,
                "object_limits": {n: dict(scaled.objects[n]) for n in names if n in scaled.objects},
                "runs": len(runs),
                "successes": int(sum(bool(r["success"]) for r in runs)),
                "success_rate": sum(bool(r["success"]) for r in runs) / len(runs),
                "errors": sum(1 for r in runs if r.get("error")),
                "peak_total_normal_force_max": max_present(r["peak_total_normal_force"] for r in runs),
                "peak_total_normal_force_mean": mean_present(r["peak_total_normal_force"] for r in runs),
                "peak_taxel_normal_force_max": max_present(r.get("peak_taxel_normal_force") for r in runs),
                "effective_total_limit": _effective_limit(scaled, key, names),
                "max_force_ratio": max_present(r["safety_max_force_ratio"] for r in runs),
                "results": runs,
            }
        chosen, reached = choose_scale({s: v["success_rate"] for s, v in per_scale.items()}, target_success)
        table = scale_table(table, key, chosen, names)
        report_classes[key] = {"objects": names, "chosen_scale": chosen, "reached_target": reached,
                               "base": dataclasses.asdict(base.classes[key]),
                               "tuned": dataclasses.asdict(table.classes[key]),
                               "sweep": [per_scale[s] for s in scales]}
    return {
        "command": "tune-limits",
        "base_limits": base.source,
        "objects": list(objects),
        "trials_per_object": trials,
        "seed": seed,
        "scales": scales,
        "target_success": target_success,
        "duration": scenario.duration,
        "classes": report_classes,
        "table": table,
    }


def _effective_limit(table, key: str, names: Sequence[str]) -> float:
    """The smallest total limit the filter uses for the class's objects (overrides included)."""
    return min(table.row(key, name).total_max for name in names)


# ----------------------------------------------------------------------------- outputs

def plot_sweep(report: dict, path: Path | str) -> Path:
    """Per class, against the scale factor: success rate (bars, left axis) and, on the right
    axis, the peak measured total normal force (max and mean over the runs) with the total
    limit the filter used (the row's, or an object's override); the kept scale is marked."""
    import matplotlib  # heavy, and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(report["classes"])
    cols = min(4, max(1, len(keys)))
    rows = (len(keys) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.ravel()[len(keys):]:
        ax.axis("off")
    scales = report["scales"]
    width = 0.6 * (min(b - a for a, b in zip(scales, scales[1:])) if len(scales) > 1 else 0.3)
    for ax, key in zip(axes.ravel(), keys):
        entry = report["classes"][key]
        sweep = entry["sweep"]
        x = [s["scale"] for s in sweep]
        ax.bar(x, [s["success_rate"] for s in sweep], width=width, color="#9ecae1", label="success rate")
        ax.axhline(report["target_success"], color="#3182bd", ls=":", lw=1, label="target success")
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("scale of the class's force limits")
        ax.set_ylabel("success rate")
        right = ax.twinx()
        nan = float("nan")
        peak_max = [nan if s["peak_total_normal_force_max"] is None else s["peak_total_normal_force_max"] for s in sweep]
        peak_mean = [nan if s["peak_total_normal_force_mean"] is None else s["peak_total_normal_force_mean"]
                     for s in sweep]
        right.plot(x, peak_max, "o-", color="#e6550d", label="peak total force (max)")
        right.plot(x, peak_mean, "s--", color="#fdae6b", label="peak total force (mean)")
        right.plot(x, [s["effective_total_limit"] for s in sweep], "^-", color="grey", label="total limit")
        top = max([s["effective_total_limit"] for s in sweep] + [v for v in peak_max if v == v])
        right.set_ylim(0, 1.15 * top)
        right.set_ylabel("N")
        ax.axvline(entry["chosen_scale"], color="green" if entry["reached_target"] else "red", lw=1.2)
        ax.set_title(f"{key}: kept x{entry['chosen_scale']:g}" + ("" if entry["reached_target"] else " (missed)"),
                     fontsize=9)
    handles = ax.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    fig.legend(handles, [h.get_label() for h in handles], loc="lower center", ncol=5, fontsize=8)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def outputs_for(out: Path | str) -> Tuple[Path, Path, Path]:
    """(YAML, JSON, PNG) paths for ``--out``."""
    out = Path(out)
    return out, out.with_suffix(".json"), out.with_suffix(".png")


def tune_limits(scenario: Scenario, objects: Sequence[str], trials: int, out: Path | str, seed: int = 0,
                scales: Sequence[float] = DEFAULT_SCALES, target_success: float = 0.9, workers: int = 1,
                base_limits: Optional[str] = None, progress: bool = False, backend: Optional[Backend] = None) -> dict:
    """Run :func:`sweep`; write the sweep JSON and PNG next to ``out``, and the tuned limits YAML
    ``out`` only when every swept class reached ``target_success`` at some scale (a table with a
    class known to miss the target is not written; ``outputs.limits`` is then None)."""
    report = sweep(scenario, objects, trials, seed, scales, target_success, workers, base_limits, progress, backend)
    yaml_path, json_path, png_path = outputs_for(out)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    missed = [key for key, entry in report["classes"].items() if not entry["reached_target"]]
    if not missed:
        write_limits(report["table"], yaml_path, _limits_header(report, objects, trials, seed, scenario,
                                                                target_success, json_path, png_path))
        load_limits(yaml_path)  # what it wrote must load
    plot_sweep(report, png_path)
    data = {k: v for k, v in report.items() if k != "table"}
    data["missed_target"] = missed
    data["outputs"] = {"limits": None if missed else str(yaml_path), "json": str(json_path), "plot": str(png_path)}
    write_json_atomic(json_path, data)
    report["outputs"], report["missed_target"] = data["outputs"], missed
    return report


def _limits_header(report: dict, objects, trials: int, seed: int, scenario: Scenario, target_success: float,
                   json_path: Path, png_path: Path) -> str:
    lines = [f"Tuned by `hybrid-ctrl tune-limits` from {report['base_limits']}",
             f"objects {', '.join(objects)}; {trials} trial(s) each, seed {seed}, duration {scenario.duration:g} s;",
             f"scales {', '.join(f'{s:g}' for s in report['scales'])}; target success {target_success:g}.",
             "Kept per class (finger_max and total_max scaled; the sweep is in "
             f"{json_path.name}, {png_path.name}):"]
    lines += [f"  {key}: x{entry['chosen_scale']:g}" for key, entry in report["classes"].items()]
    return "\n".join(lines) + "\n"


def format_table(report: dict) -> str:
    lines = [f"{'class':26s} {'kept':>6s} {'total_max':>9s} {'finger_max':>10s}  success by scale"]
    for key, entry in report["classes"].items():
        rates = " ".join(f"{s['scale']:g}:{s['success_rate']:.2f}" for s in entry["sweep"])
        flag = "" if entry["reached_target"] else "  (target missed)"
        lines.append(f"{key:26s} {'x' + format(entry['chosen_scale'], 'g'):>6s} {entry['tuned']['total_max']:9.2f} "
                     f"{entry['tuned']['finger_max']:10.2f}  {rates}{flag}")
    return "\n".join(lines)
