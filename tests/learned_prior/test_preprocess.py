"""The paper's preprocessing on synthetic trials with known answers."""
import io
from types import SimpleNamespace

import numpy as np
import pytest

from learned_prior.preprocess import (PreprocessConfig, build_split, describe_split, idle_bounds, make_samples,
                                      moving_average, preprocess_trial, resample, split_trials)

LABELS = np.array([0.0, 1, 0, 1, 1, 0])


def synthetic_trial(tid="obj/0000", T=1000, start=100, stop=700, taxels=4, amplitude=1.2, noise=0.0, seed=0):
    """Still until ``start``, a linear ramp of ``amplitude`` rad to ``stop``, still after."""
    rng = np.random.default_rng(seed)
    ramp = np.clip((np.arange(T) - start) / (stop - start), 0, 1)
    q = 0.2 + amplitude * ramp[:, None] * np.linspace(0.5, 1.0, 16)[None]
    q = q + rng.uniform(-noise, noise, q.shape)
    tactile = np.zeros((T, taxels, 3))
    tactile[:, :, 2] = ramp[:, None] * np.arange(1, taxels + 1)
    return SimpleNamespace(id=tid, time=np.arange(T) * 0.01, q_measured=q, q_commanded=q + 0.05,
                           tactile=tactile, labels=LABELS)


def test_idle_trimming_keeps_one_still_sample_either_side_of_the_motion():
    step = np.zeros((300, 16))
    step[100:200, 3] = np.linspace(0.1, 0.9, 100)  # moves at 100, still from 200 on
    step[200:, 3] = 1.0
    assert idle_bounds(step, 0.01) == (99, 200)
    # ramp 100..700, fastest joint 0.002 rad/sample: 0.002 (t - 100) > 0.011 first at t = 106,
    # 0.002 (700 - t) > 0.011 last at t = 694
    t = synthetic_trial()
    assert idle_bounds(t.q_measured, 0.011) == (105, 695)


def test_idle_trimming_ignores_noise_below_the_threshold():
    clean = np.zeros((400, 16))
    clean[150:250] = 1.0
    noisy = clean + np.random.default_rng(1).uniform(-0.004, 0.004, clean.shape)
    assert idle_bounds(noisy, 0.01) == idle_bounds(clean, 0.01) == (149, 250)
    with pytest.raises(ValueError, match="no joint moves"):
        idle_bounds(np.random.default_rng(2).uniform(-0.004, 0.004, (100, 16)), 0.01)


def test_smoothing_window_is_the_5_before_and_the_5_after():
    x = np.zeros(100)
    x[50] = 1.0
    y = moving_average(x)
    expected = np.zeros(100)
    expected[45:50] = expected[51:56] = 0.1
    np.testing.assert_allclose(y, expected, atol=1e-12)
    y11 = moving_average(x, include_centre=True)
    np.testing.assert_allclose(y11[45:56], 1 / 11)
    assert y11.sum() == pytest.approx(1.0)


def test_smoothing_edges_repeat_the_end_samples():
    ramp = np.arange(20.0)
    y = moving_average(ramp)
    np.testing.assert_allclose(y[5:15], ramp[5:15])  # symmetric window: no lag on a ramp
    assert y[0] == pytest.approx((5 * 0 + 1 + 2 + 3 + 4 + 5) / 10)
    assert y[-1] == pytest.approx((14 + 15 + 16 + 17 + 18 + 5 * 19) / 10)
    const = np.full((30, 2, 3), 4.0)
    np.testing.assert_allclose(moving_average(const), const)


def test_resampling_to_330_steps_keeps_the_ends_and_lines():
    time = np.sort(np.random.default_rng(0).uniform(0, 7, 500))
    x = np.stack([2 * time + 1, -time], 1)
    y = resample(time, x, 330)
    grid = np.linspace(time[0], time[-1], 330)
    assert y.shape == (330, 2)
    np.testing.assert_allclose(y[:, 0], 2 * grid + 1)
    np.testing.assert_allclose(y[[0, -1]], x[[0, -1]])


def test_preprocess_trial_trims_then_smooths_then_resamples():
    trial = synthetic_trial()
    p = preprocess_trial(trial)
    a, b = idle_bounds(trial.q_measured)
    assert p["kept"].tolist() == [a, b]
    assert p["joints"].shape == (330, 16) and p["tactile"].shape == (330, 4, 3)
    # the ramp is linear inside the kept span, so smoothing changes it only near the ends
    expected = resample(trial.time[a:b + 1], trial.q_measured[a:b + 1], 330)
    np.testing.assert_allclose(p["joints"][10:-10], expected[10:-10], atol=1e-9)
    np.testing.assert_allclose(p["labels"], LABELS)


