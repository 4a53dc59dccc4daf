"""The demos HDF5 format: round trip, plain-h5py readability, validation errors, atomic writes."""
import os
import shutil

import h5py
import numpy as np
import pytest

from learned_prior import demos
from learned_prior.demos import DemoFormatError, Header, Trial, load_demos, open_demos, trial_id, write_demos

N = 4


def small_header(**attrs) -> Header:
    geometry = {"positions": np.zeros((N, 3)), "normals": np.tile([1.0, 0, 0], (N, 1)),
                "fingers": np.array(["index", "index", "thumb", "palm"]),
                "segments": np.array(["DP", "MP", "DP", "palm"])}
    return Header("tiny-4", "0123456789abcdef", N, "name: tiny-4\n", geometry, attrs=attrs)


def make_trial(obj="sponge", k=0, T=50, seed=0) -> Trial:
    rng = np.random.default_rng(seed)
    pose = np.tile([1.0, 0, 0, 0, 0.1, 0, 0.03], (T, 1))
    q = rng.uniform(-0.1, 1.0, size=(2, T, 16))  # inside every joint's limits plus the plausibility margin
    return Trial(trial_id(obj, k), np.arange(T) * 0.01, q[0], q[1],
                 rng.uniform(size=(T, N, 3)), np.array([1.0, 0, 0, 1, 0, 1]), pose, rng.uniform(size=(T, 5)),
                 {"object": obj, "trial": k, "success": True, "scenario": {"duration": 0.5}})


@pytest.fixture
def small_file(tmp_path):
    path = tmp_path / "demos.h5"
    write_demos(path, small_header(seed=3), [make_trial(k=0), make_trial(k=1, seed=1), make_trial("purse", 0, 60)])
    return path


def test_format_constants_match_the_project():
    from hybrid_ctrl.episode import FINGER_FORCE_ORDER
    from plant.allegro_figures import JOINT_NAMES
    from plant.objects import LABEL_NAMES

    assert demos.JOINT_NAMES == JOINT_NAMES
    assert demos.LABEL_NAMES == LABEL_NAMES
    assert demos.FINGER_FORCE_NAMES == FINGER_FORCE_ORDER


def test_round_trip(small_file):
    d = load_demos(small_file)
    assert d.ids == ["purse/0000", "sponge/0000", "sponge/0001"]
    original = make_trial(k=1, seed=1)
    got = d["sponge/0001"]
    for name in demos.ARRAYS:
        np.testing.assert_allclose(getattr(got, name), getattr(original, name), rtol=1e-6)
    assert got.tactile.dtype == np.float32 and got.q_measured.dtype == np.float64
    assert got.attrs["success"] is True and got.attrs["trial"] == 1 and got.object == "sponge"
    assert got.attrs["scenario"] == '{"duration": 0.5}'
    assert d.header.attrs["seed"] == 3 and d.header.layout_name == "tiny-4"
    assert d.header.geometry["fingers"].tolist() == ["index", "index", "thumb", "palm"]
    assert len(d[0].time) == 60  # index access, sorted ids
    assert [t.id for t in open_demos(small_file)] == d.ids  # lazy iteration reads the same


def test_readable_with_plain_h5py(small_file):
    with h5py.File(small_file, "r") as f:
        assert f.attrs["format"] == "hybrid-ctrl-demos" and f.attrs["format_version"] == 1
        assert f.attrs["rate_hz"] == 100.0 and list(f.attrs["joint_names"])[15] == "joint_15"
        assert list(f.attrs["label_names"]) == ["light", "heavy", "hard", "soft", "non_slippery", "slippery"]
        g = f["trials/sponge/0000"]
        assert g["tactile"].shape == (50, N, 3) and g["q_commanded"].shape == (50, 16)
        assert g.attrs["complete"] and g.attrs["object"] == "sponge"
        assert f["layout/yaml"][()].decode() == "name: tiny-4\n"


def test_real_layout_is_stored_with_its_geometry(tmp_path):
    from plant.skin_layout import load_layout

    layout = load_layout("paper-384")
    header = Header.from_layout(layout)
    T = 3
    trial = Trial("a/0000", np.arange(T) * 0.01, np.zeros((T, 16)), np.zeros((T, 16)), np.zeros((T, 384, 3)),
                  np.array([1.0, 0, 1, 0, 1, 0]), np.tile([1.0, 0, 0, 0, 0, 0, 0], (T, 1)), np.zeros((T, 5)),
                  {"object": "a"})
    path = write_demos(tmp_path / "d.h5", header, [trial])
    d = open_demos(path, layout)
    assert d.header.layout_fingerprint == layout.fingerprint and d.header.num_taxels == 384
    np.testing.assert_allclose(d.header.geometry["positions"], layout.positions)
    assert d.header.layout_yaml == layout.to_yaml()
    with pytest.raises(DemoFormatError, match="fingerprint .* does not match the expected .*xela-368"):
        open_demos(path, load_layout("xela-368"))


