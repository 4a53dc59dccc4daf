"""Import of CSV/NPZ logs with permuted joint orders, and plot-demo."""
import csv

import numpy as np
import pytest

from hybrid_ctrl.cli import main
from learned_prior.demos import load_demos
from plant.allegro_figures import JOINT_NAMES, REVOLUTE_JOINTS
from plant.joint_order import joint_order

N = 384
T = 40


@pytest.fixture(scope="module")
def recording():
    """A log in project order: joint j swings sin(t + j) across its range, tactile a known ramp."""
    t = np.arange(T) / 100.0
    lower = np.array([j.lower for j in REVOLUTE_JOINTS])
    upper = np.array([j.upper for j in REVOLUTE_JOINTS])
    q = lower + (upper - lower) * (0.5 + 0.4 * np.sin(t[:, None] + np.arange(16)[None]))
    tactile = np.zeros((T, N, 3))
    tactile[:, :, 2] = np.outer(np.linspace(0, 1, T), np.linspace(0, 0.01, N))
    tactile[:, :, 0] = 0.001
    return t, q, tactile


def write_csv(path, header, columns):
    order = np.random.default_rng(0).permutation(len(header))  # column order must not matter
    with open(path, "w", newline="") as handle:
        w = csv.writer(handle)
        w.writerow([header[i] for i in order])
        for row in np.stack(columns, 1):
            w.writerow([repr(float(row[i])) for i in order])


def test_csv_in_drake_order_by_slot_columns(tmp_path, recording, capsys):
    t, q, tactile = recording
    perm = joint_order("drake_example").perm  # slot i holds project joint perm[i]
    header = [f"q_{i}" for i in range(16)] + [f"tactile_{j}" for j in range(3 * N)]
    columns = [q[:, perm[i]] for i in range(16)] + list(tactile.reshape(T, -1).T)
    write_csv(tmp_path / "log.csv", header, columns)
    out = tmp_path / "real.h5"
    assert main(["import-demos", str(tmp_path / "log.csv"), "--format", "csv", "--joint-order", "drake_example",
                 "--rate", "100", "--labels", "heavy,soft,non_slippery", "--object", "kitchen_paper",
                 "--layout", "paper-384", "--out", str(out)]) == 0
    assert "imported 1 trial(s): kitchen_paper/0000" in capsys.readouterr().out
    trial = load_demos(out)["kitchen_paper/0000"]
    np.testing.assert_allclose(trial.q_measured, q, atol=1e-12)
    np.testing.assert_allclose(trial.q_commanded, q, atol=1e-12)  # none recorded: measured
    np.testing.assert_allclose(trial.tactile, tactile, atol=1e-7)
    assert trial.labels.tolist() == [0.0, 1, 0, 1, 1, 0] and trial.attrs["label_class"] == "heavy-soft-non_slippery"
    assert trial.attrs["has_commanded"] is False and trial.attrs["has_object_pose"] is False
    assert trial.attrs["joint_order"] == "drake_example"
    np.testing.assert_allclose(trial.finger_force[:, 4], tactile[:, 272:, 2].sum(1), rtol=1e-5)  # palm taxels
    # a second log is appended as trial 1
    assert main(["import-demos", str(tmp_path / "log.csv"), "--format", "csv", "--joint-order", "drake_example",
                 "--rate", "100", "--object", "kitchen_paper", "--out", str(out)]) == 0  # catalog labels
    d = load_demos(out)
    assert d.ids == ["kitchen_paper/0000", "kitchen_paper/0001"]
    assert d[1].labels.tolist() == [0.0, 1, 0, 1, 1, 0]


def test_csv_named_columns_with_ros1_names_time_at_50_hz(tmp_path, recording):
    t, q, tactile = recording
    t50, q50, tac50 = t[::2], q[::2], tactile[::2]  # the same curve logged at 50 Hz
    names = joint_order("ros1").driver_names  # joint_0.0 ... in slot order = project order
    header = ["time"] + list(names) + [f"cmd_{n}" for n in JOINT_NAMES] + [f"tactile_{j}" for j in range(3 * N)]
    cmd = q50 + 0.05  # the command leads the measured angles, inside the limits
    columns = [t50] + [q50[:, i] for i in range(16)] + [cmd[:, i] for i in range(16)] + list(tac50.reshape(len(t50), -1).T)
    write_csv(tmp_path / "log50.csv", header, columns)
    out = tmp_path / "r.h5"
    assert main(["import-demos", str(tmp_path / "log50.csv"), "--format", "csv", "--joint-order", "ros1",
                 "--labels", "light,hard,slippery", "--object", "my_cup", "--out", str(out)]) == 0
    trial = load_demos(out)[0]
    assert len(trial.time) == 2 * (len(t50) - 1) + 1 and trial.time[1] == pytest.approx(0.01)
    np.testing.assert_allclose(trial.q_measured[::2], q50, atol=1e-12)
    np.testing.assert_allclose(trial.q_measured[1::2], (q50[:-1] + q50[1:]) / 2, atol=1e-12)  # linear
    np.testing.assert_allclose(trial.q_commanded[::2], cmd, atol=1e-12)
    assert trial.attrs["original_rate_hz"] == pytest.approx(50.0)


