"""``hybrid-ctrl import-demos``: CSV or NPZ logs of a real hand into the demos HDF5 format.

    hybrid-ctrl import-demos INPUT... --format csv|npz --joint-order NAME_OR_FILE
                             [--rate HZ] [--time-unit s|ms|us] [--labels light,soft,slippery] --object NAME
                             [--layout paper-384] [--catalog FILE] --out demos.h5

Column and array conventions: ``hybrid_ctrl.import_demos``.
"""

from __future__ import annotations

import sys

from hybrid_ctrl.cli_args import number, output_file
from hybrid_ctrl.demos.import_demos import TIME_UNITS, import_recordings
from learned_prior.demos import DemoFormatError


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("import-demos", help="convert CSV/NPZ recordings into a demos HDF5 file")
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument("--format", required=True, choices=("csv", "npz"))
    p.add_argument("--joint-order", default="project",
                   help="built-in order (project, ros1, drake_example) or a file of 16 joint names in slot order")
    p.add_argument("--rate", type=number(0.0, 1e5), default=None, help="sample rate, Hz (when the log has no time)")
    p.add_argument("--time-unit", choices=tuple(TIME_UNITS), default="s", help="unit of the time column (default s)")
    p.add_argument("--labels", default=None, help="e.g. light,soft,slippery (default: the catalog's)")
    p.add_argument("--object", required=True, help="object name (the trials' group)")
    p.add_argument("--layout", default="paper-384", help="skin layout name or YAML file")
    p.add_argument("--catalog", default=None, help="object catalog YAML (for default labels)")
    p.add_argument("--out", type=output_file((".h5", ".hdf5")), required=True)
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        ids = import_recordings(args.inputs, args.format, args.joint_order, args.object, args.out,
                                args.layout, args.labels, args.rate, args.catalog, args.time_unit)
    except DemoFormatError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"{args.out}: imported {len(ids)} trial(s): {', '.join(ids)}")
    return 0
