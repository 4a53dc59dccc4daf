"""``hybrid-ctrl draw-objects``: a catalog of objects drawn per label class from the class families.

    hybrid-ctrl draw-objects --per-class 4 --seed 1 --out drawn.yaml [--families FILE]

The catalog (``plant.families``) is reproducible from (families file, per-class count, seed);
pass it to ``collect``, ``evaluate`` or ``dagger`` with ``--catalog drawn.yaml --objects all``.
"""

from hybrid_ctrl.cli_args import integer, output_file
from plant.families import FAMILIES_PATH, catalog_yaml, draw_catalog, load_families
from plant.jsonio import write_text_atomic
from plant.objects import load_catalog


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("draw-objects", help="draw a catalog of objects per label class (class families)")
    p.add_argument("--per-class", type=integer(1, 1000), default=4, help="objects per label class (8 classes)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), required=True,
                   help="seed of the draw (keep training and test seeds apart)")
    p.add_argument("--families", default=None, help=f"families YAML (default: {FAMILIES_PATH.name}, built in)")
    p.add_argument("--set", dest="set_name", default="train", choices=("train", "untrained", "other"),
                   help="the catalog set the drawn objects belong to")
    p.add_argument("--out", type=output_file((".yaml", ".yml")), required=True)
    p.set_defaults(func=run)


def run(args) -> int:
    catalog = draw_catalog(args.per_class, args.seed, load_families(args.families), set_name=args.set_name)
    header = (f"Drawn by `hybrid-ctrl draw-objects --per-class {args.per_class} --seed {args.seed}` from "
              f"{args.families or 'the built-in families'}.")
    write_text_atomic(args.out, catalog_yaml(catalog, header))
    load_catalog(args.out)  # what it wrote must load
    print(f"wrote {args.out}: {len(catalog.objects)} objects ({args.per_class} per class, seed {args.seed})")
    return 0
