"""Every YAML file the project reads: duplicate keys at any depth, numbers as numbers, size
bounds, binary and Latin-1 files, and atomic output writes (issue 25)."""
import errno
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from plant.config import MAX_ITEMS, ConfigError, parse_yaml
from plant.families import FAMILIES_PATH, load_families
from plant.jsonio import write_text_atomic
from plant.objects import CATALOG_PATH, load_catalog
from plant.skin_layout import LAYOUT_DIR, load_layout
from safety_qp.limits import LIMITS_PATH, load_limits

SIMS = Path(__file__).resolve().parents[2] / "sims"


def load_scenario(path):
    from hybrid_ctrl.scenario import load_scenario as load
    return load(path)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_second_section_at_the_top_names_the_key_and_both_lines(tmp_path):
    path = write(tmp_path, "s.yaml", "safety: {enabled: true}\nduration: 2.0\nsafety: {horizon: 3}\n")
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert str(path) in message and "safety: duplicate key" in message
    assert "line 1" in message and "line 3" in message


def test_a_duplicate_key_deep_inside_is_refused_with_its_path(tmp_path):
    path = write(tmp_path, "s.yaml", "station:\n  skin: {rate: 100.0}\n  object: sponge\n"
                                     "  skin:\n    rate: 50.0\n")
    with pytest.raises(ConfigError, match=r"station\.skin: duplicate key \(first at line 2, again at line 4\)"):
        load_scenario(path)
    with pytest.raises(ConfigError, match=r"a\[1\]\.b\.c: duplicate key"):
        parse_yaml("a:\n  - 1\n  - b: {c: 1, d: 2, c: 3}\n", "x.yaml")


def test_a_limits_row_written_twice_is_refused(tmp_path):
    text = LIMITS_PATH.read_text()
    row = "  light-soft-non_slippery:"
    start = text.index(row)
    end = text.index("\n  ", start + len(row) + 1)
    while text[end + 3] == " ":  # the row's own lines, if it spans several
        end = text.index("\n  ", end + 1)
    doubled = text[:end] + "\n  light-soft-non_slippery: {finger_max: 100.0, total_max: 100.0}" + text[end:]
    path = write(tmp_path, "limits.yaml", doubled)
    with pytest.raises(ConfigError, match=r"classes\.light-soft-non_slippery: duplicate key"):
        load_limits(path)
    assert load_limits(LIMITS_PATH).classes["light-soft-non_slippery"].total_max < 100.0


def test_a_catalog_object_twice_and_a_families_label_twice_are_refused(tmp_path):
    text = CATALOG_PATH.read_text()
    sponge = text[text.index("  sponge:"):text.index("  mayonnaise:")]
    path = write(tmp_path, "cat.yaml", text + sponge.replace("mass: 0.030", "mass: 0.5"))
    with pytest.raises(ConfigError, match=r"objects\.sponge: duplicate key"):
        load_catalog(path)
    path = write(tmp_path, "fam.yaml", FAMILIES_PATH.read_text() + "light: {mass: [1.0, 2.0]}\n")
    with pytest.raises(ConfigError, match=r"fam\.yaml: light: duplicate key"):
        load_families(path)


def test_a_layout_with_a_key_twice_in_one_taxel_is_refused(tmp_path):
    text = (LAYOUT_DIR / "paper-384.yaml").read_text()
    first = text.index("position:")
    line = text[first:text.index("\n", first)]
    path = write(tmp_path, "mine.yaml",
                 text.replace(line, line + "\n" + _indent_of(text, first) + line, 1))
    with pytest.raises(ConfigError, match=r"taxels\[0\]\.position: duplicate key"):
        load_layout(path, check_surface=False)


def _indent_of(text, index):
    start = text.rindex("\n", 0, index) + 1
    prefix = text[start:index]
    return " " * len(prefix)


def test_merge_keys_still_override_as_yaml_says():
    assert parse_yaml("base: &b {x: 1, y: 2}\nd:\n  <<: *b\n  x: 3\n")["d"] == {"x": 3, "y": 2}


def test_a_quoted_number_is_refused_in_a_scenario_as_in_limits(tmp_path):
    path = write(tmp_path, "s.yaml", 'duration: "1.5"\n')
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert str(path) in message and "duration" in message and "'1.5'" in message and "without quotes" in message
    path = write(tmp_path, "s2.yaml", "station:\n  time_step: '0.005'\n")
    with pytest.raises(ConfigError, match=r"station\.time_step: expected a number, got the string '0.005'"):
        load_scenario(path)


