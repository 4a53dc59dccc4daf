"""``hybrid-ctrl tune-limits``: sweep the force limits per label class, keep the lowest that grasp."""

from pathlib import Path

from hybrid_ctrl.experiments.tune_limits import format_table, tune_limits
from hybrid_ctrl.scenario import load_scenario, validate
from plant.objects import load_catalog


def _scales(text: str):
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"--scales: expected comma-separated numbers, got {text!r}") from None
    if not values or min(values) <= 0:
        raise SystemExit(f"--scales: expected positive factors, got {text!r}")
    return values


def _run(args) -> int:
    scenario = load_scenario(args.scenario)
    if args.catalog:
        scenario.station.catalog = args.catalog
    if args.duration:
        scenario.duration = args.duration
    validate(scenario, str(args.scenario or "command line"))
    objects = load_catalog(scenario.station.catalog or None).names(args.objects)
    report = tune_limits(scenario, objects, args.trials, args.out, seed=args.seed, scales=_scales(args.scales),
                         target_success=args.target_success, workers=args.workers, base_limits=args.limits,
                         progress=not args.no_progress)
    print(format_table(report))
    out = report["outputs"]
    print(f"wrote {Path(out['limits'])}, {Path(out['json'])} and {Path(out['plot'])}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("tune-limits", help="sweep force limits per label class; keep the lowest that "
                                                  "still reach the success target")
    p.add_argument("--objects", default="train", help="train, untrained, all or NAME,NAME,...")
    p.add_argument("--trials", type=int, default=3, help="trials per object and scale")
    p.add_argument("--out", required=True, help="tuned limits YAML; the sweep's .json and .png go next to it")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scales", default="0.5,0.7,0.85,1.0,1.3", help="factors on each class's finger/total limits")
    p.add_argument("--target-success", type=float, default=0.9)
    p.add_argument("--limits", default=None, help="limits YAML to start from (default: the scenario's, "
                                                   "else safety_qp/data/limits.yaml)")
    p.add_argument("--scenario", default=None)
    p.add_argument("--catalog", default=None)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)