def test_npz_with_a_custom_joint_order_file(tmp_path, recording):
    t, q, tactile = recording
    names = list(np.random.default_rng(5).permutation(JOINT_NAMES))
    (tmp_path / "order.txt").write_text("\n".join(names) + "\n")
    slots = [JOINT_NAMES.index(n) for n in names]
    pose = np.tile([2.0, 0, 0, 0, 0.1, 0.0, 0.05], (T, 1))  # unnormalised quaternion
    np.savez(tmp_path / "log.npz", q=q[:, slots], q_commanded=q[:, slots] + 0.1, tactile=tactile, rate=100.0,
             object_pose=pose, labels=np.array([1.0, 0, 1, 0, 0, 1]))
    out = tmp_path / "n.h5"
    assert main(["import-demos", str(tmp_path / "log.npz"), "--format", "npz", "--joint-order",
                 str(tmp_path / "order.txt"), "--object", "my_toy", "--out", str(out)]) == 0
    trial = load_demos(out)[0]
    np.testing.assert_allclose(trial.q_measured, q, atol=1e-12)
    np.testing.assert_allclose(trial.q_commanded, q + 0.1, atol=1e-12)
    np.testing.assert_allclose(trial.object_pose[0], [1.0, 0, 0, 0, 0.1, 0.0, 0.05])
    assert trial.labels.tolist() == [1.0, 0, 1, 0, 0, 1] and trial.attrs["has_object_pose"] is True
    # joint_names inside the archive override --joint-order
    np.savez(tmp_path / "named.npz", q=q[:, slots], joint_names=np.array(names), tactile=tactile, time=t)
    assert main(["import-demos", str(tmp_path / "named.npz"), "--format", "npz", "--object", "my_toy",
                 "--labels", "light,hard,slippery", "--out", str(out)]) == 0
    np.testing.assert_allclose(load_demos(out)["my_toy/0001"].q_measured, q, atol=1e-12)


def test_import_errors_are_clear(tmp_path, recording, capsys):
    t, q, tactile = recording
    np.savez(tmp_path / "short.npz", q=q, tactile=tactile[:, :10])
    base = ["--format", "npz", "--object", "x", "--labels", "light,hard,slippery", "--out", str(tmp_path / "o.h5")]
    assert main(["import-demos", str(tmp_path / "short.npz"), "--rate", "100", *base]) == 2
    assert "expected 1152 values per sample for layout paper-384" in capsys.readouterr().err
    np.savez(tmp_path / "ok.npz", q=q, tactile=tactile)
    assert main(["import-demos", str(tmp_path / "ok.npz"), *base]) == 2
    assert "give --rate HZ" in capsys.readouterr().err
    assert main(["import-demos", str(tmp_path / "ok.npz"), "--rate", "100", *base[:-4], "--labels", "light,heavy",
                 "--out", str(tmp_path / "o.h5")]) == 2
    assert "exactly one of each pair" in capsys.readouterr().err
    (tmp_path / "bad_order.txt").write_text("joint_0, joint_0\n")
    assert main(["import-demos", str(tmp_path / "ok.npz"), "--rate", "100", "--joint-order",
                 str(tmp_path / "bad_order.txt"), *base]) == 2
    assert "once each" in capsys.readouterr().err
    assert not (tmp_path / "o.h5").exists()


def test_plot_demo_writes_a_png(tmp_path, recording, capsys):
    t, q, tactile = recording
    np.savez(tmp_path / "ok.npz", q=q, tactile=tactile, rate=100.0)
    out = tmp_path / "d.h5"
    assert main(["import-demos", str(tmp_path / "ok.npz"), "--format", "npz", "--object", "sponge",
                 "--out", str(out)]) == 0
    png = tmp_path / "plots" / "trial.png"
    assert main(["plot-demo", str(out), "--trial", "sponge/0000", "--out", str(png)]) == 0
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert main(["plot-demo", str(out), "--trial", "purse/0003", "--out", str(png)]) == 2
    assert "no trial 'purse/0003'" in capsys.readouterr().err
