"""Bad input to the learning commands (import-demos, train, plot-demo): an error naming the
file, key and value, exit 2, never a traceback, and no good trial lost."""
import csv

import h5py
import numpy as np
import pytest

from hybrid_ctrl.cli import main
from learned_prior.demos import IncompleteTrialWarning, load_demos
from plant.allegro_figures import REVOLUTE_JOINTS

N, T = 384, 60


def _log(path, seed):
    """A CSV log: 16 joints swinging inside their limits, a tactile ramp on the 384 taxels."""
    rng = np.random.default_rng(seed)
    lower = np.array([j.lower for j in REVOLUTE_JOINTS])
    upper = np.array([j.upper for j in REVOLUTE_JOINTS])
    q = lower + (upper - lower) * (0.5 + 0.3 * np.sin(np.arange(T)[:, None] / 20 + rng.uniform(0, 3, 16)))
    tactile = np.outer(np.linspace(0, 1, T), rng.uniform(0, 0.02, 3 * N))
    with open(path, "w", newline="") as handle:
        out = csv.writer(handle)
        out.writerow([f"q_{i}" for i in range(16)] + [f"tactile_{j}" for j in range(3 * N)])
        out.writerows(np.hstack([q, tactile]).tolist())
    return path


def _import(tmp_path, obj, out, seed=0):
    return main(["import-demos", str(_log(tmp_path / f"log{seed}.csv", seed)), "--format", "csv", "--rate", "100",
                 "--labels", "light,soft,slippery", "--object", obj, "--out", str(out)])


@pytest.fixture
def demos_with_a_stray_group(tmp_path):
    """Two good imported trials and the group ``--object x/y`` once left: /trials/x/y/0000."""
    out = tmp_path / "demos.h5"
    assert _import(tmp_path, "sponge", out, 0) == 0 and _import(tmp_path, "sponge", out, 1) == 0
    with h5py.File(out, "a") as f:
        f.create_group("trials/x/y")
        f.copy(f["trials/sponge/0000"], f["trials/x/y"], name="0000")
    return out


@pytest.mark.parametrize("name", ["x/y", "", "../.."])
def test_import_demos_refuses_an_object_that_is_not_a_name_and_keeps_the_file(tmp_path, capsys, name):
    out = tmp_path / "demos.h5"
    assert _import(tmp_path, "sponge", out) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert _import(tmp_path, name, out, 1) == 2
    assert "--object: expected a name of letters, digits" in capsys.readouterr().err
    assert out.read_bytes() == before


def test_a_file_with_an_incomplete_trial_still_trains_and_plots_its_good_trials(tmp_path, demos_with_a_stray_group,
                                                                                capsys):
    data = demos_with_a_stray_group
    with pytest.warns(IncompleteTrialWarning, match=r"demos\.h5: trial x/y: incomplete"):
        assert load_demos(data).ids == ["sponge/0000", "sponge/0001"]
    with pytest.warns(IncompleteTrialWarning, match="trial x/y"):
        assert main(["train", "--model", "model-iv", "--fc", "8", "--data", str(data), "--out", str(tmp_path / "run"),
                     "--epochs", "1", "--lr", "1e-3", "--batch", "400", "--no-progress", "--device", "cpu"]) == 0
    assert (tmp_path / "run" / "last.pt").is_file()
    with pytest.warns(IncompleteTrialWarning, match="trial x/y"):
        assert main(["plot-demo", str(data), "--trial", "sponge/0001", "--out", str(tmp_path / "t.png")]) == 0
    assert (tmp_path / "t.png").stat().st_size > 1000


def test_plot_demo_bad_out_and_trial_are_errors_naming_them(tmp_path, demos_with_a_stray_group, capsys):
    data = demos_with_a_stray_group
    with pytest.raises(SystemExit) as info:
        main(["plot-demo", str(data), "--out", str(tmp_path / "x.xyz")])
    assert info.value.code == 2
    assert f"argument --out: expected a file ending in .png, .pdf, .svg, got '{tmp_path / 'x.xyz'}'" in \
        capsys.readouterr().err
    with pytest.warns(IncompleteTrialWarning):
        assert main(["plot-demo", str(data), "--trial", "x/y", "--out", str(tmp_path / "t.png")]) == 2
    assert f"error: {data}: no trial 'x/y'; 2 trial(s): sponge/0000, sponge/0001" in capsys.readouterr().err
    assert main(["plot-demo", str(tmp_path / "missing.h5"), "--out", str(tmp_path / "t.png")]) == 2
    assert "missing.h5: no such file" in capsys.readouterr().err
