"""A grasp survives a hardware glitch: through a 100 ms status dropout the hand holds its last
safe command (the squeeze stays), and on recovery the filter resumes from that command under
its rate limit. The hardware path in one process: hardware station <-> memq:// LCM <-> emulator."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import LogVectorOutput

from hybrid_ctrl.diagram import build_diagram
from hybrid_ctrl.scenario import Scenario, validate
from plant.hardware_emulator import EmulatorConfig, FaultWindow
from plant.hardware_station import HardwareConfig
from safety_qp.system import STATUS_HELD

DROP = (3.6, 3.7)  # s: the status stream is silent for 100 ms while the pinch lifts the object
END = 4.3
PERIOD = 0.01


@pytest.fixture(scope="module")
def run():
    scenario = Scenario(station_type="hardware", hardware=HardwareConfig(lcm_url="memq://"),
                        emulator=EmulatorConfig(faults=[FaultWindow("drop_status", *DROP)]))
    scenario.safety.enabled = True
    scenario.station.object = "purse"
    scenario.recording = False
    logs = {}

    def add_logs(builder, hw, emu):
        logs["sent"] = LogVectorOutput(hw.GetOutputPort("hand.position_commanded"), builder, PERIOD)
        logs["fault"] = LogVectorOutput(hw.GetOutputPort("hardware.fault"), builder, PERIOD)
        logs["tactile"] = LogVectorOutput(emu.GetOutputPort("hand.tactile"), builder, PERIOD)

    loop = build_diagram(validate(scenario, "test"), loopback=True, extra=add_logs)
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    filter_log = {}
    safety = loop.controller.safety
    for t in np.arange(PERIOD, END + 1e-9, PERIOD):
        simulator.AdvanceTo(t + PERIOD / 2)  # between two ticks: each sample holds one tick's command
        sc = safety.GetMyContextFromRoot(context)
        filter_log[round(t, 2)] = (safety.GetOutputPort("position_command").Eval(sc).copy(),
                                   safety.GetOutputPort("status").Eval(sc)[0])
    data = {k: (v.FindLog(context).sample_times(), v.FindLog(context).data()) for k, v in logs.items()}
    return loop, data, filter_log


def test_the_dropout_is_seen_as_a_fault_and_the_filter_holds(run):
    _, data, filter_log = run
    t, fault = data["fault"]
    faulted = t[(fault[0] > 0.5) & (t > 1.0)]  # (the first ticks wait for the first status messages)
    assert faulted.min() > DROP[0] and faulted.min() < DROP[0] + 0.05  # stale within a few status periods
    assert faulted.max() >= DROP[1]
    held = [k for k, (_, status) in filter_log.items() if status == STATUS_HELD and k > 1.0]
    commands = np.array([filter_log[k][0] for k in held])
    assert len(held) >= 8 and np.ptp(commands, axis=0).max() == 0.0  # the filter's command does not move


def test_the_hand_keeps_its_last_safe_command_and_the_squeeze(run):
    _, data, _ = run
    t, sent = data["sent"]
    _, fault = data["fault"]
    during = (fault[0] > 0.5) & (t > 1.0)
    assert np.ptp(sent[:, during], axis=1).max() == 0.0  # the latched command is held, not released
    tt, tactile = data["tactile"]
    total = tactile[2::3].sum(0)
    before = total[(tt > DROP[0] - 0.1) & (tt < DROP[0])].mean()
    assert before > 3.0  # it was squeezing the purse
    for window in ((DROP[0], DROP[1]), (DROP[1], END)):
        inside = (tt >= window[0]) & (tt <= window[1])
        assert total[inside].min() > 0.5 * before  # the grasp does not let go


def test_on_recovery_the_command_continues_within_the_rate_limit(run):
    loop, _, filter_log = run
    times = [k for k in sorted(filter_log) if k > 1.0]  # (at start-up the command is seeded from the hand)
    steps = np.array([np.abs(filter_log[b][0] - filter_log[a][0]).max() for a, b in zip(times, times[1:])])
    rate = loop.scenario.safety.max_joint_speed * PERIOD  # rad a tick
    assert steps.max() <= rate + 1e-9
    first_live = next(k for k in times if k > DROP[1] and filter_log[k][1] != STATUS_HELD)
    last_held = max(k for k in times if k < first_live)
    assert np.abs(filter_log[first_live][0] - filter_log[last_held][0]).max() <= rate + 1e-9
