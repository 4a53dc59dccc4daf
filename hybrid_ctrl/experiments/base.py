"""What every experiment of ``hybrid-ctrl experiment`` shares: its run settings, cached trial
batches and the result it writes.

An experiment is a module with ``NAME``, ``TITLE``, ``PAPER`` (the section of the paper it
reproduces) and ``run(run: ExperimentRun) -> dict``. ``run`` returns :func:`result`'s dict;
:func:`write_result` puts it in ``<out>/<NAME>/result.json``, where ``hybrid-ctrl report``
finds it. Every trial batch goes through :meth:`ExperimentRun.trials`, which appends each
finished trial to ``<out>/<NAME>/trials/<batch>.jsonl`` (:func:`hybrid_ctrl.trials.run_trials`'
partial file): a rerun of the same command takes the trials that file holds and runs only the
rest, so an interrupted experiment loses at most the trials in flight.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from hybrid_ctrl.parallel import Backend
from hybrid_ctrl.scenario import Scenario, load_scenario, use_catalog, validate
from hybrid_ctrl.trials import finished_in_partial, run_trials, wilson_interval
from plant.config import check_name
from sims import scenario_path as sims_path
from plant.jsonio import strict, write_json_atomic

RESULT_FILE = "result.json"


@dataclass
class ExperimentRun:
    """One invocation's settings. ``out``: the report folder (each experiment writes into
    ``out/NAME``); ``quick``: fewer trials, the same tables; ``seed``: the first trial seed
    (each batch adds its own offset, so batches never share pose draws)."""

    out: Path
    quick: bool = False
    backend: Backend | int = 1
    progress: bool = True
    seed: int = 2300
    catalog: Optional[str] = None  # a user catalog (the untrained experiment's second table)
    commands: List[str] = field(default_factory=list)  # filled by the command line: how it ran
    # smoke runs and tests: at most this many objects per batch, episodes this long (s)
    max_objects: Optional[int] = None
    duration: Optional[float] = None

    def folder(self, name: str) -> Path:
        path = Path(self.out) / name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def size(self, quick: int, full: int) -> int:
        """``quick`` in a --quick run, else ``full``."""
        return quick if self.quick else full

    def objects(self, names: Sequence[str]) -> List[str]:
        """``names``, cut to ``max_objects`` when that is set."""
        return list(names)[:self.max_objects] if self.max_objects else list(names)

    def trials(self, experiment: str, batch: str, scenario: Scenario, objects: Sequence[str], trials: int,
               seed: int) -> List[dict]:
        """Rows of ``trials`` trials per object (:func:`hybrid_ctrl.trials.run_trials`), cached in
        ``out/<experiment>/trials/<batch>.jsonl``: trials already there are not run again."""
        check_name(batch, "experiment", "batch")
        cache = self.folder(experiment) / "trials" / f"{batch}.jsonl"
        if self.duration is not None:
            scenario = copy.deepcopy(scenario)
            scenario.duration = float(self.duration)
        before = finished_in_partial(cache)
        began = time.time()
        rows = run_trials(scenario, list(objects), trials, seed, self.backend, self.progress,
                          f"{experiment}: {batch}", cache)
        ran = finished_in_partial(cache) - before
        if ran > 0:
            _add_trial_time(cache.parent, batch, ran, time.time() - began)
        return rows


TRIAL_TIME_FILE = "time.json"


def _add_trial_time(folder: Path, batch: str, trials: int, seconds: float) -> None:
    """Add one invocation's trials and wall seconds to ``folder/time.json`` (per batch)."""
    path = folder / TRIAL_TIME_FILE
    spent = json.loads(path.read_text()) if path.is_file() else {}
    entry = spent.setdefault(batch, {"trials": 0, "seconds": 0.0, "invocations": 0})
    entry.update(trials=entry["trials"] + trials, seconds=round(entry["seconds"] + seconds, 1),
                 invocations=entry["invocations"] + 1)
    write_json_atomic(path, spent)


def trial_time(run: "ExperimentRun", name: str) -> dict:
    """Trials run and wall seconds spent running them, over every invocation of ``name``."""
    path = Path(run.out) / name / "trials" / TRIAL_TIME_FILE
    spent = json.loads(path.read_text()) if path.is_file() else {}
    return {"trials": sum(e["trials"] for e in spent.values()),
            "seconds": round(sum(e["seconds"] for e in spent.values()), 1),
            "invocations": max((e["invocations"] for e in spent.values()), default=0)}


