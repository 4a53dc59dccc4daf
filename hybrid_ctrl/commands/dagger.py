"""``hybrid-ctrl dagger``: train the policy for the filter it runs behind (DAgger rounds).

    hybrid-ctrl dagger --out runs/dagger [--rounds 3] [--per-class 4] [--seed 1] [--eval-seed 9000]
                       [--eval-trials 3] [--beta 0.5] [--epochs 8] [--model gcn-lite] [--workers 2]
                       [--backend local|ray] [--ray-address HOST:PORT] [--scenario FILE] [--families FILE]

Round 0 trains on the state-feedback expert's demonstrations (with DART noise); each later round
rolls the last policy out behind the safety filter (the expert drives a fraction beta ** r of the
episodes), labels the visited states with the expert's answer and retrains on everything
(``hybrid_ctrl.demos.dagger``). The same command resumes a run. ``OUT/policy.pt`` is the round
with the best success on the validation draw, the checkpoint to use (``--checkpoint`` /
``policy.checkpoint``); measure it on other objects and seeds.
"""

import sys
from pathlib import Path

from hybrid_ctrl.cli_args import add_backend_args, backend_from_args, integer, number
from hybrid_ctrl.demos.dagger import DaggerConfig, dagger


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("dagger", help="DAgger: roll the policy out behind the filter, relabel, retrain")
    p.add_argument("--out", type=Path, required=True, help="folder of the run (resumed when it exists)")
    p.add_argument("--rounds", type=integer(0, 100), default=3, help="DAgger rounds after round 0")
    p.add_argument("--per-class", type=integer(1, 100), default=4, help="objects drawn per label class per round")
    p.add_argument("--catalog-objects", default="train",
                   help="built-in catalog objects joining every round: train (default), none or NAME,NAME")
    p.add_argument("--seed", type=integer(0, 2**31), default=1, help="round r draws with seed + r")
    p.add_argument("--eval-seed", type=integer(0, 2**31), default=9000,
                   help="the validation draw, which chooses the kept round")
    p.add_argument("--eval-per-class", type=integer(1, 100), default=2)
    p.add_argument("--eval-trials", type=integer(1, 100), default=3,
                   help="pose draws per validation object (default 3: 48 episodes per round)")
    p.add_argument("--beta", type=number(0.0, 1.0, low_open=False), default=0.0,
                   help="round r's episodes are driven by the expert with probability beta ** r (default 0)")
    p.add_argument("--demo-noise", type=number(0.0, 0.5, low_open=False), default=0.02,
                   help="rad, DART noise of round 0's demonstrations")
    p.add_argument("--demo-trials", type=integer(1, 100), default=2, help="round 0: demonstrations per object")
    p.add_argument("--init-policy", default="", metavar="CHECKPOINT",
                   help="round 0's policy (no demonstrations); later rounds fine-tune it on the rollouts")
    p.add_argument("--extra-data", nargs="+", default=[], metavar="DEMOS_H5",
                   help="demonstration files pooled into every round's training (e.g. the --init-policy's own)")
    p.add_argument("--residual", action="store_true", help="the model predicts the offset from the measured joints")
    p.add_argument("--duration", type=number(0.0, 60.0), default=9.0, help="seconds per episode")
    p.add_argument("--model", default="gcn-lite")
    p.add_argument("--epochs", type=integer(1, 10_000), default=8)
    p.add_argument("--lr", type=number(0.0, 1.0), default=1e-3)
    p.add_argument("--batch", type=integer(1, 100_000), default=100)
    p.add_argument("--threads", type=integer(1, 256), default=None, help="torch threads for training")
    add_backend_args(p)
    p.add_argument("--scenario", default=None, help="base scenario YAML (the filter is always on)")
    p.add_argument("--families", default=None, help="class families YAML (default: the built-in one)")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = DaggerConfig(out=args.out, rounds=args.rounds, scenario=args.scenario, families=args.families,
                       per_class=args.per_class, catalog_objects="" if args.catalog_objects == "none"
                       else args.catalog_objects, seed=args.seed, eval_seed=args.eval_seed,
                       eval_per_class=args.eval_per_class, eval_trials=args.eval_trials, beta=args.beta,
                       demo_noise=args.demo_noise, duration=args.duration,
                       demo_trials=args.demo_trials, residual=args.residual, init_policy=args.init_policy,
                       extra_data=list(args.extra_data),
                       model=args.model, epochs=args.epochs, lr=args.lr, batch=args.batch, threads=args.threads,
                       workers=args.workers or 1, backend=backend_from_args(args), progress=args.progress)
    try:
        summary = dagger(cfg)
    except KeyboardInterrupt:
        print(f"\ninterrupted: {args.out} keeps every finished step (demonstrations, training epochs, "
              f"evaluated trials); run the same command again to resume", file=sys.stderr)
        return 130
    for row in summary["rounds"]:
        low, high = row["success_interval"]
        print(f"round {row['round']}{' (kept)' if row['kept'] else ''}: success {row['successes']}/{row['episodes']} "
              f"{row['success_rate']:.3f} ({low:.3f}-{high:.3f}), peak / limit mean "
              f"{row['peak_ratio_mean']:.2f} median {row['peak_ratio_median']:.2f}, clamped "
              f"{100 * (row['clamped_fraction_mean'] or 0):.0f} % of ticks, {row['runs_with_long_excursions']} "
              f"run(s) with a long excursion; " + ", ".join(f"{k} {v:.0f}" for k, v in row["seconds"].items()))
    print(f"wrote {Path(args.out) / 'dagger.json'}, {Path(args.out) / 'dagger.png'}; policy: {summary['policy']}")
    return 0
