"""``hybrid-ctrl train``: train a learned-prior model on demonstrations.

    hybrid-ctrl train --model NAME --data demos.h5 [more.h5 ...] --epochs N --out DIR [--lr 1e-5]
                      [--batch 100] [--target q_measured|q_commanded] [--no-labels] [--seed S]
                      [--resume | --force]
                      [--plugin my_models.py] [--conv GraphConv] [--conv-option K=3]
                      [--device auto|cpu|cuda] [--threads K] [--ddp N] [--no-progress]

Models: model-i, model-ii, model-iii, model-iv (the paper's Table I), gcn-compact, and any model
a ``--plugin`` file or module registers (``learned_prior.registry.register_model``); ``--conv``
picks the graph convolution of the GCN models by its ``torch_geometric.nn`` name.
Defaults are the paper's (Adam lr 1e-5, betas 0.9/0.999, eps 1e-8, batch 100); ``--epochs``
is the total (``--resume`` continues ``DIR/last.pt`` up to it). Writes DIR/metrics.csv,
DIR/best.pt (lowest validation loss) and DIR/last.pt; a DIR holding an earlier run's is refused
unless ``--resume`` (continue it) or ``--force`` (replace it). Prints the summary as strict JSON
(``null`` for a value that does not exist); every error is ``error: ...`` on stderr, exit 2.
At lr 1e-5 a few CPU epochs will not converge (the paper ran 5,000 on a GPU): on a CPU try
``--model gcn-compact --lr 1e-3``.
See ``learned_prior.train``.
``--ddp N`` trains in N processes on this machine (DistributedDataParallel: gloo on CPU, NCCL
with one GPU each on CUDA; ``--batch`` stays the global batch); under ``torchrun`` every process
runs this command without it. See ``learned_prior.distributed``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from hybrid_ctrl.cli_args import integer, number
from learned_prior import distributed
from learned_prior.preprocess import PreprocessConfig
from learned_prior.train import MAX_SEED, TrainConfig, train
from plant.jsonio import dumps


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a learned-prior model (GCN/MLP) on demonstrations")
    p.add_argument("--model", default="gcn-compact",
                   help="model-i | model-ii | model-iii | model-iv | gcn-compact (default) | a name a --plugin "
                        "registers")
    p.add_argument("--init", default="", metavar="CHECKPOINT",
                   help="fine-tune: start from this checkpoint's model, weights and normalisation (--model is its)")
    p.add_argument("--plugin", dest="plugins", action="append", default=[], metavar="FILE_OR_MODULE",
                   help="a Python file or module imported first, registering models (repeatable)")
    p.add_argument("--conv", default=None,
                   help="graph convolution of a GCN model: GCNConv (default) or a torch_geometric.nn name "
                        "(GraphConv, ChebConv, GATConv, ...)")
    p.add_argument("--conv-option", dest="conv_options", action="append", default=[], metavar="KEY=VALUE",
                   type=_option,
                   help="an option of that convolution's constructor, e.g. K=3 for ChebConv (repeatable)")
    p.add_argument("--data", required=True, nargs="+",
                   help="demonstrations (HDF5, from hybrid-ctrl collect); several files are pooled")
    p.add_argument("--epochs", type=integer(1), default=10, help="total epochs (a resumed run stops there too)")
    p.add_argument("--out", default="runs/train", help="output folder: metrics.csv, best.pt, last.pt")
    p.add_argument("--lr", type=number(0.0), default=1e-5, help="Adam learning rate (paper: 1e-5)")
    p.add_argument("--batch", type=integer(1), default=100, help="batch size, training and validation (paper: 100)")
    p.add_argument("--target", default="q_measured", choices=("q_measured", "q_commanded"),
                   help="the joint signal 10 steps ahead to learn: measured (the paper's) or the "
                        "demonstrator's commanded targets, which hold the squeeze that makes the grip")
    p.add_argument("--contact-weight", type=number(1.0, 1000.0, low_open=False), default=1.0,
                   help="loss weight of a sample in contact against one out of contact (default 1: the plain mean)")
    p.add_argument("--no-labels", dest="use_labels", action="store_false",
                   help="the no-label ablation: drop the 6 property labels from the inputs")
    p.add_argument("--fc", default=None, type=_widths,
                   help="comma-separated widths of the fully connected layers instead of the model's "
                        "(e.g. 500,120,50: a CPU-sized head for model-i..iii)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0,
                   help="seeds weights, shuffling and the train/validation split")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue DIR/last.pt")
    again.add_argument("--force", action="store_true", help="replace an earlier run's best.pt, last.pt, metrics.csv")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    p.add_argument("--threads", type=integer(1, 4096), default=None, help="torch CPU threads (per process)")
    p.add_argument("--ddp", type=integer(1, 1024), default=1, metavar="N",
                   help="train in N processes on this machine (DistributedDataParallel; --batch is the global "
                        "batch); under torchrun leave it out")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(func=run)


def _option(text: str) -> tuple:
    """An argparse type: ``KEY=VALUE`` with the value read as YAML (``K=3`` -> ("K", 3))."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, yaml.safe_load(value)
    except yaml.YAMLError:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with a YAML value, got {text!r}") from None


def _widths(text: str) -> tuple:
    """An argparse type: comma-separated layer widths, each an integer >= 1."""
    one = integer(1)
    try:
        return tuple(one(w.strip()) for w in text.split(","))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers >= 1, got {text!r}") from None


def _overrides(args) -> dict:
    out = {}
    if args.conv:
        out["conv"] = args.conv
    if args.conv_options:
        out["conv_options"] = dict(args.conv_options)
    if args.fc:
        out["fc"] = args.fc
    return out


def run(args) -> int:
    cfg = TrainConfig(model=args.model, data=args.data[0] if len(args.data) == 1 else list(args.data), out=args.out,
                      epochs=args.epochs, lr=args.lr,
                      batch=args.batch, use_labels=args.use_labels, seed=args.seed, resume=args.resume,
                      force=args.force, device=args.device, progress=args.progress, threads=args.threads,
                      preprocess=PreprocessConfig(seed=args.seed, target_source=args.target),
                      model_overrides=_overrides(args), plugins=list(args.plugins),
                      init_from=args.init, contact_weight=args.contact_weight)
    try:
        if args.ddp > 1 and distributed.from_environment().world > 1:
            raise ValueError("--ddp: this process is already one of a torchrun group; leave --ddp out")
        summary = distributed.spawn(args.ddp, train, cfg, threads=args.threads) if args.ddp > 1 else train(cfg)
    except (ValueError, KeyError, OSError) as error:  # DemoFormatError, CheckpointError, ConfigError: ValueErrors
        print(f"error: {error.args[0] if isinstance(error, KeyError) else error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        last = Path(args.out) / "last.pt"
        print(f"\ninterrupted: {last} holds the last finished epoch; add --resume to continue" if last.is_file()
              else "\ninterrupted before the first epoch finished: nothing was written", file=sys.stderr)
        return 130
    if distributed.from_environment().main:  # under torchrun: one summary for the group
        print(dumps(summary))
    return 0
