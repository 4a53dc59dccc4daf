"""``hybrid-ctrl plot-demo``: a trial's joint and tactile trajectories as a PNG.

    hybrid-ctrl plot-demo demos.h5 --trial ID_OR_INDEX --out trial.png

``--out`` ends in .png, .pdf or .svg (else an argparse error, exit 2); an unreadable file or a
trial that is not in it is ``error: FILE: ...``, exit 2.
"""

from __future__ import annotations

import sys

from hybrid_ctrl.cli_args import output_file
from hybrid_ctrl.demos.plot_demo import plot_trial
from learned_prior.demos import DemoFormatError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("plot-demo", help="plot one trial of a demos HDF5 file (PNG)")
    p.add_argument("path", metavar="DEMOS.h5")
    p.add_argument("--trial", default="0", help="trial id (e.g. sponge/0003) or index (default 0)")
    p.add_argument("--out", type=output_file((".png", ".pdf", ".svg")), default="trial.png")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        out = plot_trial(args.path, args.trial, args.out)
    except (DemoFormatError, OSError) as error:  # OSError: --out not writable
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0
