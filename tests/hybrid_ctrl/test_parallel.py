"""The task backends: order, scenarios as YAML, the command-line flags (local only, no Ray)."""
import math
import time

import pytest

from hybrid_ctrl import cli_args
from hybrid_ctrl.cli import build_parser, main
from hybrid_ctrl.parallel import Backend, as_completed, pack, parallel_map, text_file, unpack
from hybrid_ctrl.scenario import Scenario, load_scenario


def slow_square(x: int) -> int:
    time.sleep(0.05 * (3 - x % 3))  # later tasks finish first
    return x * x


def changed_scenario(task):
    scenario, trial = task
    scenario.duration = 99.0  # the worker's copy: the caller's scenario must not change
    return type(scenario).__name__, scenario.station.object, trial


def test_results_come_back_in_task_order():
    # a library function: the spawned workers import it (and hybrid_ctrl.parallel), not this module
    sizes = [60_000, 10, 40_000, 20, 30_000, 30]  # the small ones finish first
    assert parallel_map(math.factorial, sizes, 2) == [math.factorial(n) for n in sizes]
    assert parallel_map(slow_square, list(range(6)), 1) == [x * x for x in range(6)]


def test_as_completed_yields_every_task_once_with_its_index():
    assert list(as_completed(slow_square, [4, 5, 6], Backend("local"))) == [(0, 16), (1, 25), (2, 36)]


def test_a_scenario_travels_as_yaml_and_comes_back_equal():
    scenario = load_scenario("sims/noisy_demos.yaml")
    scenario.station.object, scenario.duration = "purse", 0.1 + 0.2
    packed = pack((scenario, 3, "label"))
    assert isinstance(packed[0].yaml, str) and "object: purse" in packed[0].yaml
    back = unpack(packed)
    assert back == (scenario, 3, "label") and back[0] is not scenario
    assert parallel_map(changed_scenario, [(scenario, 0), (scenario, 1)]) == [
        ("Scenario", "purse", 0), ("Scenario", "purse", 1)]
    assert scenario.duration == 0.1 + 0.2 and isinstance(scenario, Scenario)


def test_a_backend_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="expected one of local, ray"):
        Backend("cloud")
    with pytest.raises(ValueError, match="only the ray backend"):
        Backend("local", address="head:6379")
    with pytest.raises(ValueError, match="at least 1"):
        Backend("ray", workers=0)


def test_text_file_writes_each_text_once_under_its_hash():
    a, b = text_file("taxel_max: 3.0\n", ".yaml"), text_file("taxel_max: 4.0\n", ".yaml")
    assert a != b and a.read_text() == "taxel_max: 3.0\n" and a.suffix == ".yaml"
    assert text_file("taxel_max: 3.0\n", ".yaml") == a


@pytest.mark.parametrize("command", ["evaluate", "collect", "tune-limits"])
def test_backend_flags_reach_the_backend(command):
    extra = ["--out", "x.yaml"] if command == "tune-limits" else []
    args = build_parser().parse_args([command, "--backend", "ray", "--ray-address", "10.0.0.1:6379",
                                      "--workers", "8", *extra])
    if cli_args.importlib.util.find_spec("ray") is not None:
        assert cli_args.backend_from_args(args) == Backend("ray", workers=8, address="10.0.0.1:6379")
    local = build_parser().parse_args([command, *extra])
    assert cli_args.backend_from_args(local) == Backend("local", workers=None)


def test_a_ray_address_without_the_ray_backend_is_refused(capsys):
    assert main(["evaluate", "--ray-address", "10.0.0.1:6379", "--trials", "1"]) == 2
    assert "--ray-address: is for the Ray backend (add --backend ray)" in capsys.readouterr().err


def test_the_ray_backend_without_ray_installed_says_how_to_install_it(monkeypatch, capsys):
    real = cli_args.importlib.util.find_spec
    monkeypatch.setattr(cli_args.importlib.util, "find_spec", lambda name: None if name == "ray" else real(name))
    assert main(["evaluate", "--backend", "ray", "--trials", "1"]) == 2
    assert 'pip install -e ".[ray]"' in capsys.readouterr().err
