"""``hybrid-ctrl train-labels`` and ``hybrid-ctrl label-accuracy``: the label estimator from touch.

    hybrid-ctrl train-labels --data train.h5 families.h5 --out runs/labels [--test other.h5 ...]
    hybrid-ctrl label-accuracy --checkpoint runs/labels/best.pt --data untrained.h5 --out runs/acc

``train-labels`` trains :mod:`learned_prior.label_estimator` on recorded trials
(:mod:`learned_prior.train_labels`: validation trials held out per object, the epoch with the
lowest validation loss kept as ``best.pt``, resumable from ``last.pt``), then measures it on
the validation trials and each ``--test`` file: ``metrics.json`` and ``confusion.png``.
``label-accuracy`` measures a checkpoint on files it was not trained on (``accuracy.json``,
``confusion.png``). Both print the per-property accuracy table.
"""

from __future__ import annotations

import sys
from pathlib import Path

from learned_prior.checkpoint import CheckpointError
from learned_prior.demos import DemoFormatError
from learned_prior.label_estimator import EstimatorConfig


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("train-labels", help="train the label estimator on recorded trials")
    p.add_argument("--data", nargs="+", required=True, help="demonstration files (HDF5) to train on")
    p.add_argument("--out", default="runs/labels", help="output folder (best.pt, last.pt, metrics.json, confusion.png)")
    p.add_argument("--test", nargs="*", default=[], help="files measured after training (never used to choose)")
    p.add_argument("--epochs", type=int, default=12)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--validation-fraction", type=float, default=0.2)
    p.add_argument("--at", type=float, default=1.0, help="s after first contact at which accuracy is reported")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_train)
    q = subparsers.add_parser("label-accuracy", help="a label estimator's accuracy on recorded trials")
    q.add_argument("--checkpoint", required=True)
    q.add_argument("--data", nargs="+", required=True)
    q.add_argument("--out", default="runs/label-accuracy")
    q.add_argument("--at", type=float, default=1.0)
    q.set_defaults(func=run_accuracy)


def table(name: str, m: dict) -> str:
    """One set's accuracy lines: per property, then per object."""
    lines = [f"{name}: {m['trials']} trials, decision at {m['at_s']:.1f} s after first contact"]
    for prop, v in m["per_property"].items():
        latch = f"{v['median_latch_s']:.2f} s" if v["median_latch_s"] is not None else "-"
        lines.append(f"  {prop:9s} accuracy {v['accuracy']:.3f}  confident by then {v['confident_by']:.3f}  "
                     f"latched wrong {v['latched_wrong']}  median latch {latch}")
    for obj, v in m["per_object"].items():
        lines.append(f"    {obj:38s} n={v['trials']:2d}  " + "  ".join(f"{p} {v[p]:.2f}" for p in ("heavy", "soft", "slippery")))
    return "\n".join(lines)


def run_train(args) -> int:
    from learned_prior.train_labels import LabelTrainConfig, fit

    cfg = LabelTrainConfig(data=list(args.data), out=Path(args.out), test=list(args.test), epochs=args.epochs,
                           batch=args.batch, lr=args.lr, seed=args.seed, validation_fraction=args.validation_fraction,
                           at=args.at, progress=not args.no_progress, estimator=EstimatorConfig())
    try:
        metrics = fit(cfg)
    except (DemoFormatError, CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(table("validation", metrics["validation"]))
    for path, m in metrics.get("test", {}).items():
        print(table(path, m))
    print(f"wrote {Path(args.out) / 'best.pt'}, metrics.json, confusion.png")
    return 0


def run_accuracy(args) -> int:
    from learned_prior.train_labels import accuracy_report

    try:
        metrics = accuracy_report(args.checkpoint, args.data, args.out, args.at)
    except (DemoFormatError, CheckpointError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for path, m in metrics["test"].items():
        print(table(path, m))
    print(f"wrote {Path(args.out) / 'accuracy.json'}, confusion.png")
    return 0
