"""``hybrid-ctrl tune-limits``: sweep the force limits per label class, keep the lowest that grasp."""

from hybrid_ctrl import cli_args
from hybrid_ctrl.experiments.tune_limits import format_table, tune_limits


def _run(args) -> int:
    scenario, objects, backend = cli_args.batch_from_args(args)
    report = tune_limits(scenario, objects, args.trials, args.out, seed=args.seed, scales=args.scales,
                         target_success=args.target_success, base_limits=args.limits,
                         progress=not args.no_progress, backend=backend)
    print(format_table(report))
    out = report["outputs"]
    if out.get("limits"):
        print(f"wrote {out['limits']}, {out['json']} and {out['plot']}")
    else:
        print(f"no scale reached the success target for {', '.join(report['missed_target'])}: no limits "
              f"file written; the sweep is in {out['json']} and {out['plot']}")
    return 0 if out.get("limits") else 1


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("tune-limits", help="sweep force limits per label class; keep the lowest that "
                                                  "still reach the success target")
    p.add_argument("--objects", default="train", help="train, untrained, all or NAME,NAME,...")
    p.add_argument("--trials", type=cli_args.integer(1), default=3, help="trials per object and scale")
    p.add_argument("--out", type=cli_args.output_file((".yaml", ".yml")), required=True,
                   help="tuned limits YAML; the sweep's .json and .png go next to it")
    cli_args.add_backend_args(p, "runs")
    p.add_argument("--seed", type=cli_args.integer(0, 2**32 - 1), default=0)
    p.add_argument("--scales", type=cli_args.numbers(0.0, 100.0), default=[0.5, 0.7, 0.85, 1.0, 1.3],
                   help="comma-separated factors on each class's finger/total limits")
    p.add_argument("--target-success", type=cli_args.number(0.0, 1.0), default=0.9)
    p.add_argument("--limits", default=None, help="limits YAML to start from (default: the scenario's, "
                                                   "else safety_qp/data/limits.yaml)")
    cli_args.add_scenario_args(p)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)