def _edit(path, trial, fn):
    with h5py.File(path, "a") as f:
        fn(f[f"trials/{trial}"])


@pytest.mark.parametrize("edit, message", [
    (lambda g: g.__delitem__("tactile"), "missing dataset\\(s\\) tactile"),
    (lambda g: (g.__delitem__("q_measured"), g.create_dataset("q_measured", data=np.zeros((50, 15)))),
     "q_measured: expected shape \\(50, 16\\), got \\(50, 15\\)"),
])
def test_structural_problems_name_file_and_trial(small_file, edit, message):
    _edit(small_file, "sponge/0001", edit)
    with pytest.raises(DemoFormatError, match=message) as info:
        open_demos(small_file)
    assert str(small_file) in str(info.value) and "trial sponge/0001" in str(info.value)


def test_nan_is_found_on_read(small_file):
    def poison(g):
        data = g["finger_force"][()]
        data[7, 2] = np.nan
        g["finger_force"][...] = data

    _edit(small_file, "purse/0000", poison)
    open_demos(small_file)  # structure is fine
    with pytest.raises(DemoFormatError, match="trial purse/0000: finger_force: 1 non-finite .* index \\[7, 2\\]"):
        load_demos(small_file)


def test_fingerprint_mismatch(small_file):
    with pytest.raises(DemoFormatError, match="fingerprint 0123456789abcdef \\(tiny-4\\) does not match the expected ffff"):
        open_demos(small_file, "ffff")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "missing", "not-demos"])
