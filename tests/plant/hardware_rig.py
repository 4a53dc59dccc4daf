"""Shared set-up of the hardware tests: a ramp command source and a logged loopback run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant.allegro_figures import REVOLUTE_JOINTS

LOWER = np.array([j.lower for j in REVOLUTE_JOINTS])
Q0 = np.clip(np.zeros(16), LOWER, None)  # where the hand starts (zeros clamped to the limits)
CURL = np.array([0, 1.6, 1.7, 1.6] * 3 + [0.3, 0, 0, 0], dtype=float)  # fingers touch the palm
RAMP = (0.1, 0.9)  # s


def ramp_source(start: float = RAMP[0], stop: float = RAMP[1], q_from=Q0, q_to=CURL):
    """A TrajectorySource: hold ``q_from`` until ``start``, linear to ``q_to`` at ``stop``."""
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    knots = np.column_stack([q_from, q_from, q_to, q_to])
    return TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, start, stop, 1e4], knots))


def ramp_value(t, start: float = RAMP[0], stop: float = RAMP[1], q_from=Q0, q_to=CURL):
    s = np.clip((np.asarray(t, float) - start) / (stop - start), 0.0, 1.0)[..., None]
    return (1 - s) * np.asarray(q_from) + s * np.asarray(q_to)


@dataclass
class Logs:
    fault: object  # hardware.fault, every 3 ms
    commanded: object  # controller's hand.position_commanded, every 3 ms
    emulator_commanded: object  # the target the emulated hand tracks, every 3 ms
    emulator_command_stamp: object  # [received, utime_s, valid] of its last command, every 3 ms
    tactile: object  # controller's hand.tactile, every 10 ms

    def at(self, log, context):
        found = log.FindLog(context)
        return found.sample_times(), found.data().T


def build_logged_loopback(config=None, emulator=None, station_config=None):
    """Controller (hardware station + ramp) and emulator over one ``DrakeLcm(config.lcm_url)``
    in one Diagram, with logs. Returns (loopback, logs)."""
    from pydrake.systems.primitives import LogVectorOutput

    from plant.hardware_emulator import build_loopback

    def add_logs(builder, h, e):
        return Logs(
            fault=LogVectorOutput(h.GetOutputPort("hardware.fault"), builder, 0.003),
            commanded=LogVectorOutput(h.GetOutputPort("hand.position_commanded"), builder, 0.003),
            emulator_commanded=LogVectorOutput(e.GetOutputPort("hand.position_commanded"), builder, 0.003),
            emulator_command_stamp=LogVectorOutput(e.GetOutputPort("emulator.command_stamp"), builder, 0.003),
            tactile=LogVectorOutput(h.GetOutputPort("hand.tactile"), builder, 0.01),
        )

    loop = build_loopback(ramp_source(), config=config, emulator=emulator,
                          station_config=station_config, extra=add_logs)
    return loop, loop.extra
