"""Speed of the safety filter: QP solve time per tick at H = 1 and H = 10, printed as JSON.

Realistic ticks: a quasi-static hand that reaches its command, fingers that touch and leave an
object (contacts last ~2 s), forces that respond to the commands through the force model with a
30 % model error and sensor noise, smooth proposals 10 steps ahead with occasional jumps, and
the labels cycling through the 8 classes. Every tick runs the whole filter (force model and
one warm-started OSQP solve on a persistent problem); the numbers are

- ``qp_us``: wall time of ``SafetyQp.solve`` (bounds, update, solve, checks: what the goal is
  about), ``qp_cpu_us`` the same as thread CPU time (free of preemption on a busy machine);
- ``osqp_solve_us``: OSQP's own solve time (ADMM); ``osqp_run_us`` its whole compiled time of
  the tick's last call (update, ADMM, polish) and ``python_us`` the rest of ``qp_us``;
  ``tick_us``: the whole tick (force model included);
- ``fallback_fraction``: ticks that held the last command.

``qp_settings`` records the QP's settings (``safety_qp.qp.QpSettings``, the horizon aside) and
``load_average_end`` the load after the run (other work on the machine inflates the times).

A ``stress`` section repeats this on unstructured random instances (random gains, forces and
proposals every tick: no warm start to speak of). Run: ``python benchmarks/safety.py [--ticks N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time

import numpy as np

from plant.skin_layout import load_layout
from safety_qp.filter import SafetyCore
from safety_qp.kinematics import HandKinematics
from safety_qp.limits import CLASS_KEYS, load_limits
from safety_qp.qp import ForceBounds

PAIRS = (("light", "heavy"), ("hard", "soft"), ("non_slippery", "slippery"))


def labels_of(key: str) -> np.ndarray:
    parts = key.split("-")
    return np.array([float(parts[p] == name) for p in range(3) for name in PAIRS[p]])


def percentiles(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"p50": round(float(np.percentile(v, 50)), 1), "p99": round(float(np.percentile(v, 99)), 1),
            "max": round(float(v.max()), 1)}


class Timed:
    """Wraps ``SafetyQp.solve`` to record its wall time and, where the compiled solver is
    reachable, OSQP's whole time of the tick's last call (``info.run_time``: update, ADMM,
    polish; read after the timed region)."""

    def __init__(self, qp):
        self.qp, self.solve_inner, self.times, self.cpu, self.run = qp, qp.solve, [], [], []

    def __call__(self, *args):
        c0, t0 = time.thread_time(), time.perf_counter()
        result = self.solve_inner(*args)
        self.times.append(time.perf_counter() - t0)
        self.cpu.append(time.thread_time() - c0)
        ext = self.qp._ext
        self.run.append(ext.info.run_time if ext is not None and result.ok else np.nan)
        return result


def realistic(core: SafetyCore, layout, ticks: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    lower, upper = core.lower, core.upper
    timed = Timed(core.qp)
    core.qp.solve = timed
    pads = []
    for tip, phalanx in (("link_3_tip", "link_2"), ("link_7_tip", "link_6"), ("link_11_tip", "link_10"),
                         ("link_15_tip", "link_15")):
        tip_idx = [k for k in np.flatnonzero(layout.bodies == tip) if layout.normals[k][0] > 0.7][:6]
        pads.append(np.array(tip_idx + list(np.flatnonzero(layout.bodies == phalanx)[5:7])))
    mid, amp = (lower + upper) / 2, 0.25 * (upper - lower)
    phase, omega = rng.uniform(0, 2 * np.pi, 16), 2 * np.pi * rng.uniform(0.1, 0.4, 16)
    contact = rng.random(4) < 0.5
    force = np.zeros(4)
    weights = [rng.uniform(0.5, 1.5, len(p)) for p in pads]
    last = mid.copy()
    q = mid.copy()
    tick_times, iters, fallbacks, clamped = [], [], 0, 0
    osqp_times = []
    for k in range(ticks):
        key = CLASS_KEYS[(k // 375) % 8]
        t = k * core.qp.settings.rate_limit / 2.0  # control period from the rate (2 rad/s)
        proposal = mid + amp * np.sin(omega * (t + 0.1) + phase)  # 10 steps ahead
        proposal[[1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15]] += 0.3  # closing: fingers press
        if rng.random() < 0.01:
            proposal = rng.uniform(lower, upper)  # a jump
        flip = rng.random(4) < 1.0 / 200.0
        contact ^= flip
        force[flip & ~contact] = 0.0
        force[flip & contact] = rng.uniform(0.2, 1.0, int(np.sum(flip & contact)))
        tactile = np.zeros(3 * layout.num_taxels)
        for i in range(4):
            if contact[i] and force[i] > 0:
                tactile[3 * pads[i] + 2] = force[i] * weights[i] / weights[i].sum()
        tactile[2::3] += np.abs(rng.normal(0.0, 0.003, layout.num_taxels))  # noise under threshold
        state = np.concatenate([q, np.zeros(16)])
        t0 = time.perf_counter()
        tick = core.step(proposal, state, tactile, labels_of(key), last)
        tick_times.append(time.perf_counter() - t0)
        fallbacks += tick.fallback
        clamped += tick.clamped
        if tick.qp is not None and tick.qp.ok:
            iters.append(tick.qp.iterations)
            osqp_times.append(tick.qp.solve_time)
            lin = tick.forces
            dq = (tick.command - last).reshape(4, 4)
            response = np.einsum("ij,ij->i", lin.gain, dq) * rng.uniform(0.7, 1.3, 4)
            force = np.where(contact, np.maximum(0.0, force + response + rng.normal(0, 0.01, 4)), 0.0)
        q = np.clip(tick.command + rng.normal(0.0, 0.002, 16), lower - 0.01, upper + 0.01)
        last = tick.command
    core.qp.solve = timed.solve_inner
    us = 1e6
    return {
        "ticks": ticks,
        "qp_us": percentiles(np.array(timed.times) * us),
        "qp_cpu_us": percentiles(np.array(timed.cpu) * us),
        "osqp_solve_us": percentiles(np.array(osqp_times) * us),
        **_split(np.array(timed.times), np.array(timed.run)),
        "tick_us": percentiles(np.array(tick_times) * us),
        "iterations": percentiles(iters),
        "fallback_fraction": fallbacks / ticks,
        "clamped_fraction": clamped / ticks,
    }


def _split(times: np.ndarray, run: np.ndarray) -> dict:
    """``osqp_run_us``: OSQP's compiled time of the tick's last call; ``python_us``: the rest of
    ``qp_us`` on those ticks (an upper bound on the Python: earlier calls of a multi-stage tick
    count here too)."""
    kept = np.isfinite(run)
    if not kept.any():
        return {}
    return {"osqp_run_us": percentiles(run[kept] * 1e6), "python_us": percentiles((times - run)[kept] * 1e6)}


def stress(core: SafetyCore, ticks: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    qp = core.qp
    lower, upper = core.lower, core.upper
    q_prev = rng.uniform(lower, upper)
    times, cpu, fallbacks = [], [], 0
    for _ in range(ticks):
        contact = rng.random(4) < 0.7
        fmax = rng.uniform(1.0, 4.0, 4)
        f = ForceBounds(rng.normal(0, 20, (4, 4)) * contact[:, None], rng.uniform(0, 1.3, 4) * fmax * contact,
                        rng.uniform(0, 1), fmax, rng.uniform(3, 10), rng.choice([0.0, rng.uniform(0.5, 3.0)]))
        proposal = q_prev + rng.normal(0, 0.2, 16)
        c0, t0 = time.thread_time(), time.perf_counter()
        result = qp.solve(proposal, q_prev, f)
        times.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        fallbacks += not result.ok
        q_prev = result.command
    return {"ticks": ticks, "qp_us": percentiles(np.array(times) * 1e6), "qp_cpu_us": percentiles(np.array(cpu) * 1e6),
            "fallback_fraction": fallbacks / ticks}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    layout = load_layout("paper-384")
    limits = load_limits()
    kinematics = HandKinematics()
    report = {"benchmark": "safety_qp", "machine": f"{platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} CPUs", "load_average": [round(x, 2) for x in os.getloadavg()],
              "goal_us": {"H1_p99": 100, "H10_p99": 1000}}
    for H in (1, 10):
        core = SafetyCore(layout, limits, horizon=H, kinematics=kinematics)
        if "qp_settings" not in report:
            settings = dataclasses.asdict(core.qp.settings)
            settings.pop("horizon")
            report["qp_settings"] = json.loads(json.dumps(settings, default=lambda v: np.asarray(v).tolist()))
        report[f"H{H}"] = realistic(core, layout, args.ticks, args.seed)
        report[f"H{H}"]["stress"] = stress(core, max(500, args.ticks // 3), args.seed + 1)
    report["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    main()
