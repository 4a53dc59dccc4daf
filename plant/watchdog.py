"""Watchdogs on the hardware streams, and the safe hold they switch the command to.

:class:`HardwareWatchdog` samples the decoders' ``stamp`` vectors ``[received, utime_s,
valid]`` (see :mod:`plant.lcm_systems`) every ``period`` and tracks, per stream (hand status,
tactile): a message is *new* when its utime differs from the last one seen; its *arrival*
is the watchdog tick that first saw it; its *age* is ``now - arrival`` of the latest valid
message. A new message is *in time* when ``0 < utime - utime_prev <= max_gap``; a run of
in-time messages starts at the first message, after a gap, after the sender's clock went
back, or after an invalid message. A stream is fresh when

    received  and  valid  and  age <= max_age  and  run >= recover_messages,

with ``max_age = max_age_periods * stream_period`` and ``max_gap = max_gap_periods *
stream_period``. A frozen stream (same utime repeated, or silence) goes stale; dropped
messages show as a utime gap.

Output ``fault`` (4) = ``[fault, reason, status_age_s, tactile_age_s]``: ``fault`` 1 when any
reason bit is set; ``reason`` a bitmask (stored as a float, exact below 2**24) of

====  ==================  ===================================================
bit   name                meaning
====  ==================  ===================================================
1     STATUS_MISSING      no status yet, or fewer than recover_messages since start
2     STATUS_STALE        latest valid status older than max_status_age
4     STATUS_GAP          recovering from a gap / clock jump / invalid message
8     STATUS_INVALID      latest status malformed (not 16 joints, undecodable, NaN or inf)
                          or implausible (angle or speed out of bounds, plant.lcm_systems)
16    TACTILE_MISSING     as above, tactile stream
32    TACTILE_STALE
64    TACTILE_GAP
128   TACTILE_LAYOUT      latest frame has another layout fingerprint or size, a NaN or inf,
                          or an implausible force
256   STATUS_CLOCK        a second sender: a status message's clock went back (see below)
512   TACTILE_CLOCK       as above, tactile stream
====  ==================  ===================================================

Second sender. The watchdog samples only the latest message, so a sender that always
overwrites the real one with a steady clock of its own would pass. With ``watch_clocks`` the
watchdog also reads a count of the messages whose utime was *below* the one before on the
channel, every message counted (:class:`ChannelClock`, subscribed to the raw channel beside
the decoder): a stream's own clock never goes back, so a rise of that count is a fault of the
stream (``*_CLOCK``, and the run restarts as after a gap). It lasts until ``recover_messages``
in-time messages arrive with no further step back, i.e. while the second sender keeps
sending, the stream stays in fault and the command holds.

Ages are seconds since the last valid message (since the start while none arrived).

:class:`SafeHold` latches the command that is sent: while ``fault == 0`` it is the input
command clamped to the joint limits; on a fault it keeps the last command sent (the
driver keeps tracking it: a hold, not a release) or, if none was ever sent, the measured
position; its ``enable`` output is 0 so that nothing is published until the streams are
fresh again. A non-finite command is treated the same way.
"""

from __future__ import annotations

import struct as _struct
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import LeafSystem

STATUS_MISSING, STATUS_STALE, STATUS_GAP, STATUS_INVALID = 1, 2, 4, 8
TACTILE_MISSING, TACTILE_STALE, TACTILE_GAP, TACTILE_LAYOUT = 16, 32, 64, 128
STATUS_CLOCK, TACTILE_CLOCK = 256, 512
REASONS = {
    STATUS_MISSING: "status_missing", STATUS_STALE: "status_stale", STATUS_GAP: "status_gap",
    STATUS_INVALID: "status_invalid", TACTILE_MISSING: "tactile_missing",
    TACTILE_STALE: "tactile_stale", TACTILE_GAP: "tactile_gap", TACTILE_LAYOUT: "tactile_layout",
    STATUS_CLOCK: "status_clock", TACTILE_CLOCK: "tactile_clock",
}
FAULT_SIZE = 4
_MISSING, _STALE, _GAP, _INVALID = 1, 2, 4, 8  # per-stream bits, shifted by 4 for tactile


