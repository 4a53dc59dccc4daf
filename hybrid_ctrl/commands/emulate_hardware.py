"""``hybrid-ctrl emulate-hardware``: the sim station behind the hand's LCM channels.

    hybrid-ctrl emulate-hardware --scenario FILE [--duration S] [--lcm-url URL]
                                 [--realtime-rate R] [--fault KIND:START:STOP ...] [--json]

Runs the scenario's sim station (``station:``) behind the channels, rates and joint order of
its ``hardware:`` section (:class:`plant.hardware_station.HardwareConfig`) at the hardware
rate (status every 3 ms, skin frames every 10 ms), paced to the wall clock, so a controller
in hardware mode can run with no hand attached. ``--duration`` 0 runs until interrupted.
Prints a JSON line with what it sent and received when it stops.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time

import yaml
from pydrake.common.yaml import yaml_load_typed
from pydrake.systems.analysis import Simulator

from hybrid_ctrl.cli import main as cli_main
from hybrid_ctrl.cli_args import number
from hybrid_ctrl.scenario import Scenario, load_scenario
from plant.config import ConfigError, check_against_schema, read_yaml
from plant.hardware_emulator import (
    FAULT_KINDS,
    EmulatorConfig,
    FaultWindow,
    build_hardware_emulator,
    emulator_context_setup,
)
from plant.hardware_station import HardwareConfig
from plant.station import StationConfig

FAULT_HELP = "inject a fault: drop_status|drop_tactile|freeze_tactile|wrong_fingerprint:START:STOP (s)"


def load_setup(path):
    """(StationConfig, HardwareConfig, EmulatorConfig) from a scenario YAML.

    Uses the scenario schema when it has a ``hardware`` field; otherwise reads the
    ``station``, ``hardware`` and ``emulator`` sections on their own."""

    emulator_cfg = EmulatorConfig()
    if path is None:
        return StationConfig(), HardwareConfig(), emulator_cfg
    raw = read_yaml(path) or {}
    try:
        has_hardware = "hardware" in {f.name for f in dataclasses.fields(Scenario)}
    except ImportError:
        has_hardware = False
    if has_hardware:
        scenario = load_scenario(path)
        station, hardware = scenario.station, scenario.hardware
        emulator_cfg = getattr(scenario, "emulator", emulator_cfg)
    else:
        def section(key, schema):
            data = raw.get(key) or {}
            check_against_schema(data, schema, str(path), key)
            return yaml_load_typed(schema=schema, data=yaml.safe_dump(data))

        station = section("station", StationConfig)
        hardware = section("hardware", HardwareConfig)
        emulator_cfg = section("emulator", EmulatorConfig)
    try:
        hardware.validate()
        emulator_cfg.validate()
    except (ValueError, KeyError) as error:
        raise ConfigError(str(path), "hardware", str(error)) from error
    return station, hardware, emulator_cfg


def parse_fault(text: str):
    try:
        kind, start, stop = text.split(":")
        window = FaultWindow(kind, float(start), float(stop))
    except ValueError:
        raise SystemExit(f"--fault {text!r}: expected KIND:START:STOP") from None
    if kind not in FAULT_KINDS:
        raise SystemExit(f"--fault {text!r}: kind must be one of {', '.join(FAULT_KINDS)}")
    return window


def run(args) -> int:
    station_cfg, hardware, emulator_cfg = load_setup(args.scenario)
    if args.lcm_url:
        hardware.lcm_url = args.lcm_url
    emulator_cfg.faults = list(emulator_cfg.faults) + [parse_fault(f) for f in args.fault or []]
    emu = build_hardware_emulator(None, hardware, None, emulator_cfg, station_cfg)
    simulator = Simulator(emu.diagram)
    simulator.set_target_realtime_rate(args.realtime_rate)
    context = simulator.get_mutable_context()
    emulator_context_setup(emu, context)
    simulator.Initialize()
    if not args.json:
        print(f"emulating the hand on {hardware.lcm_url}: status {hardware.status_channel} every "
              f"{hardware.status_period * 1e3:g} ms, skin {hardware.tactile_channel} every "
              f"{hardware.tactile_period * 1e3:g} ms, commands on {hardware.command_channel} "
              f"({hardware.driver_joint_order} order)", file=sys.stderr, flush=True)
    start = time.perf_counter()
    try:
        if args.duration > 0:
            simulator.AdvanceTo(args.duration)
        else:
            while True:
                simulator.AdvanceTo(context.get_time() + 1.0)
    except KeyboardInterrupt:
        pass
    wall = time.perf_counter() - start
    s = emu.systems
    stamp = s["command"].GetOutputPort("stamp").Eval(s["command"].GetMyContextFromRoot(context))
    report = {
        "sim_time": context.get_time(), "wall_time": wall,
        "status_published": s["status_publisher"].num_published,
        "tactile_published": s["tactile_publisher"].num_published,
        "last_command_utime_s": float(stamp[1]) if stamp[0] else None,
        "hand_q": emu.diagram.GetOutputPort("hand.state").Eval(context)[:16].round(4).tolist(),
    }
    print(json.dumps(report), flush=True)
    return 0


def add_parser(subparsers):
    p = subparsers.add_parser("emulate-hardware",
                              help="run the sim station behind the hand's LCM channels (no hand needed)")
    p.add_argument("--scenario", default=None, help="scenario YAML (its station: and hardware: sections)")
    p.add_argument("--duration", type=number(0.0, low_open=False), default=0.0, help="seconds of emulation (0: until Ctrl-C)")
    p.add_argument("--lcm-url", default=None, help="override hardware.lcm_url")
    p.add_argument("--realtime-rate", type=number(0.0, 100.0, low_open=False), default=1.0,
                   help="1: the wall clock; 0: as fast as it goes")
    p.add_argument("--fault", action="append", help=FAULT_HELP)
    p.add_argument("--json", action="store_true", help="print only the final JSON line")
    p.set_defaults(func=run)
    return p


def main(argv=None) -> int:
    """``python -m hybrid_ctrl.commands.emulate_hardware ARGS`` = ``hybrid-ctrl emulate-hardware ARGS``."""

    return cli_main(["emulate-hardware", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
