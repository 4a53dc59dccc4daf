"""The DAgger loop's bookkeeping: what each round runs, what it records, that it resumes.

The rounds' simulations and training are faked here (their own tests are test_collect,
test_train and test_expert)."""
import json
from types import SimpleNamespace

import pytest

from hybrid_ctrl.demos import dagger as dg
from plant.config import ConfigError


@pytest.fixture
def fakes(monkeypatch):
    calls = {"collect": [], "train": [], "trials": []}

    def collect(cfg):
        calls["collect"].append(cfg)
        cfg.out.write_bytes(b"")
        stored = calls.get("stored", 1)
        return SimpleNamespace(done_before=[], collected=[f"t/{k}" for k in range(stored)],
                               failed=[] if stored else ["t/0"], episodes=3)

    def train(cfg):
        calls["train"].append(cfg)
        out = dg.Path(cfg.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "best.pt").write_bytes(b"checkpoint")

    def run_trials(scenario, objects, trials, seed, workers, progress, desc, partial=None):
        calls["trials"].append((scenario, list(objects), seed))
        calls.setdefault("partials", []).append(partial)
        calls.setdefault("eval_trials", []).append(trials)
        # round 1's policy (rolled out as round 2's) grasps every other episode, the others every third
        every = 2 if "round_1" in scenario.policy.checkpoint else 3
        episodes = [o for o in objects for _ in range(trials)]
        return [{"object": o, "success": i % every == 0, "safety_max_force_ratio": 0.8 + 0.1 * i,
                 "safety_clamped_fraction": 0.2, "safety_excursions": []} for i, o in enumerate(episodes)]

    monkeypatch.setattr(dg, "collect", collect)
    monkeypatch.setattr(dg, "train", train)
    monkeypatch.setattr(dg, "run_trials", run_trials)
    monkeypatch.setattr(dg, "validate", lambda scenario, source: scenario)  # no checkpoint files to check
    return calls


def _cfg(tmp_path, **kw):
    return dg.DaggerConfig(out=tmp_path / "run", rounds=2, per_class=1, eval_per_class=1, seed=3, eval_seed=50,
                           progress=False, **kw)


def test_round_zero_demonstrates_and_later_rounds_roll_out_the_last_policy(tmp_path, fakes):
    summary = dg.dagger(_cfg(tmp_path))
    scenarios = [dg.load_scenario(c.scenario, check=False) for c in fakes["collect"]]
    assert [s.controller for s in scenarios] == ["expert", "policy", "policy"]
    assert scenarios[0].scripted.command_noise == 0.02
    assert all(s.safety.enabled and s.expert_labels for s in scenarios)  # behind the filter, expert labels
    assert scenarios[1].policy.checkpoint.endswith("round_0/policy.pt")
    assert scenarios[2].policy.checkpoint.endswith("round_1/policy.pt")
    assert [c.seed for c in fakes["collect"]] == [3, 4, 5]
    assert [c.keep_failed for c in fakes["collect"]] == [False, True, True]  # rollouts keep every state
    assert [len(c.data) for c in fakes["train"]] == [1, 2, 3]  # aggregated
    assert all(c.model_overrides == {"residual": False} for c in fakes["train"])
    assert [c.trials for c in fakes["collect"]] == [2, 1, 1]  # round 0: two demonstrations per object
    assert all(seed == 50 for _, _, seed in fakes["trials"])  # the one held-out draw
    assert all(not s.expert_labels for s, _, _ in fakes["trials"])
    assert [r["round"] for r in summary["rounds"]] == [0, 1, 2]
    assert fakes["eval_trials"] == [3, 3, 3]  # 8 classes x 1 x 3 = 24 episodes per round here
    first = summary["rounds"][0]
    assert (first["episodes"], first["successes"]) == (24, 8)
    low, high = first["success_interval"]
    assert low < 8 / 24 < high and high - low < 0.4  # the Wilson interval of 8/24
    assert [r["success_rate"] for r in summary["rounds"]] == [8 / 24, 0.5, 8 / 24]
    assert summary["kept_round"] == 1 and [r["kept"] for r in summary["rounds"]] == [False, True, False]
    assert all(set(r["seconds"]) == {"collect_s", "train_s", "evaluate_s"} for r in summary["rounds"])
    run = tmp_path / "run"
    written = json.loads((run / "dagger.json").read_text())
    assert written["policy"] == str(run / "policy.pt") and written["kept_from"].endswith("round_1/policy.pt")
    assert (run / "policy.pt").read_bytes() == (run / "round_1" / "policy.pt").read_bytes()
    assert (run / "dagger.png").read_bytes()[:4] == b"\x89PNG"
    drawn = dg.load_catalog(run / "round_1" / "objects.yaml").names()
    assert "sponge" in drawn and any(n.endswith("_s4") for n in drawn)  # built-in training objects + draws


def test_the_same_command_resumes_without_redoing_a_round(tmp_path, fakes):
    dg.dagger(_cfg(tmp_path))
    trained, evaluated = len(fakes["train"]), len(fakes["trials"])
    dg.dagger(_cfg(tmp_path))
    assert (len(fakes["train"]), len(fakes["trials"])) == (trained, evaluated)


