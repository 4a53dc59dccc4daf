"""The ``hybrid-ctrl`` command line.

    hybrid-ctrl info [--json] [--layout NAME|FILE]
    hybrid-ctrl simulate --object NAME --controller scripted|policy [--checkpoint FILE]
                         --duration S --out DIR [--force]
                         [--meshcat] [--scenario FILE] [--catalog FILE] [--trial N]
    hybrid-ctrl demo [--out DIR]
    hybrid-ctrl <command> --help   for the others (hybrid_ctrl/commands/)
"""

import argparse
import importlib
import json
import pkgutil
import sys
from pathlib import Path

import hybrid_ctrl.commands as package
from hybrid_ctrl.cli_args import add_policy_args, add_scenario_args, integer, scenario_from_args
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import CONTROLLERS
from hybrid_ctrl.summary import claim_output_dir
from learned_prior.models import describe_models
from plant.config import ConfigError
from plant.hand_model import joint_table
from plant.jsonio import strict
from plant.meshcat_skin import start_meshcat
from plant.objects import load_catalog
from plant.skin_layout import available_layouts, load_layout
from plant.station import CONTACT_MODELS


def _extra_commands():
    """Sub-command modules in ``hybrid_ctrl/commands/``: each exposes add_parser(subparsers)."""

    return sorted(f"{package.__name__}.{m.name}" for m in pkgutil.iter_modules(package.__path__))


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


def _print_summary(summary: dict, out: Path) -> None:
    keys = ("object", "label_class", "station_type", "success", "palm_distance", "orientation_error_deg", "lift",
            "peak_total_normal_force",
            "final_total_normal_force", "compression_peak_mm", "real_time_factor", "loop_jitter",
            "fault_fraction", "safety_enabled", "safety_fallbacks", "safety_clamped_fraction",
            "safety_max_force_ratio")
    print(json.dumps(strict({k: summary[k] for k in keys if k in summary}), indent=2, allow_nan=False))
    print(f"wrote {out / 'summary.json'}" + (f" and {summary['recording']}" if "recording" in summary else ""))


def verdict(summary: dict) -> str:
    """One line a person reads first: success, the peak total against the class limit, clamping."""
    ok = {True: "success", False: "failed"}.get(summary.get("success"), "no success verdict (hardware)")
    peak, limit = summary["peak_total_normal_force"], summary["safety_total_limit"]
    clamped = summary.get("safety_clamped_fraction")
    filtered = (f"the filter clamped {100 * clamped:.0f} % of ticks" if clamped is not None
                else "safety filter off")
    return (f"{summary['object']} ({summary['label_class']}), {summary['controller']} controller: {ok}; "
            f"peak total {peak:.1f} N against the class limit {limit:.1f} N ({peak / limit:.2f}x); {filtered}")


def _run(scenario, trial: int, force: bool) -> int:
    out = Path(scenario.output_dir)
    claim_output_dir(out, force)
    meshcat = None
    if scenario.meshcat:
        meshcat = start_meshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    summary = run_episode(scenario, out, trial=trial, meshcat=meshcat)
    _print_summary(summary, out)
    print(verdict(summary))
    return 0


def _cmd_simulate(args) -> int:
    return _run(scenario_from_args(args), args.trial, args.force)


def _cmd_demo(args) -> int:
    scenario = scenario_from_args(args)
    filtered = "behind the safety filter" if scenario.safety.enabled else "without the safety filter"
    print(f"demo: {scenario.controller} controller {filtered}, object {scenario.station.object}, "
          f"{scenario.duration:g} s, {scenario.station.contact_model} contact", flush=True)
    return _run(scenario, 0, force=True)  # the demo's own folder: each demo replaces the last


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hybrid-ctrl", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="hand, skin layout and objects")
    p.add_argument("--json", action="store_true")
    p.add_argument("--layout", default="paper-384", help="built-in layout name or layout YAML file")
    p.add_argument("--catalog", default=None, help="object catalog YAML (default: built-in)")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser("simulate", help="run one episode and write summary.json + recording.html")
    p.add_argument("--object", default=None)
    p.add_argument("--controller", default=None, choices=CONTROLLERS)
    add_policy_args(p)
    add_scenario_args(p)
    p.add_argument("--out", default=None, help="output folder (default: the scenario's output_dir)")
    p.add_argument("--force", action="store_true", help="replace an earlier run's summary in --out")
    p.add_argument("--meshcat", action="store_true", help="serve Meshcat live on localhost")
    p.add_argument("--trial", type=integer(0), default=0, help="trial index of the pose randomisation")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("demo", help="the project's controller on the shipped defaults (replaces --out)")
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--scenario", default=None)
    p.set_defaults(func=_cmd_demo)

    for module_name in _extra_commands():
        importlib.import_module(module_name).add_parser(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
