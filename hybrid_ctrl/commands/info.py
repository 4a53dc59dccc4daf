"""``hybrid-ctrl info``: the hand's joints and limits, the skin layout, the objects, every model's size."""

import json

from learned_prior.models import describe_models
from plant.hand_model import joint_table
from plant.jsonio import strict
from plant.objects import load_catalog
from plant.skin_layout import available_layouts, load_layout
from plant.station import CONTACT_MODELS


def info(layout_name: str = "paper-384", catalog: str | None = None) -> dict:
    """Hand, skin and catalog as plain data."""

    layout = load_layout(layout_name)
    skin = layout.summary()
    skin["available"] = available_layouts()
    cat = load_catalog(catalog)

    return {
        "hand": {"model": "allegro_hand_right (generated from the public figures)",
                 "joints": joint_table(), "num_joints": 16},
        "skin": skin,
        "objects": {"train": cat.names("train"), "untrained": cat.names("untrained"),
                    "catalog": cat.source},
        "contact_models": list(CONTACT_MODELS),
        "learned_prior": describe_models(layout),
    }


def _cmd_info(args) -> int:
    data = info(args.layout, args.catalog)
    if args.json:
        print(json.dumps(strict(data), indent=2, allow_nan=False))
        return 0
    skin = data["skin"]
    print(f"hand: 16 joints ({', '.join(j['name'] for j in data['hand']['joints'])})")
    print(f"skin: {skin['layout']}: {skin['taxels']} taxels, {skin['values']} values, "
          f"segments {skin['segments']}; available: {', '.join(skin['available'])}")
    print(f"objects: train {data['objects']['train']}")
    print(f"         untrained {data['objects']['untrained']}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("info", help="hand, skin layout and objects")
    p.add_argument("--json", action="store_true")
    p.add_argument("--layout", default="paper-384", help="built-in layout name or layout YAML file")
    p.add_argument("--catalog", default=None, help="object catalog YAML (default: built-in)")
    p.set_defaults(func=_cmd_info)
