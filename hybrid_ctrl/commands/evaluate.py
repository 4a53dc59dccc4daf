"""``hybrid-ctrl evaluate``: randomised trials per object, success rates as JSON."""

from pathlib import Path

from hybrid_ctrl.cli import add_policy_args, apply_policy_args
from hybrid_ctrl.experiments.evaluate import evaluate, format_table, write_report
from hybrid_ctrl.scenario import CONTROLLERS, load_scenario, validate
from plant.objects import load_catalog


def _run(args) -> int:
    scenario = load_scenario(args.scenario)
    scenario.controller = args.controller
    source = str(args.scenario or "command line")
    apply_policy_args(scenario, args, source)
    if args.catalog:
        scenario.station.catalog = args.catalog
    if args.duration:
        scenario.duration = args.duration
    validate(scenario, source)
    objects = load_catalog(scenario.station.catalog or None).names(args.objects)
    report = evaluate(scenario, objects, args.trials, args.seed, workers=args.workers,
                      progress=not args.no_progress)
    write_report(report, args.json)
    print(format_table(report))
    if args.json:
        print(f"wrote {Path(args.json)}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="N randomised trials per object; per-object and overall success")

    p.add_argument("--controller", default="scripted", choices=CONTROLLERS)
    add_policy_args(p)
    p.add_argument("--objects", default="train", help="train, untrained, all or NAME,NAME,...")
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="write the report (per-trial results and rates) here")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--scenario", default=None)
    p.add_argument("--catalog", default=None)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)
