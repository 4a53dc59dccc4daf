"""``hybrid-ctrl squeeze``: does a checkpoint predict the label's squeeze? Offline, per object.

    hybrid-ctrl squeeze --checkpoint PATH --data demos.h5 [--target q_commanded]

Prints, per object of the file, the slope of the predicted offset on the label's in contact
and the mean error (:mod:`learned_prior.squeeze`) as JSON.
"""

from __future__ import annotations

import sys

from learned_prior.checkpoint import CheckpointError
from learned_prior.demos import DemoFormatError
from learned_prior.squeeze import checkpoint_squeeze
from plant.jsonio import dumps


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("squeeze", help="a checkpoint's predicted squeeze against the label's, per object")
    p.add_argument("--checkpoint", required=True, help="a checkpoint from hybrid-ctrl train")
    p.add_argument("--data", required=True, help="demonstrations (HDF5) recorded with the checkpoint's skin layout")
    p.add_argument("--target", choices=("q_measured", "q_commanded"), default=None,
                   help="the label signal (default: the checkpoint's training target)")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        result = checkpoint_squeeze(args.checkpoint, args.data, args.target)
    except (DemoFormatError, CheckpointError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(dumps(result))
    return 0
