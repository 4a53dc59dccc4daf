"""Fuzz: 10,000 proposals (random, huge, NaN, inf) on random states, skins and labels through the
whole tick (labels -> limits, force model, QP). Every command must be finite, within the joint
and rate limits, and keep the predicted forces within the limits (or, where a force is already
over its limit, not above it): zero violations."""

import numpy as np
import pytest

from safety_qp.filter import SafetyCore
from safety_qp.limits import ALL_KEYS, CLASS_KEYS

N = 10_000
EPS = 1e-9


def _labels(rng):
    kind = rng.random()
    if kind < 0.8:
        key = CLASS_KEYS[rng.integers(8)].split("-")
        names = ("light", "heavy"), ("hard", "soft"), ("non_slippery", "slippery")
        return np.array([float(key[p] == n) for p in range(3) for n in names[p]])
    if kind < 0.9:
        return np.zeros(6)  # unknown: default row
    return np.array([1.0, 1.0, 0.0, 1.0, 1.0, 0.0])  # invalid: default row, class -1


def _proposal(rng, lower, upper, last):
    kind = rng.integers(6)
    if kind == 0:
        return last + rng.normal(0.0, 0.05, 16)
    if kind == 1:
        return rng.uniform(lower - 1.0, upper + 1.0)
    if kind == 2:
        return rng.choice([-1e6, 1e6], 16) * rng.random(16)
    if kind >= 4:
        return last + rng.normal(0.0, 0.3, 16)
    p = rng.uniform(lower, upper)
    bad = rng.random(16) < 0.3
    p[bad] = rng.choice([np.nan, np.inf, -np.inf, 1e6, -1e6], bad.sum())
    return p


def _skin(rng, layout, fingers_of_taxel):
    tactile = np.zeros(3 * layout.num_taxels)
    kind = rng.random()
    if kind < 0.15:
        return tactile  # no contact
    for finger in ("index", "middle", "ring", "thumb", "palm"):
        if rng.random() < 0.5:
            idx = np.flatnonzero(fingers_of_taxel == finger)
            chosen = rng.choice(idx, rng.integers(1, 8), replace=False)
            tactile[3 * chosen + 2] = rng.uniform(0.0, 1.5, chosen.size)
            tactile[3 * chosen] = rng.normal(0.0, 0.2, chosen.size)  # shear: ignored
    if kind > 0.97:
        tactile[3 * rng.integers(layout.num_taxels) + 2] = 1e6  # absurd reading
    if 0.95 < kind <= 0.97:
        tactile[rng.integers(tactile.size)] = np.nan
    return tactile


@pytest.mark.parametrize("horizon, count", [(1, N), (10, N // 10)])
def test_fuzz_commands_are_finite_in_limits_and_force_safe(layout, limits, kinematics, horizon, count):
    core = SafetyCore(layout, limits, horizon=horizon, kinematics=kinematics)
    lower, upper = core.lower, core.upper
    rate = core.qp.settings.rate_limit
    rng = np.random.default_rng(12345)
    fingers_of_taxel = np.asarray(layout.fingers)
    last = rng.uniform(lower, upper)
    q = last.copy()
    counts = {"fallback": 0, "clamped": 0, "relaxed": 0, "nonfinite_in": 0}
    violations = []
    for tick in range(count):
        if rng.random() < 0.1:
            q = rng.uniform(lower - 0.05, upper + 0.05)  # measured angles may exceed limits a bit
        else:
            q = np.clip(last + rng.normal(0.0, 0.01, 16), lower - 0.05, upper + 0.05)
        state = np.concatenate([q, rng.normal(0.0, 0.1, 16)])
        if rng.random() < 0.01:
            state[rng.integers(32)] = np.nan
        tactile = _skin(rng, layout, fingers_of_taxel)
        labels = _labels(rng)
        proposal = _proposal(rng, lower, upper, last)
        result = core.step(proposal, state, tactile, labels, last)
        cmd = result.command
        finite_in = (np.isfinite(proposal).all() and np.isfinite(state[:16]).all()
                     and np.isfinite(tactile).all())
        counts["nonfinite_in"] += not finite_in
        bad = []
        if not np.all(np.isfinite(cmd)):
            bad.append("non-finite command")
        elif np.any(cmd < lower) or np.any(cmd > upper):
            bad.append("joint limit")
        elif np.any(np.abs(cmd - last) > rate + EPS):
            bad.append(f"rate {np.max(np.abs(cmd - last)):.4g}")
        if not finite_in and not result.fallback:
            bad.append("non-finite input without fallback")
        if result.fallback:
            counts["fallback"] += 1
            if not np.array_equal(cmd, last):
                bad.append("fallback did not hold the last command")
        elif result.forces is not None:
            lin = result.forces
            row = limits.row(ALL_KEYS[result.class_index] if result.class_index >= 0 else "default")
            with np.errstate(divide="ignore"):
                finger_limit = np.minimum(row.finger_max,
                                          np.where(lin.in_contact, limits.taxel_max / lin.share, np.inf))
            predicted = lin.predict(cmd, last)  # independent of the QP's own bookkeeping
            now = lin.force
            for i in range(4):
                allowed = finger_limit[i] if now[i] <= finger_limit[i] else now[i]
                if predicted[i] > allowed + EPS:
                    bad.append(f"finger {i}: {predicted[i]:.6g} N > {allowed:.6g} N")
            total, total_now = predicted.sum() + lin.palm, now.sum() + lin.palm
            allowed = row.total_max if total_now <= row.total_max else total_now
            if total > allowed + EPS:
                bad.append(f"total {total:.6g} N > {allowed:.6g} N")
            counts["clamped"] += result.clamped
            counts["relaxed"] += result.qp.relaxed
        if bad:
            violations.append((tick, bad))
        last = cmd
    assert not violations, violations[:10]
    # the fuzz exercised every path
    assert counts["nonfinite_in"] > count // 20 and counts["clamped"] > count // 100
    assert counts["relaxed"] > count // 1000
    assert counts["fallback"] >= counts["nonfinite_in"]
    print(counts)
