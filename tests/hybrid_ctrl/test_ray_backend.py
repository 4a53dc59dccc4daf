"""The Ray backend on a local 2-CPU Ray instance (loopback only): the same results as the
local backend, and a worker killed mid-task costs nothing (the task runs again, counted once)."""
import functools
import importlib.util
import json
import os
import signal
import sys

import numpy as np
import pytest

from hybrid_ctrl.cli import main
from hybrid_ctrl.demos.collect import CollectConfig, collect
from hybrid_ctrl.parallel import LOOPBACK, Backend, connect_ray, parallel_map
from learned_prior.demos import load_demos

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason='needs pip install -e ".[ray]"')
WALL_CLOCK = ("real_time_factor",)  # per-trial fields that measure the machine, not the episode


@pytest.fixture(scope="module")
def cluster():
    ray = connect_ray(Backend("ray", workers=2))  # a new local instance, as a command starts it
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # this test module is not importable there
    yield ray
    ray.shutdown()


def kill_once(marker: str) -> None:
    """SIGKILL this process the first time ``marker`` is claimed (O_EXCL: once across retries)."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os.kill(os.getpid(), signal.SIGKILL)


def log_run(log: str, line: str) -> None:
    with open(log, "a") as handle:
        handle.write(line + "\n")


def square_dying_once(task):
    folder, x = task
    if x == 2:
        kill_once(os.path.join(folder, "killed"))
    log_run(os.path.join(folder, "runs.log"), str(x))
    return x * x


def episode_dying_once(scenario, out_dir=None, trial=0, record=True, folder="", **kwargs):
    """A stand-in for run_episode (successful, 20 steps) whose worker dies in slot purse/1."""
    if scenario.station.object == "purse" and trial == 1:
        kill_once(os.path.join(folder, "killed"))
    log_run(os.path.join(folder, "runs.log"), f"{scenario.station.object}/{trial}")
    steps, q = 20, np.full((20, 16), 0.1 + trial)
    trajectory = {"time": np.arange(steps) * 0.01, "q_measured": q, "q_commanded": q,
                  "tactile": np.zeros((steps, 3 * 384)), "finger_force": np.zeros((steps, 5)),
                  "object_pose": np.tile([1.0, 0, 0, 0, 0, 0, 0], (steps, 1))}
    return {"success": True, "labels": [1.0, 0, 0, 1, 1, 0], "label_class": "light-soft-non_slippery",
            "palm_distance": 0.01, "orientation_error_deg": 1.0, "peak_total_normal_force": 2.0,
            "compression_peak_mm": 1.0, "lift": 0.02, "wall_time": 0.0, "trajectory": trajectory}


def test_the_local_instance_listens_on_loopback(cluster):
    assert cluster.util.get_node_ip_address() == LOOPBACK
    assert {node["NodeManagerAddress"] for node in cluster.nodes()} == {LOOPBACK}


def test_evaluate_on_ray_equals_the_local_backend(cluster, tmp_path):
    common = ["evaluate", "--objects", "sponge,purse", "--trials", "2", "--duration", "3.0", "--seed", "3",
              "--no-progress"]
    assert main([*common, "--json", str(tmp_path / "local.json")]) == 0
    assert main([*common, "--backend", "ray", "--json", str(tmp_path / "ray.json")]) == 0
    local, remote = (json.loads((tmp_path / f"{name}.json").read_text()) for name in ("local", "ray"))
    assert [(r["object"], r["trial"]) for r in remote["results"]] == [
        ("sponge", 0), ("sponge", 1), ("purse", 0), ("purse", 1)]
    for report in (local, remote):
        for row in report["results"]:
            assert row.pop("real_time_factor") > 0
    assert remote == local
    assert len({r["initial_pose"]["yaw_deg"] for r in local["results"]}) == 2  # trials 0 and 1: two pose draws
    assert all(r["peak_total_normal_force"] > 0 for r in local["results"])  # 3 s: the fingers touch


def test_a_killed_worker_is_retried_and_every_task_counts_once(cluster, tmp_path):
    tasks = [(str(tmp_path), x) for x in range(6)]
    assert parallel_map(square_dying_once, tasks, Backend("ray", workers=2)) == [x * x for x in range(6)]
    assert (tmp_path / "killed").exists()  # task 2's first attempt did die
    assert sorted((tmp_path / "runs.log").read_text().split()) == [str(x) for x in range(6)]


def test_without_retries_a_killed_worker_fails_the_run(cluster, tmp_path):
    with pytest.raises(cluster.exceptions.RayError):
        parallel_map(square_dying_once, [(str(tmp_path), 2)], Backend("ray", max_retries=0))


def test_collection_survives_a_killed_worker_with_each_trial_stored_once(cluster, tmp_path):
    out = tmp_path / "demos.h5"
    episode = functools.partial(episode_dying_once, folder=str(tmp_path))
    cfg = CollectConfig(out, objects="sponge,purse", trials=2, duration=1.0, max_attempts=1, progress=False,
                        backend=Backend("ray"))
    result = collect(cfg, episode)
    ids = ["purse/0000", "purse/0001", "sponge/0000", "sponge/0001"]
    assert (tmp_path / "killed").exists()
    assert sorted(result.collected) == ids and result.episodes == 4 and not result.failed
    assert sorted((tmp_path / "runs.log").read_text().split()) == ["purse/0", "purse/1", "sponge/0", "sponge/1"]
    demos = load_demos(out)
    assert demos.ids == ids and demos["purse/0001"].q_measured[0, 0] == pytest.approx(1.1)
    assert not (tmp_path / "demos.h5.parts").exists()
    again = collect(cfg, episode)  # resume: everything is done, nothing runs or counts again
    assert again.done_before == ids and again.collected == [] and again.episodes == 0
