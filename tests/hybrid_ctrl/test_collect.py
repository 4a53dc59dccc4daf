"""Collection: real short episodes, attempts, crash safety, resume, workers."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_ctrl.demos import collect as collect_module
from hybrid_ctrl.cli import main
from hybrid_ctrl.demos.collect import DRAW_STRIDE, CollectConfig, collect
from learned_prior import demos
from learned_prior.demos import load_demos, open_demos

SHORT = dict(objects="sponge", duration=1.0, max_attempts=1, keep_failed=True, progress=False)


class CountingEpisode:
    """The real run_episode, counting calls (in-process runs only)."""

    def __init__(self):
        from hybrid_ctrl.episode import run_episode

        self.run, self.calls = run_episode, []

    def __call__(self, scenario, out_dir=None, trial=0, **kw):
        self.calls.append((scenario.station.object, trial))
        return self.run(scenario, out_dir, trial=trial, **kw)


def fake_episode(scenario, out_dir=None, trial=0, record=True, **kw):
    """A stand-in for run_episode: succeeds on the third attempt of each slot."""
    T, n = 20, 384
    t = np.arange(T) * 0.01
    q = np.outer(np.linspace(0, 1, T), np.ones(16)) + trial * 1e-6  # distinct per draw, inside the joint limits
    return {"success": trial >= 2 * DRAW_STRIDE, "labels": [1.0, 0, 0, 1, 1, 0], "label_class": "light-soft-non_slippery",
            "palm_distance": 0.01, "orientation_error_deg": 1.0, "peak_total_normal_force": 2.0,
            "compression_peak_mm": None, "lift": 0.02, "wall_time": 0.0,
            "trajectory": {"time": t, "q_measured": q, "q_commanded": q, "tactile": np.zeros((T, 3 * n)),
                           "object_pose": np.tile([1.0, 0, 0, 0, 0, 0, 0], (T, 1)), "finger_force": np.zeros((T, 5))}}


def test_a_slot_is_retried_on_new_pose_draws_and_failures_are_not_stored(tmp_path):
    out = tmp_path / "demos.h5"
    calls = []

    def episode(scenario, out_dir=None, trial=0, **kw):
        calls.append(trial)
        return fake_episode(scenario, out_dir, trial, **kw)

    result = collect(CollectConfig(out, objects="sponge,purse", trials=2, max_attempts=3, progress=False), episode)
    assert calls == [0, 1000, 2000, 1, 1001, 2001] * 2
    d = load_demos(out)
    assert d.ids == ["purse/0000", "purse/0001", "sponge/0000", "sponge/0001"]
    assert d["sponge/0001"].attrs["attempt"] == 2 and d["sponge/0001"].attrs["draw"] == 2001
    assert np.isnan(d["sponge/0001"].attrs["compression_peak_mm"])
    calls.clear()
    failed = collect(CollectConfig(tmp_path / "f.h5", objects="sponge", trials=1, max_attempts=2, progress=False),
                     episode)
    assert calls == [0, 1000] and failed.failed == ["sponge/0000"] and failed.collected == []
    assert open_demos(tmp_path / "f.h5").ids == []


def test_short_real_collection_records_every_channel_and_metadata(tmp_path, capsys):
    out = tmp_path / "demos.h5"
    code = main(["collect", "--objects", "sponge", "--trials", "2", "--duration", "1.5", "--out", str(out),
                 "--max-attempts-per-trial", "1", "--keep-failed", "--no-progress", "--seed", "4"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "2 new trial(s) from 2 episode(s)" in printed and "2 trials x 330 steps" in printed
    d = load_demos(out)
    trial = d["sponge/0001"]
    assert trial.time.shape == (151,) and trial.time[1] == pytest.approx(0.01)
    assert trial.tactile.shape == (151, 384, 3) and trial.q_commanded.shape == (151, 16)
    assert trial.labels.tolist() == [1.0, 0, 0, 1, 1, 0]
    a = trial.attrs
    assert (a["object"], a["label_class"], a["trial"], a["attempt"], a["seed"]) == (
        "sponge", "light-soft-non_slippery", 1, 0, 4)
    assert a["success"] is False and a["source"] == "sim:expert" and a["target_ahead"] is True and '"duration": 1.5' in a["scenario"]
    from hybrid_ctrl import __version__
    from plant.skin_layout import load_layout

    assert d.header.attrs["version"] == __version__
    assert d.header.layout_fingerprint == load_layout("paper-384").fingerprint
    assert "taxels:" in d.header.layout_yaml
    assert not (tmp_path / "demos.h5.parts").exists()
    # a different seed may not be mixed into the same file
    assert main(["collect", "--objects", "sponge", "--trials", "3", "--duration", "1.5", "--out", str(out),
                 "--seed", "5", "--no-progress"]) == 2
    assert "another scenario or seed" in capsys.readouterr().err


def test_exception_between_writes_leaves_a_valid_file_and_resume_skips_finished_trials(tmp_path, monkeypatch):
    out = tmp_path / "demos.h5"
    real, written = demos._write_trial, []

    def crash_in_second_trial(f, trial, num_taxels, path):
        written.append(trial.id)
        if len(written) == 2:
            f.create_group(f"trials/{trial.id}").create_dataset("time", data=trial.time)
            raise RuntimeError("disk full (simulated)")
        real(f, trial, num_taxels, path)

    monkeypatch.setattr(demos, "_write_trial", crash_in_second_trial)
    first = CountingEpisode()
    with pytest.raises(RuntimeError, match="simulated"):
        collect(CollectConfig(out, trials=3, **SHORT), first)
    assert len(first.calls) == 2
    assert load_demos(out).ids == ["sponge/0000"]  # the finished trial, merged on the way out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]  # no temp file or shard left
    before = load_demos(out)["sponge/0000"].q_measured
    monkeypatch.setattr(demos, "_write_trial", real)
    second = CountingEpisode()
    result = collect(CollectConfig(out, trials=3, **SHORT), second)
    assert second.calls == [("sponge", 1), ("sponge", 2)]
    assert result.done_before == ["sponge/0000"] and result.collected == ["sponge/0001", "sponge/0002"]
    d = load_demos(out)
    assert d.ids == ["sponge/0000", "sponge/0001", "sponge/0002"]
    np.testing.assert_array_equal(d["sponge/0000"].q_measured, before)


def test_killed_collection_never_leaves_a_corrupt_file_and_resumes(tmp_path):
    """SIGKILL the collecting process once the first trial is done (at a random moment
    of the second): every file left is valid and the rerun does only the missing trials."""
    out = tmp_path / "demos.h5"
    parts = tmp_path / "demos.h5.parts"
    args = [sys.executable, "-m", "hybrid_ctrl.cli", "collect", "--objects", "sponge", "--trials", "3",
            "--duration", "1.0", "--max-attempts-per-trial", "1", "--keep-failed", "--no-progress", "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ})
    deadline = time.monotonic() + 60
    while not list(parts.glob("*.h5")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() or open_demos(out) is not None
    shards = sorted(parts.glob("*.h5"))
    assert shards, "the process was killed before the first trial finished"
    done = [open_demos(s).ids[0] for s in shards]  # each shard opens: complete and valid
    episode = CountingEpisode()
    result = collect(CollectConfig(out, trials=3, **SHORT), episode)
    assert result.done_before == done
    assert [f"sponge/{k:04d}" for _, k in episode.calls] == sorted(set(
        ["sponge/0000", "sponge/0001", "sponge/0002"]) - set(done))
    assert load_demos(out).ids == ["sponge/0000", "sponge/0001", "sponge/0002"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demos.h5"]


def test_spawned_workers_reproduce_the_in_process_run(tmp_path):
    serial = collect(CollectConfig(tmp_path / "a.h5", objects="sponge,purse", trials=1, **{
        k: v for k, v in SHORT.items() if k != "objects"}))
    parallel = collect(CollectConfig(tmp_path / "b.h5", objects="sponge,purse", trials=1, workers=2, **{
        k: v for k, v in SHORT.items() if k != "objects"}))
    assert sorted(serial.collected) == sorted(parallel.collected) == ["purse/0000", "sponge/0000"]
    a, b = load_demos(tmp_path / "a.h5"), load_demos(tmp_path / "b.h5")
    for tid in a.ids:
        for name in demos.ARRAYS:
            np.testing.assert_array_equal(getattr(a[tid], name), getattr(b[tid], name), err_msg=f"{tid} {name}")


def test_a_catalog_without_the_scenarios_object_collects_its_own(tmp_path):
    """sims/default.yaml names the chip cylinder; a drawn catalog has other names."""
    from plant.families import catalog_yaml, draw_catalog

    drawn = draw_catalog(1, seed=3, classes=["light-hard-non_slippery"])
    path = tmp_path / "drawn.yaml"
    path.write_text(catalog_yaml(drawn, "# drawn"))
    name = drawn.names()[0]
    result = collect(CollectConfig(tmp_path / "d.h5", catalog=str(path), **{
        **SHORT, "objects": "all", "duration": 0.3, "trials": 1}))
    assert result.collected == [f"{name}/0000"]


def test_the_label_flags_reach_the_collected_scenario(tmp_path):
    import json

    out = tmp_path / "unknown.h5"
    assert main(["collect", "--controller", "policy", "--labels", "unknown", "--unsure", "heavy,hard,slippery",
                 "--hold", "0", "--objects", "sponge", "--trials", "1", "--duration", "0.3", "--keep-failed",
                 "--max-attempts-per-trial", "1", "--no-progress", "--no-summary", "--out", str(out)]) == 0
    trial = load_demos(out)[0]
    scenario = json.loads(trial.attrs["scenario"])
    assert scenario["labels"] == "unknown" and scenario["label_estimator"]["unsure"] == ["heavy", "hard", "slippery"]
    assert scenario["label_estimator"]["hold"] == 0.0
