"""The episode summary's pull block (hybrid_ctrl.summary.pull_summary) and the trial rows that carry it."""
import numpy as np
import pytest

from hybrid_ctrl import trials
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import load_scenario, validate
from hybrid_ctrl.success import PALM_PAD_DEPTH
from hybrid_ctrl.summary import PULL_WATCH, pull_summary
from plant.object_pull import ObjectPullConfig
from plant.objects import load_catalog

HAND_HEIGHT = 0.13
PURSE = load_catalog().get("purse")  # a box 60 x 100 x 30 mm


def _poses(times, z, y=None):
    """(7, T) upright poses of the purse at heights ``z`` (and ``y``) at ``times``."""
    pose = np.zeros((7, len(times)))
    pose[0] = 1.0
    pose[4] = 0.1
    pose[5] = 0.0 if y is None else y
    pose[6] = z
    return pose


def test_the_block_measures_from_the_onset_sample_over_the_pull_and_half_a_second_after():
    pull = ObjectPullConfig(enabled=True, direction="down", magnitude=2.0, onset=1.0, duration=0.3)
    times = np.round(np.arange(0.0, 3.0, 0.01), 10)
    held_z = HAND_HEIGHT - PALM_PAD_DEPTH - PURSE.dims[2] / 2 - 0.005  # top 5 mm under the palm
    z = np.full(times.shape, held_z)
    z[(times > 1.0) & (times < 1.5)] = held_z - 0.004  # 4 mm down while pulled
    z[np.isclose(times, 1.3)] = held_z - 0.007  # deepest at the pull's end
    z[np.isclose(times, 1.8 + 0.01)] = held_z - 0.05  # after the watched window: not counted
    z[-1] = held_z - 0.001
    block = pull_summary(PURSE, pull, HAND_HEIGHT, times, _poses(times, z), success=True)
    assert block["direction"] == "down" and block["axis"] == [0.0, 0.0, -1.0]
    assert (block["magnitude"], block["onset"], block["duration"]) == (2.0, 1.0, 0.3)
    assert block["held_at_onset"] is True and block["onset_palm_distance"] == pytest.approx(0.005)
    assert block["max_displacement"] == pytest.approx(0.007)  # over [onset, onset + 0.3 + PULL_WATCH]
    assert PULL_WATCH == 0.5
    assert block["max_displacement_along_pull"] == pytest.approx(0.007)  # down is along the pull
    assert block["final_displacement"] == pytest.approx(0.001)
    assert block["recovered"] is True
    assert pull_summary(PURSE, pull, HAND_HEIGHT, times, _poses(times, z), success=False)["recovered"] is False
    # sideways, the same motion is across the pull: displacement, none along +y
    side = ObjectPullConfig(enabled=True, direction="sideways", magnitude=2.0, onset=1.0, duration=0.3)
    block = pull_summary(PURSE, side, HAND_HEIGHT, times, _poses(times, z), success=True)
    assert block["axis"] == [0.0, 1.0, 0.0] and block["max_displacement_along_pull"] == pytest.approx(0.0)


def test_an_object_not_held_at_the_onset_has_not_recovered_even_when_it_ends_held():
    pull = ObjectPullConfig(enabled=True, onset=1.0)
    times = np.round(np.arange(0.0, 3.0, 0.01), 10)
    on_desk = np.full(times.shape, PURSE.dims[2] / 2)
    block = pull_summary(PURSE, pull, HAND_HEIGHT, times, _poses(times, on_desk), success=True)
    assert block["held_at_onset"] is False and block["recovered"] is False
    # lifted but 3 cm under the palm (the success distance is 2 cm): not held either
    low = np.full(times.shape, HAND_HEIGHT - PALM_PAD_DEPTH - PURSE.dims[2] / 2 - 0.03)
    assert pull_summary(PURSE, pull, HAND_HEIGHT, times, _poses(times, low), True)["held_at_onset"] is False
    # a run that ended before the onset measured nothing
    early = pull_summary(PURSE, ObjectPullConfig(enabled=True, onset=5.0), HAND_HEIGHT, times, _poses(times, low), True)
    assert early["held_at_onset"] is None and early["max_displacement"] is None and early["recovered"] is None


def test_a_trial_row_carries_the_pull_block(monkeypatch):
    block = {"direction": "down", "recovered": True}
    monkeypatch.setattr(trials, "run_episode", lambda scenario, trial=0: {"pull": block, "success": True})
    assert trials.run_trial((load_scenario(), 0))["pull"] == block
    assert "pull" in trials.TRIAL_KEYS


def test_a_short_episode_with_a_pull_reports_the_pull_block():
    # The hybrid holds the purse by 1 s (docs/station.md, "Pulling the object"); 3 N down at
    # 1.5 s, three times its weight
    s = load_scenario()
    s.recording = False
    s.station.object = "purse"
    s.duration = 2.5
    s.station.pull = ObjectPullConfig(enabled=True, direction="down", magnitude=3.0, onset=1.5, duration=0.3)
    validate(s)
    summary = run_episode(s, trial=0, record=True)
    block = summary["pull"]
    assert (block["direction"], block["magnitude"], block["onset"], block["duration"]) == ("down", 3.0, 1.5, 0.3)
    assert block["held_at_onset"] is True
    assert block["recovered"] == (summary["success"] and block["held_at_onset"])
    pose = summary["trajectory"]["object_pose"].T  # (7, T) the logged pose the block was measured on
    times = summary["trajectory"]["time"]
    assert pull_summary(PURSE, s.station.pull, s.station.hand_height, times, pose, summary["success"]) == block
    assert block["max_displacement_along_pull"] > 1e-3  # the pull moved it down
    # the same episode without the pull: no block, and over the same window the object moved
    # far less (what moved it was the pull)
    s.station.pull.enabled = False
    quiet = run_episode(s, trial=0, record=True)
    assert quiet["pull"] is None
    still = pull_summary(PURSE, ObjectPullConfig(enabled=True, onset=1.5), s.station.hand_height,
                         quiet["trajectory"]["time"], quiet["trajectory"]["object_pose"].T, quiet["success"])
    assert still["max_displacement_along_pull"] < 0.3 * block["max_displacement_along_pull"]


def test_a_logged_pose_carries_a_unit_quaternion():
    from hybrid_ctrl.summary import unit_quaternions

    pose = np.array([[1.0012, 0.0, 0.0, 0.0, 0.1, 0.0, 0.02], [0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.02],
                     [0.6, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0]])
    out = unit_quaternions(pose)
    np.testing.assert_allclose(out[0], [1, 0, 0, 0, 0.1, 0, 0.02])
    np.testing.assert_allclose(out[1], pose[1])  # a zero quaternion stays as it is
    np.testing.assert_allclose(out[2], pose[2])
