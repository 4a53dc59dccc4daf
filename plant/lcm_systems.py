"""LeafSystems between LCM messages and the station's vectors, and a gated LCM publisher.

Every *decoder* outputs a ``stamp`` vector ``[received, utime_s, valid]``: ``received`` 1 once
any message arrived, ``utime_s`` the message's ``utime`` in seconds, ``valid`` 1 when the
latest message decoded, matches what the receiver expects (16 joints; the skin layout's
fingerprint and taxel count) and holds only finite, physically plausible numbers (a NaN or
inf in any field, a joint angle outside the hand's limits by more than
:data:`JOINT_MARGIN`, a joint speed over :data:`MAX_JOINT_SPEED` or a taxel force over
:data:`MAX_TAXEL_FORCE` makes the message invalid: a fault of its stream, as a stale one is,
and its values are never passed on). The watchdog (:mod:`plant.watchdog`) reads only stamps.

Joint vectors on the project side are in project order; messages are in the driver's order
(:class:`plant.joint_order.JointOrder`).
"""

from __future__ import annotations

import time

import numpy as np
from drake import lcmt_allegro_command, lcmt_allegro_status
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from plant.allegro_figures import NUM_JOINTS, REVOLUTE_JOINTS
from plant.config import ConfigError
from plant.joint_order import JointOrder
from plant.lcm_tactile import fast_copy, lcmt_skin_frame, make_skin_frame, tolerant
from plant.plausibility import load_plausibility

STAMP_SIZE = 3
# Plausibility bounds on what a sender reports, from the shipped plant/data/plausibility.yaml
# (plant.plausibility: one table for the hardware ports and the datasets). Joint angles: the
# figures' limits (plant.allegro_figures) widened by the file's joint margin, measured and
# commanded alike; joint speeds and taxel forces (per axis): the file's maxima.
_BOUNDS = load_plausibility()
JOINT_MARGIN = float(np.max(np.array([j.lower for j in REVOLUTE_JOINTS]) - _BOUNDS.q_low))  # rad
MAX_JOINT_SPEED = _BOUNDS.joint_speed_max  # rad/s
MAX_TAXEL_FORCE = _BOUNDS.taxel_force_max  # N, per axis
JOINT_LOWER = np.array([j.lower for j in REVOLUTE_JOINTS])
JOINT_UPPER = np.array([j.upper for j in REVOLUTE_JOINTS])
TolerantStatus = tolerant(lcmt_allegro_status)
TolerantCommand = tolerant(lcmt_allegro_command)
TolerantSkinFrame = tolerant(lcmt_skin_frame)
AllegroStatus = fast_copy(lcmt_allegro_status)  # what the encoders make (cheap to copy)
AllegroCommand = fast_copy(lcmt_allegro_command)


LCM_PROVIDERS = ("udpm", "mpudpm", "memq", "file", "tcpq")


class LcmUrlError(ConfigError):
    """An LCM URL that does not open (no such provider, a bad address): a configuration error
    (the command line exits 2 with one line)."""

    def __init__(self, url: str, message: str):
        super().__init__("hardware.lcm_url", "", f"{url!r} {message}")


def open_lcm(url: str):
    """``DrakeLcm(url)``, once the URL is known to open. DrakeLcm takes a URL it cannot open
    without an exception (it prints to stderr and then sends nothing), so a dead link would look
    like a quiet hand; this raises :class:`LcmUrlError` instead. The check opens the URL once
    with the ``lcm`` Python module where it is installed (its C library's message silenced),
    else checks the provider name."""
    from pydrake.lcm import DrakeLcm

    url = str(url)
    provider = url.split("://", 1)[0] if "://" in url else ""
    if provider not in LCM_PROVIDERS:
        raise LcmUrlError(url, "does not open: the provider must be one of "
                               f"{', '.join(p + '://' for p in LCM_PROVIDERS)}")
    try:
        import lcm as lcm_module
    except ImportError:
        lcm_module = None
    if lcm_module is not None:
        import os
        import sys
        sys.stderr.flush()
        saved = os.dup(2)
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 2)
                try:
                    probe = lcm_module.LCM(url)
                except (RuntimeError, OSError, IOError) as error:
                    probe = error
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if isinstance(probe, Exception):
            raise LcmUrlError(url, "does not open (check the address and port)")
        del probe
    return DrakeLcm(url)


