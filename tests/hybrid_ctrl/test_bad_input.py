"""Bad input to the episode-running commands, scenarios and catalogs: an error naming the file,
the key and the value (exit 2), never a traceback, a hang or a silently wrong run."""
import json

import numpy as np
import pytest

from hybrid_ctrl.cli import main
from hybrid_ctrl.scenario import load_scenario
from plant.config import ConfigError
from plant.objects import load_catalog

SCENARIO_CASES = [  # (YAML, the key the error names, a piece of its message)
    ("control_period: 1.0e-9\n", "control_period", "[0.0001, 0.1]"),
    ("control_period: .inf\n", "control_period", "finite"),
    ("duration: .inf\n", "duration", "finite"),
    ("duration: 1.0e5\n", "duration", "600"),
    ("station: {time_step: .inf}\n", "station.time_step", "finite"),
    ("station: {time_step: 1.0e-4}\nduration: 500\n", "duration", "steps"),
    ("station: {gains: {kp: -3}}\n", "station.gains.kp", "(0, 100]"),
    ("station: {desk_friction: -0.5}\n", "station.desk_friction", "[0, 3]"),
    ("station: {hand_height: -1}\n", "station.hand_height", "[0.05, 0.5]"),
    ("station: {skin: {sigma: 0}}\n", "station.skin.sigma", "(0, 0.02]"),
    ("station: {skin: {noise_std: -1}}\n", "station.skin.noise_std", "[0, 10]"),
    ("station: {object_position: [0.1, .nan]}\n", "station.object_position[1]", "finite"),
    ("randomization: {seed: -1}\n", "randomization.seed", "[0,"),
]


@pytest.mark.parametrize("text, key, message", SCENARIO_CASES)
def test_a_bad_scenario_value_names_the_file_key_and_value(tmp_path, text, key, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: {key}: ")
    assert message in str(info.value)


CATALOG_ENTRY = ("objects:\n  {name}:\n    labels: [light, hard, slippery]\n    shape: {{type: box, size: [0.05, 0.1, 0.03]}}\n"
                 "    mass: {mass}\n    friction: 0.3\n    hydroelastic_modulus: 1.0e7\n    point_stiffness: 5.0e4\n"
                 "    colour: {colour}\n")


@pytest.mark.parametrize("fields, key, message", [
    (dict(name="x/y"), "objects.x/y", "expected a name"),
    (dict(name="'..'"), "objects...", "expected a name"),
    (dict(mass="1.0e30"), "objects.cube.mass", "(0, 5] kg"),
    (dict(colour="red"), "objects.cube.colour", "expected a list"),
    (dict(colour="[1.5, 0, 0, 1]"), "objects.cube.colour[0]", "[0, 1]"),
])
def test_a_bad_catalog_entry_names_the_file_key_and_value(tmp_path, fields, key, message):
    values = {"name": "cube", "mass": "0.05", "colour": "[0.5, 0.5, 0.5, 1]", **fields}
    path = tmp_path / "catalog.yaml"
    path.write_text(CATALOG_ENTRY.format(**values))
    with pytest.raises(ConfigError) as info:
        load_catalog(path)
    assert f"{path}: {key}" in str(info.value) and message in str(info.value)


@pytest.mark.parametrize("argv, flag", [
    (["simulate", "--trial", "-5"], "--trial"),
    (["simulate", "--duration", "0"], "--duration"),
    (["simulate", "--duration", "inf"], "--duration"),
    (["evaluate", "--trials", "0"], "--trials"),
    (["evaluate", "--seed", "-1"], "--seed"),
    (["evaluate", "--duration", "0"], "--duration"),
    (["tune-limits", "--scales", "nan", "--out", "x.yaml"], "--scales"),
    (["tune-limits", "--duration", "0", "--out", "x.yaml"], "--duration"),
    (["plot-demo", "demos.h5", "--out", "x.xyz"], "--out"),
])
def test_a_bad_number_or_path_on_the_command_line_is_an_argument_error(argv, flag, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert f"argument {flag}:" in capsys.readouterr().err


def test_evaluate_refuses_a_folder_as_its_json_report(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["evaluate", "--json", str(tmp_path)])
    assert "expected a file to write, got the folder" in capsys.readouterr().err


def _user_catalog(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(CATALOG_ENTRY.format(name="my_box", mass="0.05", colour="[0.5, 0.5, 0.5, 1]"))
    return path


def test_a_user_catalog_without_the_default_object_runs(tmp_path, capsys):
    catalog = _user_catalog(tmp_path)
    assert main(["simulate", "--catalog", str(catalog), "--duration", "0.05", "--out", str(tmp_path / "a")]) == 0
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["object"] == "my_box"
    scenario = tmp_path / "s.yaml"  # a scenario naming the catalog's object, the catalog given on the command line
    scenario.write_text("station: {object: my_box}\nduration: 0.05\nrecording: false\n")
    assert main(["simulate", "--scenario", str(scenario), "--catalog", str(catalog), "--out", str(tmp_path / "b")]) == 0


def test_simulate_refuses_an_earlier_runs_summary_unless_forced(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["simulate", "--duration", "0.05", "--out", str(out)]
    assert main(args) == 0
    first = (out / "summary.json").read_text()
    assert main(args) == 2
    assert "holds an earlier run's summary.json" in capsys.readouterr().err
    assert (out / "summary.json").read_text() == first  # nothing lost
    assert main(args + ["--force"]) == 0


def test_a_forced_run_removes_the_old_summary_before_it_starts(tmp_path, monkeypatch):
    """An interrupted run leaves no summary that looks like its own."""
    import hybrid_ctrl.commands.simulate as cli

    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.05", "--out", str(out)]) == 0

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "run_episode", interrupted)
    assert main(["simulate", "--duration", "0.05", "--out", str(out), "--force"]) == 130  # interrupted
    assert not (out / "summary.json").exists()


def test_summaries_are_strict_json(tmp_path):
    """No NaN or Infinity tokens: a value that does not exist is null."""
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.05", "--out", str(out)]) == 0
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda name: pytest.fail(f"non-strict JSON constant {name}"))


def _log(path, q, time):
    header = ["time"] + [f"q_{i}" for i in range(16)] + [f"tactile_{j}" for j in range(3 * 384)]
    rows = np.hstack([time[:, None], q, np.zeros((len(time), 3 * 384))])
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in rows))
    return path


