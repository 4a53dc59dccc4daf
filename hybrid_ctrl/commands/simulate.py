"""``hybrid-ctrl simulate`` (one episode) and ``hybrid-ctrl demo`` (the project's controller on
the shipped defaults): ``summary.json`` and ``recording.html`` in the output folder, and a
verdict line: success, the peak total force against the class limit, the ticks the filter clamped."""

import json
from pathlib import Path

from hybrid_ctrl.cli_args import add_label_args, add_policy_args, add_scenario_args, integer, scenario_from_args
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import CONTROLLERS
from hybrid_ctrl.summary import claim_output_dir
from plant.jsonio import strict
from plant.meshcat_skin import start_meshcat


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
    if summary.get("status_received") is False:  # a hardware run whose station never heard the hand
        ok = f"failed: no hand answered on {summary.get('lcm_url')}"
    peak, limit = summary["peak_total_normal_force"], summary["safety_total_limit"]
    clamped = summary.get("safety_clamped_fraction")
    filtered = (f"the filter clamped {100 * clamped:.0f} % of ticks" if clamped is not None
                else "safety filter off")
    who = f"{summary['controller']} controller" + (" behind the safety filter" if clamped is not None else "")
    return (f"{summary['object']} ({summary['label_class']}), {who}: {ok}; "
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
    return 1 if summary.get("status_received") is False else 0


def _cmd_simulate(args) -> int:
    return _run(scenario_from_args(args), args.trial, args.force)


def _cmd_demo(args) -> int:
    scenario = scenario_from_args(args)
    filtered = "behind the safety filter" if scenario.safety.enabled else "without the safety filter"
    print(f"demo: {scenario.controller} controller {filtered}, object {scenario.station.object}, "
          f"{scenario.duration:g} s, {scenario.station.contact_model} contact", flush=True)
    return _run(scenario, 0, force=True)  # the demo's own folder: each demo replaces the last


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("simulate", help="run one episode and write summary.json + recording.html")
    p.add_argument("--object", default=None)
    p.add_argument("--controller", default=None, choices=CONTROLLERS)
    add_policy_args(p)
    add_label_args(p)
    add_scenario_args(p)
    p.add_argument("--out", default=None, help="output folder (default: the scenario's output_dir)")
    p.add_argument("--force", action="store_true", help="replace an earlier run's summary in --out")
    p.add_argument("--meshcat", action="store_true", help="serve Meshcat live on localhost")
    p.add_argument("--trial", type=integer(0), default=0, help="trial index of the pose randomisation")
    p.set_defaults(func=_cmd_simulate)

    p = subparsers.add_parser("demo", help="the project's controller on the shipped defaults (replaces --out)")
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--scenario", default=None)
    p.set_defaults(func=_cmd_demo)