def _utime(context) -> int:
    return int(round(context.get_time() * 1e6))


def _ok(msg) -> bool:
    return getattr(msg, "decode_error", None) is None


def plausible_angles(q, lower, upper, margin: float = JOINT_MARGIN) -> bool:
    """Finite, and within ``[lower - margin, upper + margin]`` (arrays in one joint order)."""
    q = np.asarray(q, dtype=float)
    return bool(np.isfinite(q).all() and np.all(q >= lower - margin) and np.all(q <= upper + margin))


def plausible_speeds(v, limit: float = MAX_JOINT_SPEED) -> bool:
    v = np.asarray(v, dtype=float)
    return bool(np.isfinite(v).all() and np.all(np.abs(v) <= limit))


def plausible_forces(values, limit: float = MAX_TAXEL_FORCE) -> bool:
    f = np.asarray(values, dtype=float)
    return bool(np.isfinite(f).all() and np.all(np.abs(f) <= limit))


class AllegroStatusDecoder(LeafSystem):
    """``lcmt_allegro_status`` -> ``state`` (32: q then v), ``position_commanded_measured``
    (16, what the driver reports it is tracking) and ``stamp``. Before the first valid
    message, q = ``q_default`` and v = 0. ``lower``/``upper`` (project order; default the
    hand's figures) bound the plausible angles (module docstring)."""

    def __init__(self, order: JointOrder, q_default, lower=None, upper=None):
        super().__init__()
        self._order = order
        self._q0 = np.asarray(q_default, dtype=float).copy()
        # bounds in the driver's order, as the message holds them
        self._lower = order.to_driver(JOINT_LOWER if lower is None else np.asarray(lower, float))
        self._upper = order.to_driver(JOINT_UPPER if upper is None else np.asarray(upper, float))
        self._msg = self.DeclareAbstractInputPort("lcmt_allegro_status",
                                                  AbstractValue.Make(TolerantStatus()))
        self.DeclareVectorOutputPort("state", 2 * NUM_JOINTS, self._state)
        self.DeclareVectorOutputPort("position_commanded_measured", NUM_JOINTS, self._commanded)
        self.DeclareVectorOutputPort("stamp", STAMP_SIZE, self._stamp)

    def _valid(self, msg) -> bool:
        return (_ok(msg) and msg.num_joints == NUM_JOINTS
                and len(msg.joint_position_measured) == NUM_JOINTS
                and len(msg.joint_velocity_estimated) == NUM_JOINTS
                and len(msg.joint_position_commanded) == NUM_JOINTS
                and plausible_angles(msg.joint_position_measured, self._lower, self._upper)
                and plausible_speeds(msg.joint_velocity_estimated)
                and plausible_angles(msg.joint_position_commanded, self._lower, self._upper))

    def _state(self, context, output):
        msg = self._msg.Eval(context)
        if self._valid(msg):
            q = self._order.to_project(msg.joint_position_measured)
            v = self._order.to_project(msg.joint_velocity_estimated)
        else:
            q, v = self._q0, np.zeros(NUM_JOINTS)
        output.SetFromVector(np.concatenate([q, v]))

    def _commanded(self, context, output):
        msg = self._msg.Eval(context)
        ok = self._valid(msg)
        output.SetFromVector(self._order.to_project(msg.joint_position_commanded) if ok else self._q0)

    def _stamp(self, context, output):
        msg = self._msg.Eval(context)
        received = msg.utime != 0 or not _ok(msg) or msg.num_joints != 0
        output.SetFromVector([float(received), msg.utime * 1e-6, float(self._valid(msg))])


