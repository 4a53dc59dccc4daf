"""``hybrid-ctrl experiment NAME|all`` and ``hybrid-ctrl report DIR``: the paper's Section V."""

import importlib
import shlex
import sys
import time
from pathlib import Path

from hybrid_ctrl import cli_args
from hybrid_ctrl.experiments import EXPERIMENTS
from hybrid_ctrl.experiments.base import ExperimentRun
from hybrid_ctrl.experiments.report import write_report
from plant.config import ConfigError
from plant.objects import load_catalog


def _run(args) -> int:
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.catalog:
        load_catalog(args.catalog)  # a bad catalog is an error before any trial runs
    command = "hybrid-ctrl " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""
    run = ExperimentRun(Path(args.out), quick=args.quick, backend=cli_args.backend_from_args(args),
                        progress=not args.no_progress, seed=args.seed, catalog=args.catalog,
                        commands=[command] if command else [])
    began = time.time()
    for name in names:
        started = time.time()
        value = importlib.import_module(EXPERIMENTS[name]).run(run)
        verdicts = [t["verdict"] for t in value["tables"] if t.get("verdict")]
        print(f"{name}: done in {time.time() - started:.0f} s" + "".join(f"\n  {v}" for v in verdicts))
    path = write_report(args.out)
    print(f"wrote {path} ({time.time() - began:.0f} s)")
    return 0


def _report(args) -> int:
    if not Path(args.dir).is_dir():
        raise ConfigError("command line", "DIR", f"{args.dir!r} is not a folder of experiment results")
    print(f"wrote {write_report(args.dir)}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("experiment", help="the paper's experiments (Sec. V) in simulation, and a report")
    p.add_argument("name", choices=[*EXPERIMENTS, "all"])
    p.add_argument("--quick", action="store_true", help="fewer trials, the same tables (a smoke test)")
    p.add_argument("--out", default="runs/experiments",
                   help="report folder (each experiment in OUT/NAME; finished trials are kept and reused)")
    p.add_argument("--seed", type=cli_args.integer(0, 2**32 - 1), default=2300, help="first trial seed")
    p.add_argument("--catalog", default=None, help="untrained: also run the objects of this catalog")
    cli_args.add_backend_args(p, "trials")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)
    r = subparsers.add_parser("report", help="report.md and report.json from a folder of experiment results")
    r.add_argument("dir", help="the --out folder of hybrid-ctrl experiment")
    r.set_defaults(func=_report)
