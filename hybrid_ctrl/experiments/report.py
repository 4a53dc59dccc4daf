"""``report.md`` and ``report.json`` from the experiments' results in a folder.

The report is the paper's Section V as a document: per experiment its tables (ours beside the
paper's numbers), the one-line verdict under each table, its figures, seeds, the commands that
produced it and its wall time; experiments not run are listed as such. ``report.json`` holds
every result and the paper's numbers, so every figure of the report is in one file.
"""

import dataclasses
from pathlib import Path
from typing import Dict, List

from hybrid_ctrl.experiments import base
from hybrid_ctrl.experiments.paper import load_paper
from plant.jsonio import write_json_atomic, write_text_atomic

ORDER = ("models", "labels", "features", "disturbance", "untrained", "safety")


def _cell(value) -> str:
    text = "-" if value is None else (f"{value:.3g}" if isinstance(value, float) else str(value))
    return text.replace("|", "\\|").replace("\n", " ")


def markdown_table(table: Dict) -> List[str]:
    lines = [f"### {table['title']}", "", "| " + " | ".join(_cell(c) for c in table["columns"]) + " |",
             "|" + "---|" * len(table["columns"])]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in table["rows"]]
    lines.append("")
    if table.get("verdict"):
        lines += [f"**{table['verdict']}**", ""]
    lines += [f"- {note}" for note in table.get("notes", [])]
    return lines + ([""] if table.get("notes") else [])


def _seed_text(key: str, value) -> str:
    """``key value``; a table of seeds per batch as its range (each batch's is in report.json)."""
    if isinstance(value, dict) and value:
        return f"{key}: {len(value)} batches, seeds {min(value.values())}-{max(value.values())} (each in report.json)"
    return f"{key} {value}"


def _section(result: Dict, claims: Dict[str, str]) -> List[str]:
    lines = [f"## {result['title']}", "", f"Paper: {result['paper']}." + (" Quick run (fewer trials)."
                                                                         if result.get("quick") else ""), ""]
    claim = claims.get(result["name"])
    if claim:
        lines += [f"> {claim}", ""]
    for table in result["tables"]:
        lines += markdown_table(table)
    for figure in result.get("figures", []):
        lines += [f"![{figure}]({result['name']}/{figure})", ""]
    seeds = ", ".join(_seed_text(k, v) for k, v in (result.get("seeds") or {}).items())
    spent = result.get("trial_time") or {}
    lines += [f"Seeds: {seeds or '-'}." + (f" Its {spent['trials']} trials took {spent['seconds'] / 60:.1f} min of wall "
                                          f"time over {spent['invocations']} invocation(s)." if spent.get("trials") else "")]
    if result.get("commands"):
        lines += ["", "```", *result["commands"], "```"]
    return lines + [""]


def write_report(out: Path | str) -> Path:
    """Write ``out/report.md`` and ``out/report.json`` from ``out/*/result.json``; -> report.md."""
    out = Path(out)
    results = {r["name"]: r for r in base.read_results(out)}
    paper = load_paper()
    names = [n for n in ORDER if n in results] + sorted(set(results) - set(ORDER))
    missing = [n for n in ORDER if n not in results]
    lines = ["# The paper's experiments, reproduced in simulation", "",
             f"Against {paper.source}. Each section sets our figures beside the paper's; success is the paper's "
             f"(palm to object under 2 cm, tilt under 15 deg at the end), rates carry 95 % Wilson intervals. "
             f"The paper ran a real hand; these runs are Drake simulations.", ""]
    if any(results[n].get("quick") for n in names):
        lines += ["This report holds quick runs (`--quick`: fewer trials, the same tables): its rates are "
                  "a smoke test, not evidence.", ""]
    if missing:
        lines += [f"Not run: {', '.join(missing)} (`hybrid-ctrl experiment NAME --out {out}`).", ""]
    total = sum((results[n].get("trial_time") or {}).get("seconds") or 0 for n in names)
    lines += [f"Wall time spent running the trials, over every invocation: {total / 60:.1f} min "
              f"(training and data collection not included; each experiment's section has its own).", ""]
    for name in names:
        lines += _section(results[name], paper.claims)
    path = out / "report.md"
    write_text_atomic(path, "\n".join(lines))
    write_json_atomic(out / "report.json", {"experiments": results, "not_run": missing,
                                            "paper": dataclasses.asdict(paper)})
    return path