def _import(path, out, *extra):
    return main(["import-demos", str(path), "--format", "csv", "--labels", "light,soft,slippery", "--object", "cup",
                 "--out", str(out), *extra])


@pytest.mark.parametrize("unit, scale, ok", [("s", 1.0, True), ("ms", 1e3, True), ("us", 1e6, True)])
def test_time_units_are_explicit(tmp_path, unit, scale, ok, capsys):
    t = np.arange(50) / 100.0
    q = np.full((50, 16), 0.3)
    path = _log(tmp_path / "log.csv", q, t * scale)
    assert _import(path, tmp_path / "a.h5", "--time-unit", unit) == 0
    if unit != "s":  # read as seconds the log is 1000x too slow or too fast: refused, nothing written
        assert _import(path, tmp_path / "b.h5") == 2
        assert "is --time-unit (s, ms, us) right?" in capsys.readouterr().err
        assert not (tmp_path / "b.h5").exists()


def test_angles_outside_the_joint_limits_are_refused(tmp_path, capsys):
    t = np.arange(50) / 100.0
    q = np.full((50, 16), 0.3)
    q[:, 1] = 40.0  # degrees, not radians
    assert _import(_log(tmp_path / "deg.csv", q, t), tmp_path / "d.h5") == 2
    assert "outside the joint limits, first joint_1 = 40.0 rad" in capsys.readouterr().err


def _limits_with(tmp_path, edit):
    from safety_qp.limits import LIMITS_PATH

    text = LIMITS_PATH.read_text()
    path = tmp_path / "limits.yaml"
    path.write_text(edit(text))
    return path


def test_a_total_limit_below_the_finger_limit_is_refused(tmp_path):
    from safety_qp.limits import load_limits

    path = _limits_with(tmp_path, lambda t: t.replace("{finger_max: 2.0, total_max: 4.0,", "{finger_max: 5.0, total_max: 4.0,"))
    with pytest.raises(ConfigError, match=r"limits.yaml: default.total_max: expected at least finger_max \(5\)"):
        load_limits(path)


def test_a_per_object_override_for_an_unknown_object_is_refused(tmp_path):
    path = _limits_with(tmp_path, lambda t: t.replace("  sponge:       {total_max", "  spnge:        {total_max"))
    scenario = tmp_path / "s.yaml"
    scenario.write_text(f"safety: {{enabled: true, limits: {path}}}\n")
    with pytest.raises(ConfigError, match=r"limits.yaml: objects.spnge: no such object"):
        load_scenario(scenario)
