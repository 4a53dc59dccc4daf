"""Injected faults in the emulator trigger the watchdogs' defined behaviour.

One run, four windows (emulator clock = controller clock here, one process over memq):
status dropped 0.5-0.6 s (stale), status dropped 0.8-0.812 s (4 messages: a gap, never
stale), tactile frozen 1.0-1.2 s, wrong layout fingerprint 1.4-1.5 s.
"""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from hardware_rig import build_logged_loopback, ramp_value
from plant.hardware_emulator import EmulatorConfig, FaultWindow
from plant.hardware_station import HardwareConfig
from plant.watchdog import (STATUS_GAP, STATUS_STALE, TACTILE_GAP, TACTILE_LAYOUT, TACTILE_STALE)

WINDOWS = dict(drop=(0.5, 0.6), gap=(0.8, 0.812), freeze=(1.0, 1.2), fingerprint=(1.4, 1.5))
CONFIG = HardwareConfig(max_status_age_periods=5, max_status_gap_periods=3.5,
                        max_tactile_age_periods=5, recover_messages=3)


@pytest.fixture(scope="module")
def run():
    faults = [FaultWindow("drop_status", *WINDOWS["drop"]), FaultWindow("drop_status", *WINDOWS["gap"]),
              FaultWindow("freeze_tactile", *WINDOWS["freeze"]),
              FaultWindow("wrong_fingerprint", *WINDOWS["fingerprint"])]
    loop, logs = build_logged_loopback(CONFIG, EmulatorConfig(faults=faults))
    simulator = Simulator(loop.diagram)
    context = simulator.get_mutable_context()
    loop.setup_context(context)
    simulator.AdvanceTo(1.7)
    return loop, logs, context


def _between(t, a, b):
    return (t > a) & (t < b)


def _reasons(logs, context):
    t, fault = logs.at(logs.fault, context)
    return t, fault, fault[:, 1].astype(int)


def test_dropped_status_goes_stale_holds_and_stops_publishing(run):
    loop, logs, context = run
    a, b = WINDOWS["drop"]
    t, fault, reason = _reasons(logs, context)
    max_age = CONFIG.max_status_age_periods * CONFIG.status_period
    stale = _between(t, a + max_age + 0.004, b)
    assert np.all(reason[stale] & STATUS_STALE) and np.all(fault[stale, 0] == 1)
    assert np.all(fault[stale, 2] > max_age)
    assert not np.any(reason[_between(t, 0.05, a)])  # fresh before
    # recovers once fresh status returns: a gap first, then clear
    after = _between(t, b + 0.02, WINDOWS["gap"][0])
    assert np.all(reason[after] == 0)
    assert np.any(reason[_between(t, b, b + 0.02)] & STATUS_GAP)
    # safe hold: the command sent stays constant while the ramp goes on, then follows again
    tc, commanded = logs.at(logs.commanded, context)
    held = commanded[_between(tc, a + max_age + 0.012, b)]
    assert np.ptp(held, axis=0).max() == 0.0
    assert np.abs(ramp_value(b) - held[0]).max() > 0.05  # the ramp moved on meanwhile
    resumed = _between(tc, b + 0.03, WINDOWS["gap"][0])
    assert np.abs(commanded[resumed] - ramp_value(tc[resumed])).max() < 0.05
    # nothing published while stale: the emulated driver's last command gets old
    ts, stamp = logs.at(logs.emulator_command_stamp, context)
    quiet = _between(ts, a + max_age + 0.015, b)
    assert np.ptp(stamp[quiet, 1]) == 0.0
    assert np.all(ts[quiet] - stamp[quiet, 1] > 0.0)


def test_short_drop_is_a_gap_fault_but_not_stale(run):
    _, logs, context = run
    a, b = WINDOWS["gap"]
    t, _, reason = _reasons(logs, context)
    window = _between(t, a, b + 0.03)
    assert np.any(reason[window] & STATUS_GAP)
    assert not np.any(reason[window] & STATUS_STALE)
    assert np.all(reason[_between(t, b + 0.03, WINDOWS["freeze"][0])] == 0)


def test_frozen_tactile_goes_stale_and_recovers(run):
    _, logs, context = run
    a, b = WINDOWS["freeze"]
    t, fault, reason = _reasons(logs, context)
    max_age = CONFIG.max_tactile_age_periods * CONFIG.tactile_period
    assert not np.any(reason[_between(t, a, a + max_age - 0.005)])  # still within the age limit
    stale = _between(t, a + max_age + 0.015, b)
    assert np.all(reason[stale] & TACTILE_STALE) and np.all(fault[stale, 3] > max_age)
    assert np.any(reason[_between(t, b, b + 0.04)] & TACTILE_GAP)
    assert np.all(reason[_between(t, b + 0.04, WINDOWS["fingerprint"][0])] == 0)
    tt, tactile = logs.at(logs.tactile, context)
    frozen = tactile[_between(tt, a + 0.015, b)]
    assert np.ptp(frozen, axis=0).max() == 0.0  # the same frame all along


def test_wrong_fingerprint_gives_zeros_and_a_layout_fault(run):
    loop, logs, context = run
    a, b = WINDOWS["fingerprint"]
    t, fault, reason = _reasons(logs, context)
    bad = _between(t, a + 0.015, b)
    assert np.all(reason[bad] & TACTILE_LAYOUT) and np.all(fault[bad, 0] == 1)
    tt, tactile = logs.at(logs.tactile, context)
    n = 3 * loop.hardware.layout.num_taxels
    assert tactile.shape[1] == n
    assert np.all(tactile[_between(tt, a + 0.015, b)] == 0.0)
    assert np.abs(tactile[_between(tt, a - 0.1, a)]).sum() > 0  # it read touch before
    assert np.all(reason[_between(t, b + 0.04, 1.7)] == 0)
    assert np.abs(tactile[_between(tt, b + 0.04, 1.7)]).sum() > 0
