"""``hybrid-ctrl evaluate``: randomised trials per object, success rates as JSON."""

from hybrid_ctrl import cli_args
from hybrid_ctrl.experiments.evaluate import evaluate, format_table, write_report
from hybrid_ctrl.scenario import CONTROLLERS


def _run(args) -> int:
    scenario, objects, backend = cli_args.batch_from_args(args)
    report = evaluate(scenario, objects, args.trials, args.seed, progress=not args.no_progress, backend=backend,
                      report_path=args.json)
    write_report(report, args.json)
    print(format_table(report))
    if args.json:
        print(f"wrote {args.json}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("evaluate", help="N randomised trials per object; per-object and overall success")
    p.add_argument("--controller", default=None, choices=CONTROLLERS, help="default: the scenario's")
    cli_args.add_policy_args(p)
    cli_args.add_label_args(p)
    p.add_argument("--takeover", type=cli_args.number(0.0, 600.0),
                   default=None, help="s: the scenario's controller drives until then, the expert after")
    p.add_argument("--objects", default="train", help="train, untrained, all or NAME,NAME,...")
    p.add_argument("--trials", type=cli_args.integer(1), default=10)
    p.add_argument("--seed", type=cli_args.integer(0, 2**32 - 1), default=0)
    p.add_argument("--json", type=cli_args.output_file((".json",)), default=None,
                   help="write the report (per-trial results and rates) here")
    cli_args.add_backend_args(p, "trials")
    cli_args.add_scenario_args(p)
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run)