def test_corrupt_or_foreign_files_are_clear_errors(tmp_path, small_file, damage):
    path = tmp_path / "bad.h5"
    if damage == "truncate":
        data = small_file.read_bytes()
        path.write_bytes(data[:len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(os.urandom(5000))
    elif damage == "not-demos":
        with h5py.File(path, "w") as f:
            f["x"] = 1
    with pytest.raises(DemoFormatError) as info:
        load_demos(path)
    text = str(info.value)
    assert text.startswith(str(path))
    assert {"truncate": "truncated or corrupt", "garbage": "not a readable HDF5 file", "missing": "no such file",
            "not-demos": "not a demonstration file"}[damage] in text


def test_damaged_data_is_a_clear_error_naming_the_trial(tmp_path):
    """Damage inside a data chunk: the file opens, the checksum or decompression fails."""
    path = tmp_path / "d.h5"
    big = make_trial("sponge", 0, T=3000)
    big.tactile = np.random.default_rng(0).uniform(size=(3000, N, 3))
    write_demos(path, small_header(), [big])
    with h5py.File(path, "r") as f:
        chunk = f["trials/sponge/0000/tactile"].id.get_chunk_info(0)
    data = bytearray(path.read_bytes())
    data[chunk.byte_offset + 10: chunk.byte_offset + 30] = b"\0" * 20  # inside the compressed tactile
    cut = tmp_path / "cut.h5"
    cut.write_bytes(bytes(data))
    open_demos(cut)  # the structure is intact
    with pytest.raises(DemoFormatError, match="trial sponge/0000: unreadable \\(truncated or corrupt"):
        load_demos(cut)


def test_writing_refuses_bad_trials_and_keeps_the_old_file(small_file):
    before = small_file.read_bytes()
    bad = make_trial(k=5)
    bad.q_measured[3, 3] = np.inf
    with pytest.raises(DemoFormatError, match="trial sponge/0005: q_measured: 1 non-finite"):
        write_demos(small_file, small_header(), [bad], base=[small_file])
    with pytest.raises(DemoFormatError, match="trial sponge/0000: trial id appears twice"):
        write_demos(small_file, small_header(), [make_trial(k=0)], base=[small_file])
    assert small_file.read_bytes() == before
    assert [p.name for p in small_file.parent.iterdir()] == [small_file.name]  # no temp file left


def test_a_crash_between_writes_keeps_the_old_file(small_file, monkeypatch):
    real = demos._write_trial
    calls = []

    def crash_on_second(f, trial, num_taxels, path):
        calls.append(trial.id)
        if len(calls) == 2:
            f.create_group(f"trials/{trial.id}").create_dataset("time", data=trial.time)  # half a trial
            raise KeyboardInterrupt("simulated crash")
        real(f, trial, num_taxels, path)

    monkeypatch.setattr(demos, "_write_trial", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        write_demos(small_file, small_header(), [make_trial(k=7), make_trial(k=8)], base=[small_file])
    assert load_demos(small_file).ids == ["purse/0000", "sponge/0000", "sponge/0001"]
    assert [p.name for p in small_file.parent.iterdir()] == [small_file.name]


def test_merging_demos_keeps_every_trial_and_checks_layouts(tmp_path, small_file):
    other = write_demos(tmp_path / "other.h5", small_header(), [make_trial("mango", 0)])
    merged = demos.merge_demos(tmp_path / "all.h5", small_header(), [small_file, other])
    d = load_demos(merged)
    assert d.ids == ["mango/0000", "purse/0000", "sponge/0000", "sponge/0001"]
    np.testing.assert_array_equal(d["sponge/0001"].tactile, load_demos(small_file)["sponge/0001"].tactile)
    foreign = small_header()
    foreign.layout_fingerprint = "fedcba9876543210"
    shutil.copy(other, tmp_path / "copy.h5")
    with pytest.raises(DemoFormatError, match="fingerprint 0123456789abcdef .* differs from fedcba9876543210"):
        demos.merge_demos(tmp_path / "all.h5", foreign, [tmp_path / "copy.h5"])


def test_an_incomplete_trial_is_skipped_with_a_warning_and_the_others_stay(small_file, tmp_path):
    _edit(small_file, "sponge/0001", lambda g: g.attrs.__delitem__("complete"))
    with pytest.warns(demos.IncompleteTrialWarning, match=r"demos\.h5: trial sponge/0001: incomplete .*skipped"):
        d = load_demos(small_file)
    assert d.ids == ["purse/0000", "sponge/0000"] and len(d["sponge/0000"].time) == 50
    with pytest.raises(DemoFormatError, match="no trial 'sponge/0001'"):
        d["sponge/0001"]
    with pytest.warns(demos.IncompleteTrialWarning):
        merged = write_demos(tmp_path / "again.h5", small_header(), [make_trial(k=1, seed=1)], base=[small_file])
    assert load_demos(merged).ids == ["purse/0000", "sponge/0000", "sponge/0001"]  # its slot is free again


def test_a_nested_group_from_a_slash_in_an_object_name_does_not_hide_the_good_trials(small_file):
    """What ``import-demos --object x/y`` once wrote: /trials/x/y/0000, read as a trial "x/y"."""
    with h5py.File(small_file, "a") as f:
        src = f["trials/sponge/0000"]
        f.create_group("trials/x/y")
        f.copy(src, f["trials/x/y"], name="0000")
    with pytest.warns(demos.IncompleteTrialWarning, match="trial x/y: incomplete"):
        assert load_demos(small_file).ids == ["purse/0000", "sponge/0000", "sponge/0001"]


def test_a_damaged_complete_trial_is_still_an_error(small_file):
    _edit(small_file, "sponge/0001", lambda g: g.__delitem__("labels"))
    with pytest.raises(DemoFormatError, match="trial sponge/0001: missing dataset\\(s\\) labels"):
        load_demos(small_file)


@pytest.mark.parametrize("name", ["x/y", "", "..", "../..", "a b", "-dash"])
def test_trial_ids_and_written_trials_take_only_names(tmp_path, name):
    from plant.config import ConfigError

    with pytest.raises(ConfigError, match=r"trial id: object: expected a name .*got " + repr(name).replace(".", r"\.")):
        trial_id(name, 0)
    trial = make_trial()
    trial.id = f"{name}/0000"
    with pytest.raises(DemoFormatError, match=r"trial .*expected an id OBJECT/NNNN"):
        write_demos(tmp_path / "d.h5", small_header(), [trial])
    assert not (tmp_path / "d.h5").exists()
    with pytest.raises(ValueError, match="index: expected an integer >= 0, got -1"):
        trial_id("sponge", -1)
    with pytest.raises(ConfigError, match="got None"):
        trial_id(None, 0)


def test_metadata_is_stored_as_strict_json(tmp_path):
    trial = make_trial()
    trial.attrs["scenario"] = {"duration": float("nan"), "limits": [1.0, float("inf")]}
    d = load_demos(write_demos(tmp_path / "d.h5", small_header(extra={"gap": float("nan")}), [trial]))
    assert d[0].attrs["scenario"] == '{"duration": null, "limits": [1.0, null]}'
    assert d.header.attrs["extra"] == '{"gap": null}'
