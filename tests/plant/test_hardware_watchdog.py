"""Watchdog rules per stream, and the safe hold, without LCM."""

import numpy as np
import pytest

from plant.watchdog import (FAULT_SIZE, STATUS_MISSING, TACTILE_LAYOUT, TACTILE_MISSING,
                            HardwareWatchdog, SafeHold, StreamLimits, reason_names, stream_step)

LIMITS = StreamLimits(period=0.003, max_age_periods=5, max_gap_periods=3.5, recover_messages=3)
MISSING, STALE, GAP, INVALID = 1, 2, 4, 8


def feed(ticks):
    """ticks: (now, stamp) pairs; returns the bits after each."""
    s, out = np.zeros(5), []
    for now, stamp in ticks:
        s, bits, age = stream_step(s, now, stamp, LIMITS)
        out.append((bits, age))
    return out


def steady(n, t0=0.0, u0=0.0):
    return [(t0 + 0.003 * k, (1, u0 + 0.003 * k, 1)) for k in range(n)]


def test_fresh_after_recover_messages_and_missing_before():
    out = feed([(0.0, (0, 0, 0))] + steady(5, 0.003))
    assert out[0][0] == MISSING
    assert [b for b, _ in out[1:3]] == [MISSING, MISSING]  # 1 and 2 messages: not yet
    assert [b for b, _ in out[3:]] == [0, 0, 0]


def test_silence_goes_stale_after_max_age_and_recovers_through_gap():
    ticks = steady(10)
    last = ticks[-1][1]
    ticks += [(0.027 + 0.003 * k, last) for k in range(1, 8)]  # same stamp: no new message
    out = feed(ticks)
    ages = [a for _, a in out[10:]]
    bits = [b for b, _ in out[10:]]
    assert all(b == 0 for b, a in zip(bits, ages) if a <= LIMITS.max_age)
    assert all(b == STALE for b, a in zip(bits, ages) if a > LIMITS.max_age + 1e-9)
    assert bits[-1] == STALE
    # resume: the utime jump is a gap; fresh again after recover_messages in-time messages
    resume = [(0.051 + 0.003 * k, (1, 0.051 + 0.003 * k, 1)) for k in range(4)]
    out = feed(ticks + resume)[-4:]
    assert [b for b, _ in out] == [GAP, GAP, 0, 0]


def test_short_drop_is_a_gap_not_staleness():
    ticks = steady(6) + [(0.018 + 0.003 * k, (1, 0.015, 1)) for k in range(1, 4)]  # 3 ticks silent
    ticks += [(0.03, (1, 0.03, 1))]  # utime jump 15 ms > 3.5 periods
    bits = [b for b, _ in feed(ticks)]
    assert STALE not in bits and bits[-1] == GAP


def test_frozen_utime_with_fresh_values_is_stale_and_backwards_clock_is_a_gap():
    frozen = steady(4)
    frozen += [(0.012 + 0.003 * k, frozen[-1][1]) for k in range(1, 8)]
    assert feed(frozen)[-1][0] == STALE
    back = steady(6) + [(0.018, (1, 0.001, 1))]
    assert feed(back)[-1][0] == GAP


def test_invalid_message_is_a_fault_until_valid_ones_recover():
    ticks = steady(5) + [(0.015, (1, 0.015, 0))] + [(0.018 + 0.003 * k, (1, 0.018 + 0.003 * k, 1))
                                                    for k in range(3)]
    bits = [b for b, _ in feed(ticks)]
    assert bits[5] & INVALID
    assert bits[6] == GAP and bits[7] == GAP and bits[8] == 0


def _fixed(system, values):
    context = system.CreateDefaultContext()
    for name, value in values.items():
        system.GetInputPort(name).FixValue(context, np.asarray(value, float))
    return context


def test_watchdog_system_reports_reason_bits_and_ages():
    from pydrake.systems.analysis import Simulator

    wd = HardwareWatchdog(LIMITS, StreamLimits(0.01), period=0.003)
    sim = Simulator(wd, _fixed(wd, {"status_stamp": [0, 0, 0], "tactile_stamp": [1, 0.0, 0]}))
    sim.AdvanceTo(0.0301)
    fault = wd.GetOutputPort("fault").Eval(sim.get_context())
    assert fault.shape == (FAULT_SIZE,) and fault[0] == 1
    assert int(fault[1]) & STATUS_MISSING and int(fault[1]) & TACTILE_LAYOUT
    assert set(reason_names(fault[1])) >= {"status_missing", "tactile_layout"}
    assert fault[2] == pytest.approx(0.03, abs=1e-9)  # nothing valid since the start
    off = HardwareWatchdog(LIMITS, StreamLimits(0.01), period=0.003, watch_tactile=False)
    sim = Simulator(off, _fixed(off, {"status_stamp": [0, 0, 0], "tactile_stamp": [0, 0, 0]}))
    sim.AdvanceTo(0.01)
    assert not int(off.GetOutputPort("fault").Eval(sim.get_context())[1]) & TACTILE_MISSING


def _hold(fault_flag, command, measured, has_sent=None):
    lower, upper = -np.ones(16), np.ones(16)
    hold = SafeHold(lower, upper, np.zeros(16), period=0.01)
    context = _fixed(hold, {"position_command": command, "fault": [fault_flag, 0, 0, 0],
                            "state": np.concatenate([measured, np.zeros(16)])})
    if has_sent is not None:
        context.get_mutable_discrete_state_vector().SetFromVector(np.concatenate([has_sent, [1, 1]]))
    update = hold.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value()
    return update[:16], update[17]


def test_safe_hold_sends_clamped_command_when_fresh():
    sent, enable = _hold(0, np.full(16, 2.0), np.zeros(16))
    np.testing.assert_array_equal(sent, np.ones(16))
    assert enable == 1


def test_safe_hold_keeps_last_sent_on_fault_and_measured_if_none_sent():
    last = np.full(16, 0.3)
    sent, enable = _hold(1, np.full(16, 0.9), np.full(16, 0.5), has_sent=last)
    np.testing.assert_array_equal(sent, last)
    assert enable == 0
    sent, enable = _hold(1, np.full(16, 0.9), np.full(16, 0.5))
    np.testing.assert_array_equal(sent, np.full(16, 0.5))
    assert enable == 0
    sent, enable = _hold(0, np.full(16, np.nan), np.zeros(16), has_sent=last)  # NaN: hold
    np.testing.assert_array_equal(sent, last)
    assert enable == 0