CONTROLLERS = ("hybrid", "policy", "demonstrator")
CONTROLLER_NAMES = {"hybrid": "hybrid (policy behind the filter)", "policy": "policy alone",
                    "demonstrator": "demonstrator (state-feedback expert)"}


def controller_scenario(name: str, catalog: Optional[str] = None) -> Scenario:
    """The shipped scenario of a compared controller: ``hybrid`` (sims/default.yaml, the
    shipped policy behind the filter), ``policy`` (the same without the filter) or
    ``demonstrator`` (sims/expert.yaml: the state-feedback expert, no filter)."""
    if name not in CONTROLLERS:
        raise KeyError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")
    scenario = load_scenario(sims_path("expert") if name == "demonstrator" else None, check=False)
    if name == "policy":
        scenario.safety.enabled = False
    if catalog:
        use_catalog(scenario, catalog)
    return validate(scenario, f"experiment controller {name}")


def rate(rows: Sequence[dict]) -> dict:
    """Successes, trials, rate and 95 % Wilson interval of ``rows``."""
    n = len(rows)
    k = sum(bool(r["success"]) for r in rows)
    lo, hi = wilson_interval(k, n)
    return {"successes": k, "trials": n, "rate": k / n if n else None, "interval_95": [lo, hi]}


def fraction(cell: dict) -> str:
    """``k/n (rate, lo-hi)`` of a :func:`rate` dict, as a table cell."""
    if not cell["trials"]:
        return "-"
    lo, hi = cell["interval_95"]
    return f"{cell['successes']}/{cell['trials']} ({cell['rate']:.2f}, {lo:.2f}-{hi:.2f})"


def mean_sd(values: Sequence[Optional[float]]) -> dict:
    """Mean and sample standard deviation of the values present (None skipped)."""
    xs = [float(v) for v in values if v is not None]
    if not xs:
        return {"mean": None, "sd": None, "n": 0}
    mean = sum(xs) / len(xs)
    sd = (sum((x - mean) ** 2 for x in xs) / (len(xs) - 1)) ** 0.5 if len(xs) > 1 else 0.0
    return {"mean": mean, "sd": sd, "n": len(xs)}


def pm(cell: dict, digits: int = 2) -> str:
    """``mean +- sd`` of a :func:`mean_sd` dict, as a table cell."""
    return "-" if cell["mean"] is None else f"{cell['mean']:.{digits}f} +- {cell['sd']:.{digits}f}"


@dataclass
class Table:
    """One table of the report. ``rows`` hold cells as shown (text or numbers); ``paper`` names
    the paper's numbers it sits beside (a key of ``paper.yaml``); ``verdict`` is the one line
    on where we are ahead and where behind."""

    title: str
    columns: List[str]
    rows: List[List[Any]]
    verdict: str = ""
    paper: str = ""
    notes: List[str] = field(default_factory=list)


def result(name: str, title: str, paper: str, run: ExperimentRun, tables: Sequence[Table], numbers: Dict,
           figures: Sequence[str] = (), seeds: Optional[Dict] = None, started: Optional[float] = None) -> dict:
    """An experiment's result: its tables, figures (file names in its folder), every number
    (JSON), the seeds and the commands that produced it."""
    return strict({
        "name": name, "title": title, "paper": paper, "quick": run.quick,
        "tables": [asdict(t) for t in tables], "figures": list(figures), "numbers": numbers,
        "seeds": seeds or {"first": run.seed}, "commands": list(run.commands),
        "wall_s": round(time.time() - started, 1) if started is not None else None,
        "trial_time": trial_time(run, name),
    })


def write_result(run: ExperimentRun, value: dict) -> Path:
    """Write ``value`` to ``out/NAME/result.json``; its commands are the earlier result's
    followed by this invocation's (once each), so a report built over several resumed
    invocations lists them all."""
    path = run.folder(value["name"]) / RESULT_FILE
    earlier = json.loads(path.read_text()).get("commands", []) if path.is_file() else []
    value["commands"] = list(dict.fromkeys([*earlier, *value.get("commands", [])]))
    write_json_atomic(path, value)
    return path


def read_results(out: Path | str) -> List[dict]:
    """Every experiment's result under ``out``, in folder name order."""
    return [json.loads(p.read_text()) for p in sorted(Path(out).glob(f"*/{RESULT_FILE}"))]