class AllegroStatusEncoder(LeafSystem):
    """``state`` (32) and ``position_commanded`` (16), project order -> ``lcmt_allegro_status``
    in driver order, stamped with the context time. Torques are reported as zeros."""

    def __init__(self, order: JointOrder):
        super().__init__()
        self._order = order
        self._state = self.DeclareVectorInputPort("state", 2 * NUM_JOINTS)
        self._cmd = self.DeclareVectorInputPort("position_commanded", NUM_JOINTS)
        self.DeclareAbstractOutputPort("lcmt_allegro_status",
                                       lambda: AbstractValue.Make(AllegroStatus()), self._calc)

    def _calc(self, context, output):
        x = self._state.Eval(context)
        msg = AllegroStatus()
        msg.utime = _utime(context)
        msg.num_joints = NUM_JOINTS
        msg.joint_position_measured = self._order.to_driver(x[:NUM_JOINTS]).tolist()
        msg.joint_velocity_estimated = self._order.to_driver(x[NUM_JOINTS:]).tolist()
        msg.joint_position_commanded = self._order.to_driver(self._cmd.Eval(context)).tolist()
        msg.joint_torque_commanded = [0.0] * NUM_JOINTS
        output.set_value(msg)


class AllegroCommandEncoder(LeafSystem):
    """``position_command`` (16, project order) -> ``lcmt_allegro_command`` (driver order, no
    torques), stamped with the context time."""

    def __init__(self, order: JointOrder):
        super().__init__()
        self._order = order
        self._cmd = self.DeclareVectorInputPort("position_command", NUM_JOINTS)
        self.DeclareAbstractOutputPort("lcmt_allegro_command",
                                       lambda: AbstractValue.Make(AllegroCommand()), self._calc)

    def _calc(self, context, output):
        msg = AllegroCommand()
        msg.utime = _utime(context)
        msg.num_joints = NUM_JOINTS
        msg.joint_position = self._order.to_driver(self._cmd.Eval(context)).tolist()
        msg.num_torques = 0
        msg.joint_torque = []
        output.set_value(msg)


class AllegroCommandDecoder(LeafSystem):
    """``lcmt_allegro_command`` (driver order) -> ``position_command`` (16, project order).
    NaN until a valid command arrives (the sim station holds its last target on NaN), and for
    a malformed one; ``stamp`` as the other decoders."""

    def __init__(self, order: JointOrder):
        super().__init__()
        self._order = order
        self._msg = self.DeclareAbstractInputPort("lcmt_allegro_command",
                                                  AbstractValue.Make(TolerantCommand()))
        self.DeclareVectorOutputPort("position_command", NUM_JOINTS, self._calc)
        self.DeclareVectorOutputPort("stamp", STAMP_SIZE, self._stamp)

    def _valid(self, msg) -> bool:
        return _ok(msg) and msg.num_joints == NUM_JOINTS and len(msg.joint_position) == NUM_JOINTS

    def _calc(self, context, output):
        msg = self._msg.Eval(context)
        ok = self._valid(msg)
        output.SetFromVector(self._order.to_project(msg.joint_position) if ok
                             else np.full(NUM_JOINTS, np.nan))

    def _stamp(self, context, output):
        msg = self._msg.Eval(context)
        received = msg.utime != 0 or not _ok(msg) or msg.num_joints != 0
        output.SetFromVector([float(received), msg.utime * 1e-6, float(self._valid(msg))])


class SkinFrameDecoder(LeafSystem):
    """``lcmt_skin_frame`` -> ``tactile`` (3N) and ``stamp``. A frame whose layout fingerprint
    or taxel count differs from the expected layout, that holds a non-finite or implausible
    force (over :data:`MAX_TAXEL_FORCE`), or that did not decode, gives zeros and ``valid`` = 0:
    never a mis-shaped, mis-ordered, NaN or impossible vector."""

    def __init__(self, num_taxels: int, fingerprint: str):
        super().__init__()
        self._n, self._fingerprint = int(num_taxels), str(fingerprint)
        self._msg = self.DeclareAbstractInputPort("lcmt_skin_frame",
                                                  AbstractValue.Make(TolerantSkinFrame()))
        self.DeclareVectorOutputPort("tactile", 3 * self._n, self._calc)
        self.DeclareVectorOutputPort("stamp", STAMP_SIZE, self._stamp)

    def _valid(self, msg) -> bool:
        return (_ok(msg) and msg.layout_fingerprint == self._fingerprint
                and msg.num_taxels == self._n and np.size(msg.force) == 3 * self._n
                and plausible_forces(msg.values()))

    def _calc(self, context, output):
        msg = self._msg.Eval(context)
        output.SetFromVector(msg.values() if self._valid(msg) else np.zeros(3 * self._n))

    def _stamp(self, context, output):
        msg = self._msg.Eval(context)
        received = msg.utime != 0 or not _ok(msg) or msg.num_taxels != 0
        output.SetFromVector([float(received), msg.utime * 1e-6, float(self._valid(msg))])