def test_numbers_in_exponent_form_are_numbers(tmp_path):
    assert parse_yaml("a: 1e5\nb: 1.5e4\nc: -2E-3\nd: 10\ne: '1e5'\n") == \
        {"a": 1e5, "b": 1.5e4, "c": -2e-3, "d": 10, "e": "1e5"}
    scenario = load_scenario(write(tmp_path, "s.yaml", "duration: 2e0\n"))
    assert scenario.duration == 2.0


def test_the_shipped_files_load():
    for path in sorted(SIMS.glob("*.yaml")):
        load_scenario(path)
    load_limits(LIMITS_PATH), load_catalog(CATALOG_PATH), load_families(FAMILIES_PATH)
    for name in ("paper-384", "xela-368"):
        load_layout(name, check_surface=False)


def test_an_oversized_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("duration: 1.0\nobjects: [" + "0, " * 2_000_000 + "0]\n")  # 6 MB
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"big\.yaml: \d+ bytes; a YAML file of at most 1048576 bytes"):
        load_scenario(path)
    assert time.perf_counter() - started < 2.0


def test_a_long_list_is_refused_quickly_and_quoted_shortly(tmp_path):
    path = write(tmp_path, "s.yaml", "station:\n  object_position: [" + "0.1, " * (MAX_ITEMS + 1) + "0.1]\n")
    started = time.perf_counter()
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    assert time.perf_counter() - started < 10.0
    message = str(caught.value)
    assert "station.object_position" in message and f"at most {MAX_ITEMS}" in message and len(message) < 300
    path = write(tmp_path, "s2.yaml", "station:\n  object_position: [" + "0.1, " * 5000 + "0.1]\n")
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    assert len(str(caught.value)) < 1300  # not the 25 kB of the 5001 values


def test_a_latin1_scenario_and_an_hdf5_layout_are_one_line_errors(tmp_path):
    path = tmp_path / "latin.yaml"
    path.write_bytes("# Réglage\nduration: 1.0\n".encode("latin-1"))
    with pytest.raises(ConfigError) as caught:
        load_scenario(path)
    assert str(path) in str(caught.value) and "not UTF-8" in str(caught.value) and "\n" not in str(caught.value)
    h5 = tmp_path / "layout.yaml"
    with h5py.File(h5, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(ConfigError, match=r"layout\.yaml: not a YAML text file \(an HDF5 file\)"):
        load_layout(h5)
    binary = tmp_path / "limits.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(ConfigError, match=r"limits\.yaml: not a YAML text file"):
        load_limits(binary)


# ----------------------------------------------------------------------------- outputs


def test_a_full_disk_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    import plant.jsonio as jsonio

    target = tmp_path / "summary.json"
    target.write_text("old")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(jsonio.os, "fsync", full)
    with pytest.raises(OSError) as caught:
        write_text_atomic(target, "new" * 1000)
    assert caught.value.errno == errno.ENOSPC and caught.value.filename == str(target)
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_the_recording_page_is_written_atomically(tmp_path, monkeypatch):
    import plant.jsonio as jsonio
    from plant.meshcat_skin import save_recording

    class FakeMeshcat:
        def PublishRecording(self):
            pass

        def StaticHtml(self):
            return "<html>" + "x" * 10000 + "</html>"

    page = save_recording(FakeMeshcat(), tmp_path / "recording.html")
    assert page.read_text().endswith("</html>")
    monkeypatch.setattr(jsonio.os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(errno.ENOSPC, "full")))
    with pytest.raises(OSError):
        save_recording(FakeMeshcat(), tmp_path / "again" / "recording.html")
    assert list((tmp_path / "again").iterdir()) == []


def test_the_cli_says_an_unwritable_out_in_one_line(tmp_path, capsys):
    from hybrid_ctrl.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("")
    out = blocker / "catalog.yaml"  # its folder is a file
    assert main(["draw-objects", "--seed", "1", "--per-class", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {blocker}") and "\n" not in err and "Traceback" not in err


def test_the_cli_refuses_a_duplicate_key_with_exit_2(tmp_path, capsys):
    from hybrid_ctrl.cli import main

    path = write(tmp_path, "fam.yaml", FAMILIES_PATH.read_text() + "heavy: {mass: [0.08, 0.12]}\n")
    assert main(["draw-objects", "--seed", "1", "--families", str(path), "--out", str(tmp_path / "c.yaml")]) == 2
    assert "heavy: duplicate key" in capsys.readouterr().err
    assert not (tmp_path / "c.yaml").exists()