def reason_names(reason: float) -> list:
    """The names of the bits set in a ``reason`` code."""
    code = int(reason)
    return [name for bit, name in REASONS.items() if code & bit]


@dataclass(frozen=True)
class StreamLimits:
    period: float  # s, the sender's nominal period
    max_age_periods: float = 5.0
    max_gap_periods: float = 3.5
    recover_messages: int = 3

    def __post_init__(self):
        object.__setattr__(self, "max_age", self.max_age_periods * self.period)
        object.__setattr__(self, "max_gap", self.max_gap_periods * self.period)


# Per-stream state: [has, last_utime, last_arrival, run, broken]
_STREAM_STATE = 5


def stream_step(s: np.ndarray, now: float, stamp, limits: StreamLimits):
    """One watchdog tick for one stream. Returns ``(new_state, bits, age)``."""
    has, last_utime, arrival, run, broken = (float(x) for x in s)
    received, utime, valid = float(stamp[0]) > 0.5, float(stamp[1]), float(stamp[2]) > 0.5
    if received and (has < 0.5 or utime != last_utime):
        step = utime - last_utime
        if not valid:
            run, broken = 0.0, 1.0
        else:
            if has < 0.5:
                run = 1.0
            elif 0.0 < step <= limits.max_gap + 1e-9:
                run += 1.0
            else:
                run, broken = 1.0, 1.0
            arrival = now
        has, last_utime = 1.0, utime
    bits = 0
    age = now - arrival
    if has < 0.5:
        bits |= _MISSING
    else:
        if not valid:
            bits |= _INVALID
        if age > limits.max_age + 1e-9:
            bits |= _STALE
        if run < limits.recover_messages:
            bits |= _GAP if broken > 0.5 else _MISSING
    if run >= limits.recover_messages:
        broken = 0.0
    return np.array([has, last_utime, arrival, run, broken]), bits, age


class ChannelClock(LeafSystem):
    """Counts, on an LCM ``channel``, every message whose ``utime`` (the first field after the
    8-byte type fingerprint, as in ``lcmt_allegro_status`` and ``lcmt_skin_frame``) is below
    the previous message's: a clock that is not the stream's. The LCM callback counts in
    Python (``messages``, ``back_steps``); a periodic update copies the count into the
    discrete state every ``period``, which output ``back_steps`` (1) reads."""

    def __init__(self, lcm, channel: str, period: float):
        super().__init__()
        self.messages = 0
        self.back_steps = 0
        self._last = None
        lcm.Subscribe(channel, self._on_message)
        self._xd = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._copy)
        self.DeclareVectorOutputPort("back_steps", 1,
                                     lambda c, o: o.SetFromVector(c.get_discrete_state(self._xd).value()),
                                     prerequisites_of_calc={self.xd_ticket()})

    def _on_message(self, data: bytes) -> None:
        if len(data) < 16:
            return  # not a stamped message: the decoder reports it
        (utime,) = _struct.unpack(">q", bytes(data[8:16]))
        self.messages += 1
        if self._last is not None and utime < self._last:
            self.back_steps += 1
        self._last = utime

    def _copy(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._xd).SetAtIndex(0, float(self.back_steps))


