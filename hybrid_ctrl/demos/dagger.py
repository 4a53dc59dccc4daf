"""DAgger for the hybrid controller: train the policy on the states it reaches behind the filter.

Dataset aggregation (Ross, Gordon & Bagnell 2011) with the privileged state-feedback expert
(:mod:`hybrid_ctrl.expert`). Round 0 records the expert driving (with DART noise on its
command) and trains the first policy on them; round r >= 1 rolls the policy of round r - 1 out
*behind the safety filter*, records the states it visits with the expert's label for each of
them (one function of the state: the demonstrations' labels come from the same controller), pools every round's data (and
``extra_data``) and trains the next policy on all of it. Ross et al.'s mixture
``pi_r = beta_r pi* + (1 - beta_r) pi_hat_r`` is taken per episode: in round r each rollout
episode is driven by the expert (with the round-0 DART noise) with probability
``beta_r = beta ** r``, drawn per object from the round's seed, and by the policy otherwise.
With ``init_policy`` a trained
checkpoint is round 0's policy (no demonstrations) and every later round fine-tunes it instead
of training from scratch. Each round draws fresh objects per label class from the
class families (seed ``seed + r``, :mod:`plant.families`) besides the built-in catalog's
training objects; every round's policy is evaluated behind the filter on one validation draw
(seed ``eval_seed``, ``eval_trials`` pose draws per object), never trained on, with a 95 %
Wilson interval; the round with the highest validation success (the earlier on a tie) is the
*kept* policy, copied to ``<out>/policy.pt``. The validation draw chooses the policy, so it is
not a test set: the catalog's untrained objects and fresh draws take no part in any round and
are where the kept policy is measured.

Everything a round makes lives in ``<out>/round_<r>/`` (``objects.yaml``, ``scenario.yaml``,
``data.h5``, ``expert.h5`` (the round's expert-driven episodes), ``train/``, ``policy.pt``,
``eval.json``, ``times.json``); a step whose output exists is not redone, so the same command
resumes an interrupted run. ``<out>/dagger.json`` and ``<out>/dagger.png`` hold the per-round
evaluation: success with its interval, the peak total force against the class limit, the ticks
the filter clamped, the long excursions and the wall time of each step.
"""

import copy
import json
import os
import random
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import List, Optional

import matplotlib
from pydrake.common.yaml import yaml_dump_typed

from hybrid_ctrl.demos.collect import CollectConfig, collect
from hybrid_ctrl.parallel import Backend
from hybrid_ctrl.scenario import Scenario, load_scenario, validate
from hybrid_ctrl.trials import (long_excursions, mean_present, median_present, partial_path, run_trials,
                                wilson_interval)
from learned_prior.preprocess import PreprocessConfig
from learned_prior.train import TrainConfig, train
from plant.config import ConfigError
from plant.families import catalog_yaml, draw_catalog, load_families
from plant.jsonio import write_json_atomic, write_text_atomic
from plant.objects import Catalog, load_catalog

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 (after the backend is chosen)


@dataclass
class DaggerConfig:
    """A DAgger run (module docstring). Seeds: round r draws its objects and poses with
    ``seed + r``; the evaluation draw uses ``eval_seed``, which must differ from all of them."""

    out: Path
    rounds: int = 3  # DAgger rounds after round 0 (behaviour cloning)
    scenario: Optional[str] = None  # base scenario (default sims/default.yaml); the filter is always on
    families: Optional[str] = None  # class families YAML (default: the built-in one)
    per_class: int = 4  # objects drawn per label class per round
    demo_trials: int = 2  # round 0: demonstrations per object (each on its own pose draw)
    catalog_objects: str = "train"  # the built-in catalog's objects that join every round ("" for none)
    seed: int = 1
    eval_seed: int = 9000
    eval_per_class: int = 2
    eval_trials: int = 3  # pose draws per validation object: 8 classes x 2 x 3 = 48 episodes
    beta: float = 0.0  # round r's episodes are the expert's with probability beta ** r (Ross et al.'s mixture)
    demo_noise: float = 0.02  # rad, DART noise on round 0's scripted demonstrations
    duration: float = 9.0  # s per episode
    model: str = "gcn-lite"
    residual: bool = False  # the model predicts the offset from the measured joints (learned_prior.models)
    # a checkpoint that is round 0's policy instead of behaviour cloning (no demonstrations); each
    # later round fine-tunes it (its weights and normalisation) on the rollouts of rounds 1..r
    init_policy: str = ""
    # demonstration files pooled into every round's training data (e.g. the initial policy's own)
    extra_data: List[str] = field(default_factory=list)
    epochs: int = 8
    lr: float = 1e-3
    batch: int = 100
    train_fraction: float = 0.9  # of the pooled trials; the rest validate (best.pt is kept)
    threads: Optional[int] = None
    workers: int = 1  # local processes, when no backend is given
    backend: Optional[Backend] = None  # where the episodes run (hybrid_ctrl.parallel; default: workers)
    progress: bool = True


