"""Controller and emulator as two processes over UDP multicast, inside a network namespace this
test creates (loopback only, ttl=0: nothing leaves the namespace). Skipped where one cannot be
created (not root, no ``ip``, no netns support); the namespace is always deleted."""

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hardware_rig import CURL

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
URL = "udpm://239.255.76.67:7667?ttl=0"
DURATION = 3.0


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


@pytest.fixture
def netns():
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to create a network namespace")
    if os.geteuid() != 0:
        pytest.skip("creating a network namespace needs root")
    name = f"hc-test-{os.getpid()}"
    made = _ip("netns", "add", name, check=False)
    if made.returncode != 0:
        pytest.skip(f"cannot create network namespace: {made.stderr.strip()}")
    try:
        for cmd in (("link", "set", "lo", "up"), ("link", "set", "lo", "multicast", "on"),
                    ("route", "add", "224.0.0.0/4", "dev", "lo")):
            _ip("netns", "exec", name, "ip", *cmd)
        yield name
    finally:
        _ip("netns", "del", name, check=False)


def _in_ns(name, *argv):
    env = dict(os.environ, PYTHONUNBUFFERED="1", DRAKE_ALLOW_NETWORK="lcm")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return ["ip", "netns", "exec", name, *argv], env


@pytest.mark.slow
def test_controller_and_emulator_processes_in_a_namespace(netns):
    cmd, env = _in_ns(netns, sys.executable, "-m", "hybrid_ctrl.commands.emulate_hardware",
                      "--lcm-url", URL, "--duration", "0", "--json")
    emulator = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
    try:
        cmd, env = _in_ns(netns, sys.executable, str(HERE / "hardware_controller_proc.py"), URL, str(DURATION))
        controller = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
    finally:
        os.killpg(emulator.pid, signal.SIGINT)
        try:
            emu_out, emu_err = emulator.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(emulator.pid, signal.SIGKILL)
            emu_out, emu_err = emulator.communicate()
    assert controller.returncode == 0, controller.stderr[-2000:]
    ctrl = json.loads(controller.stdout.strip().splitlines()[-1])
    print("controller:", ctrl)
    assert ctrl["emulator_seen_before_start"], emu_err[-2000:]
    assert emu_out.strip(), emu_err[-2000:]
    emu = json.loads(emu_out.strip().splitlines()[-1])
    # the command crossed the process boundary and the emulated hand followed it
    assert ctrl["commanded"] == pytest.approx(CURL.tolist())
    assert emu["last_command_utime_s"] is not None
    assert emu["hand_q"][1] > 1.0 and emu["hand_q"][5] > 1.0
    # the controller measured the emulated hand and read its skin
    assert ctrl["q"][1] > 1.0
    assert ctrl["tactile_size"] == 3 * 384 and ctrl["tactile_normal_sum"] > 0.5
    # fresh at some point (how often depends on the machine's load: the watchdog's default
    # limits are 15 ms for status, which a loaded 2-core machine without real-time
    # scheduling misses now and then; hardware_loop.py measures that)
    assert ctrl["ever_fresh"]
    assert ctrl["published"] > 0 and ctrl["jitter"]["ticks"] > 100