class HardwareWatchdog(LeafSystem):
    """Stamps of the status and tactile streams -> ``fault`` (4), sampled every ``period``.
    See the module docstring for the rules and the reason bits. ``watch_clocks``: inputs
    ``status_clock`` and ``tactile_clock`` (1 each: a :class:`ChannelClock`'s ``back_steps``)
    are declared and read."""

    def __init__(self, status: StreamLimits, tactile: StreamLimits, period: float,
                 watch_tactile: bool = True, watch_clocks: bool = False):
        super().__init__()
        self._limits = (status, tactile)
        self._watch_tactile = watch_tactile
        self._stamps = (self.DeclareVectorInputPort("status_stamp", 3),
                        self.DeclareVectorInputPort("tactile_stamp", 3))
        self._clocks = ((self.DeclareVectorInputPort("status_clock", 1),
                         self.DeclareVectorInputPort("tactile_clock", 1)) if watch_clocks else None)
        # [status stream, tactile stream, fault (4), per stream: back steps seen, clock fault]
        initial = np.zeros(2 * _STREAM_STATE + FAULT_SIZE + 4)
        initial[2 * _STREAM_STATE:2 * _STREAM_STATE + FAULT_SIZE] = [
            1.0, STATUS_MISSING | TACTILE_MISSING * watch_tactile, 0, 0]
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
        self.DeclareVectorOutputPort("fault", FAULT_SIZE, self._fault,
                                     prerequisites_of_calc={self.xd_ticket()})

    def _tick(self, context, discrete_state):
        x = context.get_discrete_state(self._state).value()
        now = context.get_time()
        out = x.copy()
        reason, ages = 0, [0.0, 0.0]
        for i, (port, limits) in enumerate(zip(self._stamps, self._limits)):
            if i == 1 and not self._watch_tactile:
                continue
            sl = slice(i * _STREAM_STATE, (i + 1) * _STREAM_STATE)
            stream = x[sl].copy()
            seen, clock = 2 * _STREAM_STATE + FAULT_SIZE + 2 * i, 2 * _STREAM_STATE + FAULT_SIZE + 2 * i + 1
            if self._clocks is not None:
                back = float(self._clocks[i].Eval(context)[0])
                if back > x[seen]:  # a step back since the last tick: restart the run
                    stream[3], stream[4] = 0.0, 1.0
                    out[seen], out[clock] = back, 1.0
            out[sl], bits, ages[i] = stream_step(stream, now, port.Eval(context), limits)
            if out[clock] > 0.5:
                if out[sl][3] >= limits.recover_messages:
                    out[clock] = 0.0
                else:
                    reason |= STATUS_CLOCK << i
            reason |= bits << (4 * i)
        out[2 * _STREAM_STATE:2 * _STREAM_STATE + FAULT_SIZE] = [float(reason != 0), float(reason),
                                                                 ages[0], ages[1]]
        discrete_state.get_mutable_vector(self._state).SetFromVector(out)

    def _fault(self, context, output):
        output.SetFromVector(
            context.get_discrete_state(self._state).value()[2 * _STREAM_STATE:2 * _STREAM_STATE + FAULT_SIZE])


class SafeHold(LeafSystem):
    """Latches the command to send every ``period`` (at k*period + offset); see the module
    docstring. Inputs ``position_command`` (16), ``fault`` (4), ``state`` (32, measured);
    outputs ``position_commanded`` (16, the latched command) and ``enable`` (1)."""

    def __init__(self, lower, upper, q_initial, period: float, offset: float = 0.0):
        super().__init__()
        self._lower, self._upper = np.asarray(lower, float), np.asarray(upper, float)
        n = len(self._lower)
        self._n = n
        self._cmd = self.DeclareVectorInputPort("position_command", n)
        self._fault = self.DeclareVectorInputPort("fault", FAULT_SIZE)
        self._state_in = self.DeclareVectorInputPort("state", 2 * n)
        initial = np.concatenate([np.clip(q_initial, self._lower, self._upper), [0.0, 0.0]])
        self._xd = self.DeclareDiscreteState(initial)  # [sent(n), has_sent, enable]
        self.DeclarePeriodicDiscreteUpdateEvent(period, offset, self._latch)
        self.DeclareVectorOutputPort("position_commanded", n,
                                     lambda c, o: o.SetFromVector(self._x(c)[:n]),
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("enable", 1, lambda c, o: o.SetAtIndex(0, self._x(c)[n + 1]),
                                     prerequisites_of_calc={self.xd_ticket()})

    def _x(self, context):
        return context.get_discrete_state(self._xd).value()

    def _latch(self, context, discrete_state):
        n = self._n
        x = self._x(context).copy()
        cmd = self._cmd.Eval(context)
        if self._fault.Eval(context)[0] < 0.5 and np.all(np.isfinite(cmd)):
            x[:n] = np.clip(cmd, self._lower, self._upper)
            x[n], x[n + 1] = 1.0, 1.0
        else:
            x[n + 1] = 0.0
            if x[n] < 0.5:
                x[:n] = np.clip(self._state_in.Eval(context)[:n], self._lower, self._upper)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(x)