class DaggerError(ConfigError):
    """A DAgger run that cannot go on (e.g. no demonstration succeeded): one line, exit 2."""

    def __init__(self, message: str):
        super().__init__("dagger", "", message)


def round_dir(cfg: DaggerConfig, r: int) -> Path:
    return Path(cfg.out) / f"round_{r}"


def check_config(cfg: DaggerConfig) -> None:
    if (cfg.rounds < 0 or cfg.per_class < 1 or cfg.eval_per_class < 1 or cfg.eval_trials < 1 or cfg.epochs < 1
            or cfg.workers < 1):
        raise ConfigError("dagger", "rounds/per_class/eval_per_class/eval_trials/epochs/workers",
                          "expected positive counts")
    if not 0.0 <= cfg.beta <= 1.0:
        raise ConfigError("dagger", "beta", f"{cfg.beta!r} is not a probability in [0, 1]")
    if cfg.init_policy and not Path(cfg.init_policy).is_file():
        raise ConfigError("dagger", "init_policy", f"no checkpoint at {cfg.init_policy!r}")
    for path in cfg.extra_data:
        if not Path(path).is_file():
            raise ConfigError("dagger", "extra_data", f"no demonstration file at {path!r}")
    if cfg.seed <= cfg.eval_seed <= cfg.seed + cfg.rounds:
        raise ConfigError("dagger", "eval_seed", f"{cfg.eval_seed} is one of the training draws' seeds "
                                                 f"{cfg.seed}..{cfg.seed + cfg.rounds}: keep the test draw apart")


def _catalog_with(cfg: DaggerConfig, drawn: Catalog) -> Catalog:
    """``drawn`` plus the built-in catalog's ``catalog_objects``."""
    builtin = load_catalog()
    names = builtin.names(cfg.catalog_objects) if cfg.catalog_objects else []
    return Catalog(objects={**{n: builtin.get(n) for n in names}, **drawn.objects}, source="dagger")


def _write_catalog(path: Path, catalog: Catalog, header: str) -> Path:
    if not path.is_file():
        write_text_atomic(path, catalog_yaml(catalog, header))
    return path


def round_scenario(cfg: DaggerConfig, r: int, catalog: Path, expert: bool = False) -> Scenario:
    """Round ``r``'s scenario: the expert with DART noise (r = 0, or ``expert``: the round's
    expert-driven episodes) or the previous round's policy (r >= 1), behind the filter, labelled
    by the expert (:mod:`hybrid_ctrl.expert`)."""
    scenario = copy.deepcopy(load_scenario(cfg.scenario, check=False))
    scenario.station.catalog = str(catalog)
    scenario.station.object = load_catalog(catalog).names()[0]
    scenario.safety.enabled = True
    scenario.expert_labels = True
    scenario.duration = cfg.duration
    scenario.recording = scenario.meshcat = False
    if r == 0 or expert:
        scenario.controller = "expert"
        scenario.scripted.command_noise = cfg.demo_noise
    else:
        scenario.controller = "policy"
        scenario.policy.checkpoint = str(round_dir(cfg, r - 1) / "policy.pt")
        scenario.policy.threads = 1
    return validate(scenario, f"dagger round {r}")


def expert_share(cfg: DaggerConfig, r: int) -> float:
    """beta_r, the probability that the expert drives a round-``r`` episode: 1 for round 0's
    demonstrations (0 when round 0 is a given policy), ``beta ** r`` after."""
    if r == 0:
        return 0.0 if cfg.init_policy else 1.0
    return cfg.beta ** r


def expert_objects(cfg: DaggerConfig, r: int, names: List[str]) -> List[str]:
    """The objects whose round-``r`` rollout the expert drives, each with probability
    :func:`expert_share` (none in round 0, whose demonstrations are the expert's already),
    drawn from ``seed + r`` so that a resumed round makes the same split."""
    if r == 0 or cfg.beta <= 0.0:
        return []
    rng = random.Random(f"dagger-beta-{cfg.seed + r}")
    return [name for name in names if rng.random() < expert_share(cfg, r)]