def test_an_interrupted_run_resumes_from_the_step_it_stopped_in(tmp_path, fakes, monkeypatch):
    real_train = dg.train

    def train_interrupted_in_round_1(cfg):
        if "round_1" in str(cfg.out):
            raise KeyboardInterrupt
        real_train(cfg)

    monkeypatch.setattr(dg, "train", train_interrupted_in_round_1)
    with pytest.raises(KeyboardInterrupt):
        dg.dagger(_cfg(tmp_path))
    assert not (tmp_path / "run" / "round_1" / "policy.pt").exists()
    monkeypatch.setattr(dg, "train", real_train)
    before = len(fakes["train"])
    summary = dg.dagger(_cfg(tmp_path))  # round 0 is not trained or evaluated again
    assert [r["round"] for r in summary["rounds"]] == [0, 1, 2]
    assert [dg.Path(c.out).parent.name for c in fakes["train"][before:]] == ["round_1", "round_2"]
    assert all(str(p).endswith("eval.json.partial.jsonl") for p in fakes["partials"])  # evaluations resume


def test_no_successful_demonstration_says_what_dagger_needs(tmp_path, fakes, capsys):
    fakes["stored"] = 0
    with pytest.raises(dg.DaggerError, match="round 0: no demonstration succeeded .* at least one successful"):
        dg.dagger(_cfg(tmp_path))
    assert fakes["train"] == []  # never reaches training ("the training split is empty")
    from hybrid_ctrl.cli import main

    assert main(["dagger", "--out", str(tmp_path / "cli"), "--rounds", "1", "--seed", "3", "--eval-seed", "50",
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no demonstration succeeded" in err[0] and "--demo-trials" in err[0]


def test_the_evaluation_draw_must_not_be_a_training_draw(tmp_path, fakes):
    with pytest.raises(ConfigError, match="eval_seed"):
        dg.dagger(dg.DaggerConfig(out=tmp_path / "run", rounds=3, seed=10, eval_seed=12, progress=False))


def test_a_given_policy_is_round_zero_and_later_rounds_fine_tune_it(tmp_path, fakes):
    start = tmp_path / "start.pt"
    start.write_bytes(b"trained elsewhere")
    dg.dagger(_cfg(tmp_path, init_policy=str(start)))
    scenarios = [dg.load_scenario(c.scenario, check=False) for c in fakes["collect"]]
    assert [s.controller for s in scenarios] == ["policy", "policy"]  # no demonstrations
    assert scenarios[0].policy.checkpoint.endswith("round_0/policy.pt")
    assert (tmp_path / "run" / "round_0" / "policy.pt").read_bytes() == b"trained elsewhere"
    assert [c.seed for c in fakes["collect"]] == [4, 5]
    assert [[dg.Path(d).parent.name for d in c.data] for c in fakes["train"]] == [["round_1"], ["round_1", "round_2"]]
    assert all(c.init_from == str(start) for c in fakes["train"])
    assert len(fakes["trials"]) == 3  # every round's policy evaluated, the given one too


def test_a_missing_initial_policy_is_refused(tmp_path, fakes):
    with pytest.raises(ConfigError, match="init_policy"):
        dg.dagger(_cfg(tmp_path, init_policy=str(tmp_path / "none.pt")))


def test_extra_demonstrations_join_every_rounds_training(tmp_path, fakes):
    start, demos = tmp_path / "start.pt", tmp_path / "demos.h5"
    start.write_bytes(b"trained elsewhere")
    demos.write_bytes(b"")
    dg.dagger(_cfg(tmp_path, init_policy=str(start), extra_data=[str(demos)]))
    assert [c.data[0] for c in fakes["train"]] == [str(demos), str(demos)]
    assert [len(c.data) for c in fakes["train"]] == [2, 3]
    with pytest.raises(ConfigError, match="extra_data"):
        dg.dagger(_cfg(tmp_path, extra_data=[str(tmp_path / "none.h5")]))


def test_beta_hands_a_decaying_share_of_each_rounds_episodes_to_the_expert(tmp_path, fakes):
    cfg = _cfg(tmp_path, beta=0.5)
    names = [f"object_{k}" for k in range(400)]
    shares = [len(dg.expert_objects(cfg, r, names)) / len(names) for r in (0, 1, 2)]
    assert shares[0] == 0.0  # round 0's demonstrations are the expert's already
    assert abs(shares[1] - 0.5) < 0.08 and abs(shares[2] - 0.25) < 0.08
    assert dg.expert_objects(cfg, 1, names) == dg.expert_objects(cfg, 1, names)  # a resume splits alike
    assert dg.expert_objects(_cfg(tmp_path), 1, names) == []  # beta 0: plain DAgger
    summary = dg.dagger(cfg)
    rollouts = [(dg.Path(c.out).name, dg.load_scenario(c.scenario, check=False)) for c in fakes["collect"]]
    for name, scenario in rollouts[1:]:
        assert scenario.safety.enabled and scenario.expert_labels
        assert scenario.controller == ("expert" if name == "expert.h5" else "policy")
        if name == "expert.h5":
            assert scenario.scripted.command_noise == 0.02
    expert_runs = [c for c in fakes["collect"][1:] if dg.Path(c.out).name == "expert.h5"]
    for c in expert_runs:
        r = int(dg.Path(c.out).parent.name.split("_")[1])
        names_r = dg.load_catalog(c.catalog).names()
        assert c.objects.split(",") == dg.expert_objects(cfg, r, names_r)
    assert [r["beta"] for r in summary["rounds"]] == [1.0, 0.5, 0.25]
    pooled = [dg.Path(d) for d in fakes["train"][1].data]  # round 1 trains on both drivers' episodes
    assert [(d.parent.name, d.name) for d in pooled] == [("round_0", "data.h5"), ("round_1", "expert.h5"),
                                                         ("round_1", "data.h5")]


def test_beta_and_the_evaluation_size_are_checked(tmp_path, fakes):
    with pytest.raises(ConfigError, match="beta"):
        dg.dagger(_cfg(tmp_path, beta=1.5))
    with pytest.raises(ConfigError, match="eval_trials"):
        dg.dagger(_cfg(tmp_path, eval_trials=0))
