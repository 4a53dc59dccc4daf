"""The local backend survives a dead worker as the Ray backend does (the task runs again, its
result taken once), and Ctrl-C / SIGTERM end an episode-running command cleanly: no traceback,
no worker left, exit 130 / 143, finished trials kept, and the same command resumes."""

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from hybrid_ctrl.parallel import Backend, parallel_map

EVALUATE = [sys.executable, "-m", "hybrid_ctrl.cli", "evaluate", "--objects", "sponge", "--no-progress"]


def kill_once(marker: str) -> None:
    """SIGKILL this process the first time ``marker`` is claimed (O_EXCL: once across reruns)."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os.kill(os.getpid(), signal.SIGKILL)


def square_dying_once(task):
    folder, x = task
    if x == 2:
        kill_once(os.path.join(folder, "killed"))
    time.sleep(0.05)
    return x * x


def square_always_dying(task):
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_killed_local_worker_is_rerun_and_every_task_counts_once(tmp_path):
    tasks = [(str(tmp_path), x) for x in range(6)]
    assert parallel_map(square_dying_once, tasks, Backend("local", workers=2)) == [x * x for x in range(6)]
    assert (tmp_path / "killed").exists()  # task 2's first attempt did die


def test_a_task_whose_worker_always_dies_fails_after_max_retries():
    with pytest.raises(RuntimeError, match=r"a worker died running it 2 time\(s\) \(max_retries = 1\)"):
        parallel_map(square_always_dying, [0, 1], Backend("local", workers=2, max_retries=1))


def _workers(parent: psutil.Process) -> list:
    out = []
    for child in parent.children(recursive=True):
        try:
            if "spawn_main" in " ".join(child.cmdline()):
                out.append(child)
        except psutil.NoSuchProcess:
            pass
    return out


def _wait_for_workers(proc: subprocess.Popen, count: int, timeout: float = 60.0) -> list:
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        workers = _workers(parent)
        if len(workers) >= count:
            return workers
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    raise AssertionError(f"no {count} workers within {timeout} s")


def test_evaluate_on_two_local_workers_reruns_the_episode_of_a_killed_worker(tmp_path):
    report = tmp_path / "r.json"
    proc = subprocess.Popen(EVALUATE + ["--trials", "2", "--workers", "2", "--duration", "1.0", "--json",
                                        str(report)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    workers = _wait_for_workers(proc, 2)
    time.sleep(1.0)
    workers[0].send_signal(signal.SIGKILL)
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err
    results = json.loads(report.read_text())["results"]
    assert sorted(r["trial"] for r in results) == [0, 1]  # each trial once
    assert json.loads(report.read_text())["objects"]["sponge"]["trials"] == 2
    assert not (tmp_path / "r.json.partial.jsonl").exists()


def test_sigterm_to_evaluate_stops_every_worker_and_exits_143(tmp_path):
    proc = subprocess.Popen(EVALUATE + ["--trials", "2", "--workers", "2", "--duration", "20", "--json",
                                        str(tmp_path / "r.json")], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    workers = _wait_for_workers(proc, 2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "interrupted" in err
    gone, alive = psutil.wait_procs(workers, timeout=5)
    assert not alive, [w.pid for w in alive]  # no orphan worker burning a core
    assert not (tmp_path / "r.json").exists()


def test_ctrl_c_keeps_finished_trials_and_the_same_command_resumes(tmp_path):
    report, partial = tmp_path / "r.json", tmp_path / "r.json.partial.jsonl"
    command = EVALUATE + ["--trials", "6", "--duration", "0.6", "--json", str(report)]  # 6: a loaded machine
    proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (partial.is_file() and partial.read_text().count("\n") >= 1):
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "run the same command again to resume" in err
    kept = [json.loads(line) for line in partial.read_text().splitlines()]
    assert 1 <= len(kept) < 6 and not report.exists()
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    results = json.loads(report.read_text())["results"]
    assert [r["trial"] for r in results] == list(range(6))
    for entry in kept:  # the finished trials are taken as they were (the wall-clock field too), not rerun
        row = entry["row"]
        assert results[row["trial"]]["real_time_factor"] == row["real_time_factor"]
    assert not partial.exists()