def _collect_round(cfg: DaggerConfig, r: int) -> None:
    """Round ``r``'s episodes: ``data.h5`` (the round's driver) and ``expert.h5`` (the
    episodes :func:`expert_objects` gives the expert)."""
    here = round_dir(cfg, r)
    here.mkdir(parents=True, exist_ok=True)
    if r == 0 and cfg.init_policy:
        return  # round 0's policy is given: nothing to demonstrate
    drawn = draw_catalog(cfg.per_class, cfg.seed + r, load_families(cfg.families))
    catalog = _write_catalog(here / "objects.yaml", _catalog_with(cfg, drawn),
                             f"DAgger round {r}: {cfg.catalog_objects or 'no'} built-in objects and "
                             f"{cfg.per_class} per class drawn with seed {cfg.seed + r}.")
    names = load_catalog(catalog).names()
    by_expert = expert_objects(cfg, r, names)
    by_policy = [name for name in names if name not in by_expert]
    stored = slots = episodes = 0
    for driver, objects, data in (("expert", by_expert, here / "expert.h5"), ("policy", by_policy, here / "data.h5")):
        if not objects:
            continue
        scenario_file = here / ("scenario.yaml" if driver == "policy" else "scenario_expert.yaml")
        if not scenario_file.is_file():
            write_text_atomic(scenario_file, yaml_dump_typed(round_scenario(cfg, r, catalog, driver == "expert")))
        result = collect(CollectConfig(out=data, objects=",".join(objects), trials=cfg.demo_trials if r == 0 else 1,
                                       workers=cfg.workers, backend=cfg.backend, scenario=str(scenario_file),
                                       controller=None,  # the round's own
                                       catalog=str(catalog), seed=cfg.seed + r, duration=cfg.duration,
                                       max_attempts=3 if r == 0 else 1, keep_failed=r > 0, progress=cfg.progress))
        stored += len(result.done_before) + len(result.collected)
        slots, episodes = slots + len(result.failed), episodes + result.episodes
    if stored == 0 and not cfg.extra_data:
        raise DaggerError(
            f"round {r}: no demonstration succeeded ({slots} slot(s), {episodes} episode(s)), so there "
            f"is nothing to train on; DAgger needs at least one successful demonstration: give more attempts "
            f"(--demo-trials), a longer --duration (episodes of {cfg.duration:g} s), less --demo-noise "
            f"({cfg.demo_noise:g} rad), other objects (--catalog-objects, --families), or start from a "
            f"trained policy (--init-policy) or demonstration files (--extra-data)")


def _train_round(cfg: DaggerConfig, r: int) -> Path:
    here = round_dir(cfg, r)
    policy = here / "policy.pt"
    if policy.is_file():
        return policy
    if r == 0 and cfg.init_policy:
        _copy_atomic(Path(cfg.init_policy), policy)
        return policy
    first = 1 if cfg.init_policy else 0
    data = [str(p) for p in cfg.extra_data] + [str(round_dir(cfg, k) / name) for k in range(first, r + 1)
                                               for name in ("expert.h5", "data.h5")
                                               if (round_dir(cfg, k) / name).is_file()]
    resume = (here / "train" / "last.pt").is_file()  # an interrupted training continues
    train(TrainConfig(model=cfg.model, data=data, out=str(here / "train"), epochs=cfg.epochs, lr=cfg.lr,
                      resume=resume, force=not resume, init_from=cfg.init_policy,
                      batch=cfg.batch, seed=cfg.seed + r, progress=cfg.progress, threads=cfg.threads,
                      tensorboard=False, model_overrides={"residual": cfg.residual},
                      preprocess=PreprocessConfig(seed=cfg.seed + r, target_source="q_commanded",
                                                  train_fraction=cfg.train_fraction)))
    _copy_atomic(here / "train" / "best.pt", policy)
    return policy


def _copy_atomic(source: Path, target: Path) -> None:
    """Copy under a temporary name, then rename: an interrupt never leaves a partial ``target``
    (which a rerun would take for a finished step)."""
    tmp = target.with_name(f".{target.name}.tmp")
    shutil.copyfile(source, tmp)
    os.replace(tmp, target)


