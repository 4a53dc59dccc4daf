"""Control-loop period jitter in hardware mode, against the hardware emulator. Prints JSON.

    python benchmarks/hardware_loop.py [--duration S] [--rates 100 333] [--two-process] [--fifo]

Default: one process, ``memq://``: the hardware station (controller side, a held command
source) and the emulator (sim station) in one Diagram, paced with
``Simulator.set_target_realtime_rate(1)``; the emulator's physics shares the thread, so its
steps delay the controller's ticks. ``--two-process`` also runs controller and emulator as two
processes over UDP multicast inside a network namespace it creates (root only; loopback,
ttl=0; deleted afterwards).

``--fifo`` runs the loops under ``SCHED_FIFO`` priority 20 (root; a real-time control loop's
usual setting; the loops sleep between ticks, and Linux caps real-time tasks at 95% of a
CPU): on a shared machine it keeps other processes' load out of the measurement. 333 Hz means
the hand's 3 ms CAN cycle.

Jitter of a periodic tick with period T: ``|dt_wall - T|`` between consecutive ticks, from
``time.perf_counter`` at each control tick (``LoopJitterMonitor``) and at each command sent.
"""

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from plant.allegro_figures import REVOLUTE_JOINTS
from plant.hardware_emulator import build_loopback
from plant.hardware_station import HardwareConfig, build_hardware_station, make_realtime_simulator, wait_for_status

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
URL = "udpm://239.255.76.67:7667?ttl=0"


def _jitter(times, period):
    t = np.asarray(times)[1:]
    if len(t) < 3:
        return {"ticks": int(len(t))}
    j = np.abs(np.diff(t) - period) * 1e3
    return {"ticks": int(len(t)), "p50_ms": round(float(np.percentile(j, 50)), 4),
            "p99_ms": round(float(np.percentile(j, 99)), 4), "max_ms": round(float(j.max()), 4)}


def _config(rate_hz, url):
    period = 0.003 if round(rate_hz) == 333 else 1.0 / rate_hz
    return HardwareConfig(lcm_url=url, control_period=period, publish_period=period,
                          publish_offset=min(0.001, period / 3))


def _hold_source():
    q = np.clip(np.full(16, 0.3), [j.lower for j in REVOLUTE_JOINTS], [j.upper for j in REVOLUTE_JOINTS])
    return ConstantVectorSource(q)


def one_process(rate_hz: float, duration: float) -> dict:
    config = _config(rate_hz, "memq://")
    loop = build_loopback(_hold_source(), config=config)
    publisher = loop.hardware.systems["publisher"]
    publisher.publish_wall_times = []
    simulator = make_realtime_simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    simulator.AdvanceTo(0.3)  # warm up; then measure
    loop.hardware.jitter.reset()
    publisher.publish_wall_times.clear()
    start = time.perf_counter()
    simulator.AdvanceTo(0.3 + duration)
    wall = time.perf_counter() - start
    fault = loop.hardware_system.GetOutputPort("hardware.fault").Eval(
        loop.hardware_system.GetMyContextFromRoot(context))
    return {"mode": "one process, memq://, emulator physics in the same thread",
            "rate_hz": rate_hz, "duration_s": duration, "realtime_factor": round(duration / wall, 4),
            "control_tick_jitter": _jitter(loop.hardware.jitter.wall_times(), config.control_period),
            "command_send_jitter": _jitter(publisher.publish_wall_times, config.publish_period),
            "commands_sent": len(publisher.publish_wall_times), "fault_at_end": fault.tolist()}


