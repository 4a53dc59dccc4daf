"""``hybrid-ctrl collect``: demonstrations (by default the expert's) into one HDF5 file.

    hybrid-ctrl collect [--objects train|untrained|all|a,b] [--trials 10] [--out demos.h5]
                        [--workers K] [--backend local|ray] [--ray-address HOST:PORT]
                        [--scenario FILE] [--catalog FILE] [--seed S]
                        [--duration 17] [--max-attempts-per-trial 3] [--keep-failed]
                        [--no-progress] [--no-summary]

Records successful trials only, resumes an interrupted run (finished trials are kept) and
prints the preprocessed split sizes at the end (``learned_prior.preprocess``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from hybrid_ctrl.cli_args import (add_backend_args, add_label_args, add_scenario_args, backend_from_args, integer,
                                  label_overrides, output_file)
from hybrid_ctrl.demos.collect import DRAW_STRIDE, CollectConfig, collect
from hybrid_ctrl.scenario import CONTROLLERS
from learned_prior.demos import DemoFormatError, complete_ids, open_demos
from learned_prior.preprocess import build_split, describe_split


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("collect", help="record demonstrations (HDF5), by default the expert's")
    p.add_argument("--objects", default="train", help="train | untrained | all | comma-separated names")
    p.add_argument("--controller", default="expert", choices=CONTROLLERS,
                   help="who drives the hand (default: the expert, whatever the scenario says)")
    p.add_argument("--trials", type=integer(1, DRAW_STRIDE), default=10, help="successful trials per object")
    p.add_argument("--out", type=output_file((".h5", ".hdf5")), default=Path("demos.h5"))
    add_backend_args(p, "trial slots")
    add_scenario_args(p, duration_default=17.0)
    add_label_args(p)
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0, help="seed of the pose randomisation")
    p.add_argument("--max-attempts-per-trial", dest="max_attempts", type=integer(1, 100), default=3)
    p.add_argument("--keep-failed", action="store_true",
                   help="store a slot's last attempt even if it failed (success=False)")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--no-summary", dest="summary", action="store_false",
                   help="skip printing the preprocessed train/validation sizes")
    p.set_defaults(func=run)


def print_summary(out: Path) -> None:
    demos = open_demos(out)
    if len(demos) < 2:
        return
    try:
        describe_split(build_split(demos))
    except ValueError as error:
        print(f"warning: no preprocessing summary: {error}", file=sys.stderr)


def run(args) -> int:
    cfg = CollectConfig(out=Path(args.out), objects=args.objects, trials=args.trials, backend=backend_from_args(args),
                        controller=args.controller,
                        scenario=args.scenario, catalog=args.catalog, seed=args.seed, duration=args.duration,
                        max_attempts=args.max_attempts, keep_failed=args.keep_failed, progress=args.progress,
                        label_overrides=label_overrides(args))
    try:
        result = collect(cfg)
    except DemoFormatError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ninterrupted: {cfg.out} holds {len(complete_ids(cfg.out))} finished trial(s); "
              f"run the same command again to resume", file=sys.stderr)
        return 130
    print(f"{cfg.out}: {len(result.collected)} new trial(s) from {result.episodes} episode(s), "
          f"{len(result.done_before)} already done, {len(result.failed)} slot(s) without success"
          + (f" ({', '.join(result.failed)})" if result.failed else ""))
    if args.summary:
        print_summary(cfg.out)
    return 1 if result.failed and not cfg.keep_failed else 0
