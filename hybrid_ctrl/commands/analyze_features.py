"""``hybrid-ctrl analyze-features``: PCA of a GCN's node features at the final grasp postures.

    hybrid-ctrl analyze-features --checkpoint PATH --data demos.h5 --out DIR
                                 [--last-steps 45] [--trials train|validation|all] [--layer -1]

As the paper's Fig. 7: the last 45 preprocessed steps of each trial (default: the checkpoint's
training trials) through the graph layers, compressed along (steps x trials x filters) to 2 PCs
per node. Writes DIR/pca.png (colour = finger, marker = segment) and DIR/pca.json (strict
JSON); a DIR holding an earlier pca.json is refused unless ``--force``. See ``learned_prior.features``.
"""

from __future__ import annotations

import sys

from hybrid_ctrl.cli_args import integer
from learned_prior.checkpoint import CheckpointError
from learned_prior.demos import DemoFormatError
from learned_prior.features import analyze
from plant.jsonio import dumps


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("analyze-features", help="PCA map of a GCN's node features (the paper's Fig. 7)")
    p.add_argument("--checkpoint", required=True, help="a checkpoint from hybrid-ctrl train (best.pt)")
    p.add_argument("--data", required=True, help="demonstrations (HDF5) recorded with the same skin layout")
    p.add_argument("--out", default="runs/features", help="output folder: pca.png, pca.json")
    p.add_argument("--last-steps", type=integer(1), default=45, help="final-posture steps per trial (paper: 45)")
    p.add_argument("--trials", default="train", choices=("train", "validation", "all"))
    p.add_argument("--layer", type=integer(-1, 64), default=-1, help="graph layer, 0-based (-1: the last, as the paper)")
    p.add_argument("--force", action="store_true", help="replace an earlier pca.json and pca.png in --out")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        result = analyze(args.checkpoint, args.data, args.out, args.last_steps, args.trials, args.layer,
                         force=args.force)
    except (DemoFormatError, CheckpointError, ValueError, IndexError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    brief = {k: v for k, v in result.items() if k != "nodes"}
    print(dumps(brief))
    return 0