def controller_role(rate_hz: float, duration: float, url: str) -> dict:
    config = _config(rate_hz, url)
    lcm = DrakeLcm(url)
    seen = wait_for_status(lcm, config.status_channel, 60.0)
    station = build_hardware_station(config, lcm=lcm)
    builder = DiagramBuilder()
    hw = builder.AddSystem(station.diagram)
    source = builder.AddSystem(_hold_source())
    builder.Connect(source.get_output_port(), hw.GetInputPort("hand.position_command"))
    diagram = builder.Build()
    publisher = station.systems["publisher"]
    publisher.publish_wall_times = []
    simulator = make_realtime_simulator(diagram)
    simulator.AdvanceTo(0.3)
    station.jitter.reset()
    publisher.publish_wall_times.clear()
    start = time.perf_counter()
    simulator.AdvanceTo(0.3 + duration)
    wall = time.perf_counter() - start
    return {"mode": "two processes, udpm in a private network namespace", "rate_hz": rate_hz,
            "duration_s": duration, "realtime_factor": round(duration / wall, 4),
            "emulator_seen": bool(seen),
            "control_tick_jitter": _jitter(station.jitter.wall_times(), config.control_period),
            "command_send_jitter": _jitter(publisher.publish_wall_times, config.publish_period),
            "commands_sent": len(publisher.publish_wall_times)}


def two_process(rate_hz: float, duration: float) -> dict:
    if shutil.which("ip") is None or os.geteuid() != 0:
        return {"mode": "two processes", "rate_hz": rate_hz, "skipped": "needs root and iproute2"}
    name = f"hc-bench-{os.getpid()}"
    if subprocess.run(["ip", "netns", "add", name], capture_output=True).returncode != 0:
        return {"mode": "two processes", "rate_hz": rate_hz, "skipped": "cannot create a network namespace"}
    env = dict(os.environ, PYTHONPATH=str(ROOT), DRAKE_ALLOW_NETWORK="lcm")
    emulator = None
    try:
        for cmd in (("link", "set", "lo", "up"), ("link", "set", "lo", "multicast", "on"),
                    ("route", "add", "224.0.0.0/4", "dev", "lo")):
            subprocess.run(["ip", "netns", "exec", name, "ip", *cmd], check=True)
        ns = ["ip", "netns", "exec", name, sys.executable]
        emulator = subprocess.Popen(ns + ["-m", "hybrid_ctrl.commands.emulate_hardware", "--lcm-url", URL,
                                          "--duration", "0", "--json"], env=env, cwd=ROOT,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
        out = subprocess.run(ns + [__file__, "--role", "controller", "--rates", str(rate_hz),
                                   "--duration", str(duration)], env=env, cwd=ROOT,
                             capture_output=True, text=True, timeout=duration + 120)
        if out.returncode != 0:
            return {"mode": "two processes", "rate_hz": rate_hz, "error": out.stderr[-1000:]}
        return json.loads(out.stdout.strip().splitlines()[-1])
    finally:
        if emulator is not None:
            os.killpg(emulator.pid, signal.SIGINT)
            try:
                emulator.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(emulator.pid, signal.SIGKILL)
                emulator.communicate()
        subprocess.run(["ip", "netns", "del", name], capture_output=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=5.0)
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 333.0])
    parser.add_argument("--two-process", action="store_true")
    parser.add_argument("--fifo", action="store_true", help="also measure under SCHED_FIFO 20")
    parser.add_argument("--role", choices=("controller",), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "controller":
        print(json.dumps(controller_role(args.rates[0], args.duration, URL)))
        return 0
    load = round(os.getloadavg()[0], 2)
    policies = ["default"] + (["SCHED_FIFO 20"] if args.fifo else [])
    results = []
    for policy in policies:
        if policy != "default":
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))  # children inherit it
            except (PermissionError, AttributeError, OSError) as error:
                results.append({"scheduling": policy, "skipped": str(error)})
                continue
        for run in ([one_process] + ([two_process] if args.two_process else [])):
            for rate in args.rates:
                results.append(dict(scheduling=policy, **run(rate, args.duration)))
    print(json.dumps({
        "benchmark": "hardware_loop", "host": platform.node(), "cpus": os.cpu_count(),
        "load_average_1min_at_start": load,
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "goal": "p99 control-tick jitter < 1 ms at 100 Hz", "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