def test_target_is_the_joints_10_steps_ahead_within_the_trial():
    cfg = PreprocessConfig()
    procs = [preprocess_trial(synthetic_trial(f"o/{i:04d}", seed=i, stop=600 + 20 * i), cfg) for i in range(3)]
    s = make_samples(procs, [7, 8, 9], cfg)
    assert len(s) == 3 * 320
    for i, p in enumerate(procs):
        rows = s.trial == 7 + i
        np.testing.assert_allclose(s.joints[rows], p["joints"][:320])
        np.testing.assert_allclose(s.target[rows], p["target_joints"][10:])
        np.testing.assert_allclose(s.labels[rows], np.tile(LABELS, (320, 1)))
    hold = make_samples(procs, [0, 1, 2], PreprocessConfig(target_edge="hold"))
    assert len(hold) == 3 * 330
    np.testing.assert_allclose(hold.target[320:330], np.tile(procs[0]["target_joints"][-1], (10, 1)))


def test_target_source_may_be_the_commanded_joints():
    p = preprocess_trial(synthetic_trial(), PreprocessConfig(target_source="q_commanded"))
    np.testing.assert_allclose(p["target_joints"] - p["joints"], 0.05, atol=1e-9)


def test_an_expert_labelled_trial_takes_its_targets_unshifted():
    """``target_ahead`` (the expert's label of each visited state): sample k targets the label
    of state k, every sample kept; without it the same series is shifted 10 steps."""
    cfg = PreprocessConfig(target_source="q_commanded")
    trial = synthetic_trial()
    trial.attrs = {"target_ahead": True}
    p = preprocess_trial(trial, cfg)
    s = make_samples([p], [0], cfg)
    assert len(s) == cfg.steps
    np.testing.assert_allclose(s.target, p["target_joints"])
    trial.attrs = {}
    shifted = make_samples([preprocess_trial(trial, cfg)], [0], cfg)
    np.testing.assert_allclose(shifted.target, p["target_joints"][10:])
    # its measured joints are not a label: with q_measured as the target they are looked ahead along
    trial.attrs = {"target_ahead": True}
    measured = PreprocessConfig(target_source="q_measured")
    pm = preprocess_trial(trial, measured)
    np.testing.assert_allclose(make_samples([pm], [0], measured).target, pm["target_joints"][10:])


def test_split_is_by_trial_seeded_and_disjoint():
    train, val = split_trials(80, 0.7, seed=3)
    assert (len(train), len(val)) == (56, 24)
    assert set(train).isdisjoint(val) and set(train) | set(val) == set(range(80))
    assert np.array_equal(split_trials(80, 0.7, seed=3)[0], train)
    assert not np.array_equal(split_trials(80, 0.7, seed=4)[0], train)


def test_80_trials_give_25600_samples_split_56_24_by_trial():
    trials = [synthetic_trial(f"obj{i % 8}/{i // 8:04d}", T=400, start=20 + i % 7, stop=300, taxels=2, seed=i)
              for i in range(80)]
    split = build_split(trials, PreprocessConfig(seed=1))
    out = io.StringIO()
    sizes = describe_split(split, file=out)
    assert (sizes["total"], sizes["train"], sizes["validation"]) == (25600, 17920, 7680)
    assert "25600 samples = 17920 train (56 trials) + 7680 validation (24 trials)" in out.getvalue()
    assert "26300 = 18410 + 7890" in out.getvalue()
    assert set(split.train.trial).isdisjoint(split.validation.trial)
    assert set(split.train_trials).isdisjoint(split.validation_trials)
    assert split.train.tactile.shape == (17920, 2, 3) and split.validation.target.shape == (7680, 16)
    hold = build_split(trials, PreprocessConfig(seed=1, target_edge="hold"))
    assert (len(hold.train), len(hold.validation)) == (18480, 7920)


def test_a_trial_that_never_moves_is_named_in_the_error():
    still = synthetic_trial("sponge/0004", amplitude=0.0)
    with pytest.raises(ValueError, match="trial sponge/0004: no joint moves"):
        build_split([synthetic_trial(), still])