class SkinFrameEncoder(LeafSystem):
    """``tactile`` (3N) -> ``lcmt_skin_frame``, sampled every ``period`` into abstract state
    (a sensor frame). Input ``freeze`` (1) > 0.5 keeps the previous frame, utime included
    (a hung sensor); ``corrupt_fingerprint`` (1) > 0.5 sends ``bad_fingerprint`` instead."""

    def __init__(self, layout_name: str, fingerprint: str, num_taxels: int, period: float,
                 bad_fingerprint: str = "0000000000000000"):
        super().__init__()
        self._name, self._fingerprint, self._bad = layout_name, fingerprint, bad_fingerprint
        self._n = int(num_taxels)
        self._tactile = self.DeclareVectorInputPort("tactile", 3 * self._n)
        self._freeze = self.DeclareVectorInputPort("freeze", 1)
        self._corrupt = self.DeclareVectorInputPort("corrupt_fingerprint", 1)
        self._frame = self.DeclareAbstractState(AbstractValue.Make(lcmt_skin_frame()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._sample)
        self.DeclareStateOutputPort("lcmt_skin_frame", self._frame)

    def _sample(self, context, state):
        if self._freeze.Eval(context)[0] > 0.5 and context.get_abstract_state(0).get_value().utime:
            return
        corrupt = self._corrupt.Eval(context)[0] > 0.5
        frame = make_skin_frame(_utime(context), self._name,
                                self._bad if corrupt else self._fingerprint,
                                self._tactile.Eval(context))
        state.get_mutable_abstract_state(self._frame).set_value(frame)


PACING_LEAD = 1e-4  # s


def declare_pacing_event(system: LeafSystem, period: float, offset: float,
                         lead: float = PACING_LEAD) -> None:
    """A no-op periodic update ``lead`` before each ``k*period + offset``.

    Drake's real-time pacing waits for the wall clock at the *start* of a step; a publish
    event at time t runs at the *end* of the step that reaches t, i.e. right after the
    previous step's updates, up to a whole gap early (measured: 5.8 ms early with an update
    4 ms before). An update event just before t starts a step there, so the publish at t
    happens about ``lead`` early, whatever else the diagram does."""

    start = offset - lead if offset >= lead else offset + period - lead
    system.DeclarePeriodicUnrestrictedUpdateEvent(period, start, lambda c, s: EventStatus.DidNothing())


class GatedLcmPublisher(LeafSystem):
    """Publishes its ``message`` input (an lcm-gen style object) on ``channel`` every
    ``period`` (at times k*period + offset) while input ``enable`` (1) is > 0.5.

    Drake's ``LcmPublisherSystem`` publishes at every period unconditionally; a watchdog has
    to be able to *not* send. Publishing is a periodic publish event, so it has no effect on
    the diagram's state; with ``pace`` a pacing event (:func:`declare_pacing_event`) keeps it
    on the wall clock in real time. Keeps a count of messages sent (``num_published``)."""

    def __init__(self, channel: str, lcm, period: float, offset: float = 0.0,
                 message_type=lcmt_skin_frame, pace: bool = True):
        super().__init__()
        self._channel, self._lcm = channel, lcm
        self._msg = self.DeclareAbstractInputPort("message", AbstractValue.Make(message_type()))
        self._enable = self.DeclareVectorInputPort("enable", 1)
        self.DeclarePeriodicPublishEvent(period, offset, self._publish)
        if pace:
            declare_pacing_event(self, period, offset)
        self.num_published = 0
        self.publish_wall_times = None  # set to a list to record time.perf_counter() per send

    def _publish(self, context):
        if self._enable.Eval(context)[0] <= 0.5:
            return
        msg = self._msg.Eval(context)
        self._lcm.Publish(self._channel, msg.encode(), context.get_time())
        self.num_published += 1
        if self.publish_wall_times is not None:
            self.publish_wall_times.append(time.perf_counter())
