"""An implausible status or skin frame (finite but impossible) is a fault of its stream and holds,
as NaN does; a second sender on the status channel (a clock that goes back) is a fault, said in
the fault port, until the channel is the stream's alone again."""

import numpy as np
import pytest
from drake import lcmt_allegro_status
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from plant.hardware_station import HardwareConfig, build_hardware_station
from plant.joint_order import joint_order
from plant.lcm_systems import MAX_TAXEL_FORCE, AllegroStatusDecoder, SkinFrameDecoder, TolerantSkinFrame, TolerantStatus
from plant.lcm_tactile import make_skin_frame
from plant.watchdog import STATUS_CLOCK, STATUS_INVALID, reason_names

Q0 = np.full(16, 0.1)
ORDER = joint_order("drake_example")


def _status(utime, q=0.3, v=0.0, index=None, value=None):
    msg = lcmt_allegro_status()
    msg.utime, msg.num_joints = int(utime), 16
    qs, vs = np.full(16, q), np.full(16, v)
    if index is not None:
        (qs if index[0] == "q" else vs)[index[1]] = value
    msg.joint_position_measured = ORDER.to_driver(qs).tolist()
    msg.joint_velocity_estimated = ORDER.to_driver(vs).tolist()
    msg.joint_position_commanded = ORDER.to_driver(np.full(16, q)).tolist()
    msg.joint_torque_commanded = [0.0] * 16
    return msg


def _eval(system, msg, port):
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, AbstractValue.Make(msg))
    return system.GetOutputPort(port).Eval(context)


@pytest.mark.parametrize("field, value", [("q", 50.0), ("q", 1e30), ("q", -4.0), ("v", 1e6), ("v", -1e3)])
def test_an_implausible_status_is_invalid_and_never_passed_on(field, value):
    decoder = AllegroStatusDecoder(ORDER, Q0)
    good = TolerantStatus.decode(_status(1000).encode())
    assert _eval(decoder, good, "stamp")[2] == 1.0
    bad = TolerantStatus.decode(_status(1000, index=(field, 5), value=value).encode())
    stamp = _eval(decoder, bad, "stamp")
    assert stamp[0] == 1.0 and stamp[2] == 0.0  # received, not valid: a fault of the stream
    state = _eval(decoder, bad, "state")
    assert np.array_equal(state[:16], Q0) and np.array_equal(state[16:], np.zeros(16))


@pytest.mark.parametrize("value", [1e30, -2 * MAX_TAXEL_FORCE])
def test_an_implausible_skin_frame_is_invalid_and_reads_zero(value):
    decoder = SkinFrameDecoder(4, "abcd")
    values = np.linspace(0, 1, 12)
    values[7] = value
    frame = TolerantSkinFrame.decode(make_skin_frame(1000, "tiny", "abcd", values).encode())
    assert _eval(decoder, frame, "stamp")[2] == 0.0
    assert np.array_equal(_eval(decoder, frame, "tactile"), np.zeros(12))


def _station():
    lcm = DrakeLcm("memq://")
    cfg = HardwareConfig(watch_tactile=False)
    station = build_hardware_station(cfg, lcm=lcm)
    sim = Simulator(station.diagram)
    station.diagram.GetInputPort("hand.position_command").FixValue(sim.get_mutable_context(), np.full(16, 0.3))
    sim.Initialize()
    return station, sim, lcm, cfg


def _run(station, sim, lcm, cfg, messages):
    """Publish each tick's messages on the status channel, then advance one status period;
    returns the fault reason after each tick."""
    reasons = []
    for tick in messages:
        for msg in tick:
            lcm.Publish(cfg.status_channel, msg.encode(), None)
        sim.AdvanceTo(sim.get_context().get_time() + cfg.status_period)
        reasons.append(int(station.diagram.GetOutputPort("hardware.fault").Eval(sim.get_context())[1]))
    return reasons


def test_an_implausible_status_faults_the_station_and_holds_the_command():
    station, sim, lcm, cfg = _station()
    period_us = int(cfg.status_period * 1e6)
    steady = [[_status(1000 + k * period_us)] for k in range(20)]
    reasons = _run(station, sim, lcm, cfg, steady)
    assert reasons[-1] == 0
    sent = station.systems["publisher"].num_published
    assert sent > 0
    bad = [[_status(1000 + (20 + k) * period_us, q=50.0)] for k in range(10)]
    reasons = _run(station, sim, lcm, cfg, bad)
    assert all(r & STATUS_INVALID for r in reasons[1:]), [reason_names(r) for r in reasons]
    q = station.diagram.GetOutputPort("hand.state").Eval(sim.get_context())[:16]
    assert np.all(np.abs(q) < 5)  # 50 rad never reaches the controller
    assert station.systems["publisher"].num_published <= sent + 1  # nothing sent while in fault


def test_a_second_sender_with_an_older_clock_on_the_status_channel_is_a_fault():
    station, sim, lcm, cfg = _station()
    period_us = int(cfg.status_period * 1e6)
    reasons = _run(station, sim, lcm, cfg, [[_status(1000 + k * period_us)] for k in range(20)])
    assert reasons[-1] == 0
    sent = station.systems["publisher"].num_published
    # every tick: the hand's message, then an impostor's, whose own clock is steady but 0.5 s older,
    # so the watchdog (which samples the latest message) sees only a steady in-time stream
    both = [[_status(1000 + k * period_us), _status(1000 + k * period_us - 500_000, q=0.5)]
            for k in range(20, 40)]
    reasons = _run(station, sim, lcm, cfg, both)
    assert all(r & STATUS_CLOCK for r in reasons[1:]), [reason_names(r) for r in reasons]
    assert "status_clock" in reason_names(reasons[-1])
    assert station.systems["publisher"].num_published <= sent + 1  # the command holds
    assert station.systems["status_clock"].back_steps >= 19
    # the impostor stops: the stream recovers after recover_messages in-time messages
    reasons = _run(station, sim, lcm, cfg, [[_status(1000 + k * period_us)] for k in range(40, 50)])
    assert reasons[-1] == 0