def _evaluate_round(cfg: DaggerConfig, r: int, eval_catalog: Path) -> dict:
    path = round_dir(cfg, r) / "eval.json"
    if path.is_file():
        return json.loads(path.read_text())
    scenario = round_scenario(cfg, r + 1, eval_catalog)  # round r's policy, behind the filter
    scenario.expert_labels = False
    objects = load_catalog(eval_catalog).names()
    rows = run_trials(scenario, objects, cfg.eval_trials, cfg.eval_seed, cfg.backend or cfg.workers, cfg.progress,
                      f"evaluate round {r}", partial=partial_path(path))  # an interrupted evaluation resumes
    successes = sum(bool(row["success"]) for row in rows)
    report = {"round": r, "policy": scenario.policy.checkpoint, "objects": len(objects), "episodes": len(rows),
              "successes": successes, "success_rate": successes / len(rows),
              "success_interval": list(wilson_interval(successes, len(rows))),
              "peak_ratio_mean": mean_present(row["safety_max_force_ratio"] for row in rows),
              "peak_ratio_median": median_present(row["safety_max_force_ratio"] for row in rows),
              "clamped_fraction_mean": mean_present(row["safety_clamped_fraction"] for row in rows),
              "runs_with_long_excursions": sum(1 for row in rows if long_excursions(row)),
              "errors": sum(1 for row in rows if row.get("error")), "results": rows}
    write_json_atomic(path, report)
    partial_path(path).unlink(missing_ok=True)
    return report


def plot_rounds(rounds: List[dict], path: Path) -> Path:
    """Success with its 95 % interval and mean peak ratio (peak total / class limit) per round,
    the kept round starred, as a PNG."""
    x = [row["round"] for row in rounds]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    rate = [row["success_rate"] for row in rounds]
    low = [row["success_rate"] - row["success_interval"][0] for row in rounds]
    high = [row["success_interval"][1] - row["success_rate"] for row in rounds]
    axes[0].errorbar(x, rate, yerr=[low, high], fmt="o-", capsize=4, label="success, 95 % Wilson interval")
    kept = [row for row in rounds if row["kept"]]
    axes[0].plot([row["round"] for row in kept], [row["success_rate"] for row in kept], "*", ms=14, color="C3",
                 label="kept")
    axes[0].set(xlabel="DAgger round", ylabel="success (validation draw)", ylim=(0, 1.05))
    axes[0].legend(fontsize=8, loc="lower right")
    axes[1].plot(x, [row["peak_ratio_mean"] for row in rounds], "o-", label="mean")
    axes[1].plot(x, [row["peak_ratio_median"] for row in rounds], "s--", label="median")
    axes[1].axhline(1.0, color="grey", lw=0.8)
    axes[1].set(xlabel="DAgger round", ylabel="peak total / class limit")
    axes[1].legend()
    for ax in axes:
        ax.set_xticks(x)
    fig.suptitle("policy behind the safety filter, per DAgger round")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def kept_round(rounds: List[dict]) -> int:
    """The round whose policy is kept: the highest validation success, the earlier on a tie."""
    return max(rounds, key=lambda row: (row["success_rate"], -row["round"]))["round"]


def _timed(cfg: DaggerConfig, r: int, step: str, work):
    """Run ``work()``, adding its wall time to round ``r``'s ``times.json`` (steps skipped on a
    resume add almost nothing, so the file sums the time each step really took)."""
    path = round_dir(cfg, r) / "times.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = work()
    times = json.loads(path.read_text()) if path.is_file() else {}
    times[step] = round(times.get(step, 0.0) + time.perf_counter() - start, 1)
    write_json_atomic(path, times)
    return result


def dagger(cfg: DaggerConfig) -> dict:
    """Run (or resume) every round of ``cfg``; returns the per-round report written to dagger.json.
    After each round the kept policy (:func:`kept_round`) is copied to ``<out>/policy.pt``."""
    check_config(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    eval_catalog = _write_catalog(out / "eval_objects.yaml",
                                  draw_catalog(cfg.eval_per_class, cfg.eval_seed, load_families(cfg.families)),
                                  f"The validation draw: {cfg.eval_per_class} per class, seed {cfg.eval_seed}.")
    rounds = []
    for r in range(cfg.rounds + 1):
        _timed(cfg, r, "collect_s", lambda: _collect_round(cfg, r))
        _timed(cfg, r, "train_s", lambda: _train_round(cfg, r))
        report = _timed(cfg, r, "evaluate_s", lambda: _evaluate_round(cfg, r, eval_catalog))
        row = {k: v for k, v in report.items() if k != "results"}
        row["beta"] = expert_share(cfg, r)
        row["seconds"] = json.loads((round_dir(cfg, r) / "times.json").read_text())
        rounds.append(row)
        kept = kept_round(rounds)
        for row in rounds:
            row["kept"] = row["round"] == kept
        _copy_atomic(round_dir(cfg, kept) / "policy.pt", out / "policy.pt")
        summary = {"config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()
                              if k != "backend"},
                   "rounds": rounds, "kept_round": kept, "policy": str(out / "policy.pt"),
                   "kept_from": str(round_dir(cfg, kept) / "policy.pt")}
        write_json_atomic(out / "dagger.json", summary)
        plot_rounds(rounds, out / "dagger.png")
    return summary
