"""DAgger for the hybrid controller: train the policy on the states it reaches behind the filter.

Dataset aggregation (Ross, Gordon & Bagnell 2011) with the privileged state-feedback expert
(:mod:`hybrid_ctrl.expert`). Round 0 records the expert driving (with DART noise on its
command) and trains the first policy on them; round r >= 1 rolls the policy of round r - 1 out
*behind the safety filter*, records the states it visits with the expert's label for each of
them (one function of the state: the demonstrations' labels come from the same controller), pools every round's data (and
``extra_data``) and trains the next policy on all of it. With ``init_policy`` a trained
checkpoint is round 0's policy (no demonstrations) and every later round fine-tunes it instead
of training from scratch. Each round draws fresh objects per label class from the
class families (seed ``seed + r``, :mod:`plant.families`) besides the built-in catalog's
training objects; every round's policy is evaluated behind the filter on one held-out draw
(seed ``eval_seed``), never trained on. The catalog's untrained objects take no part.

Everything a round makes lives in ``<out>/round_<r>/`` (``objects.yaml``, ``scenario.yaml``,
``data.h5``, ``train/``, ``policy.pt``, ``eval.json``); a step whose output exists is not redone,
so the same command resumes an interrupted run. ``<out>/dagger.json`` and ``<out>/dagger.png``
hold the per-round evaluation: success, the peak total force against the class limit, the
ticks the filter clamped and the long excursions.
"""

import copy
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import List, Optional

import matplotlib
from pydrake.common.yaml import yaml_dump_typed

from hybrid_ctrl.demos.collect import CollectConfig, collect
from hybrid_ctrl.parallel import Backend
from hybrid_ctrl.scenario import Scenario, load_scenario, validate
from hybrid_ctrl.trials import long_excursions, mean_present, median_present, partial_path, run_trials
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
    if cfg.rounds < 0 or cfg.per_class < 1 or cfg.eval_per_class < 1 or cfg.epochs < 1 or cfg.workers < 1:
        raise ConfigError("dagger", "rounds/per_class/eval_per_class/epochs/workers", "expected positive counts")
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


def round_scenario(cfg: DaggerConfig, r: int, catalog: Path) -> Scenario:
    """Round ``r``'s scenario: the expert with DART noise (r = 0) or the previous round's policy
    (r >= 1), behind the filter, labelled by the expert (:mod:`hybrid_ctrl.expert`)."""
    scenario = copy.deepcopy(load_scenario(cfg.scenario, check=False))
    scenario.station.catalog = str(catalog)
    scenario.station.object = load_catalog(catalog).names()[0]
    scenario.safety.enabled = True
    scenario.expert_labels = True
    scenario.duration = cfg.duration
    scenario.recording = scenario.meshcat = False
    if r == 0:
        scenario.controller = "expert"
        scenario.scripted.command_noise = cfg.demo_noise
    else:
        scenario.controller = "policy"
        scenario.policy.checkpoint = str(round_dir(cfg, r - 1) / "policy.pt")
        scenario.policy.threads = 1
    return validate(scenario, f"dagger round {r}")


def _collect_round(cfg: DaggerConfig, r: int) -> Optional[Path]:
    here = round_dir(cfg, r)
    here.mkdir(parents=True, exist_ok=True)
    if r == 0 and cfg.init_policy:
        return None  # round 0's policy is given: nothing to demonstrate
    drawn = draw_catalog(cfg.per_class, cfg.seed + r, load_families(cfg.families))
    catalog = _write_catalog(here / "objects.yaml", _catalog_with(cfg, drawn),
                             f"DAgger round {r}: {cfg.catalog_objects or 'no'} built-in objects and "
                             f"{cfg.per_class} per class drawn with seed {cfg.seed + r}.")
    scenario_file = here / "scenario.yaml"
    if not scenario_file.is_file():
        write_text_atomic(scenario_file, yaml_dump_typed(round_scenario(cfg, r, catalog)))
    data = here / "data.h5"
    result = collect(CollectConfig(out=data, objects="all", trials=cfg.demo_trials if r == 0 else 1,
                                   workers=cfg.workers, backend=cfg.backend, scenario=str(scenario_file),
                                   controller=None,  # the round's own
                                   catalog=str(catalog), seed=cfg.seed + r, duration=cfg.duration,
                                   max_attempts=3 if r == 0 else 1, keep_failed=r > 0, progress=cfg.progress))
    stored = len(result.done_before) + len(result.collected)
    if stored == 0 and not cfg.extra_data:
        slots = len(result.failed)
        raise DaggerError(
            f"round {r}: no demonstration succeeded ({slots} slot(s), {result.episodes} episode(s)), so there "
            f"is nothing to train on; DAgger needs at least one successful demonstration: give more attempts "
            f"(--demo-trials), a longer --duration (episodes of {cfg.duration:g} s), less --demo-noise "
            f"({cfg.demo_noise:g} rad), other objects (--catalog-objects, --families), or start from a "
            f"trained policy (--init-policy) or demonstration files (--extra-data)")
    return data


def _train_round(cfg: DaggerConfig, r: int) -> Path:
    here = round_dir(cfg, r)
    policy = here / "policy.pt"
    if policy.is_file():
        return policy
    if r == 0 and cfg.init_policy:
        _copy_atomic(Path(cfg.init_policy), policy)
        return policy
    first = 1 if cfg.init_policy else 0
    data = [str(p) for p in cfg.extra_data] + [str(round_dir(cfg, k) / "data.h5") for k in range(first, r + 1)]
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
    rows = run_trials(scenario, objects, 1, cfg.eval_seed, cfg.backend or cfg.workers, cfg.progress,
                      f"evaluate round {r}", partial=partial_path(path))  # an interrupted evaluation resumes
    report = {"round": r, "policy": scenario.policy.checkpoint, "objects": len(objects),
              "success_rate": sum(bool(row["success"]) for row in rows) / len(rows),
              "peak_ratio_mean": mean_present(row["safety_max_force_ratio"] for row in rows),
              "peak_ratio_median": median_present(row["safety_max_force_ratio"] for row in rows),
              "clamped_fraction_mean": mean_present(row["safety_clamped_fraction"] for row in rows),
              "runs_with_long_excursions": sum(1 for row in rows if long_excursions(row)),
              "errors": sum(1 for row in rows if row.get("error")), "results": rows}
    write_json_atomic(path, report)
    partial_path(path).unlink(missing_ok=True)
    return report


def plot_rounds(rounds: List[dict], path: Path) -> Path:
    """Success and mean peak ratio (peak total / class limit) per round, as a PNG."""
    x = [row["round"] for row in rounds]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    axes[0].plot(x, [row["success_rate"] for row in rounds], "o-")
    axes[0].set(xlabel="DAgger round", ylabel="success (held-out draw)", ylim=(0, 1.05))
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


def dagger(cfg: DaggerConfig) -> dict:
    """Run (or resume) every round of ``cfg``; returns the per-round report written to dagger.json."""
    check_config(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    eval_catalog = _write_catalog(out / "eval_objects.yaml",
                                  draw_catalog(cfg.eval_per_class, cfg.eval_seed, load_families(cfg.families)),
                                  f"The held-out evaluation draw: {cfg.eval_per_class} per class, seed {cfg.eval_seed}.")
    rounds = []
    for r in range(cfg.rounds + 1):
        _collect_round(cfg, r)
        _train_round(cfg, r)
        report = _evaluate_round(cfg, r, eval_catalog)
        rounds.append({k: v for k, v in report.items() if k != "results"})
        summary = {"config": {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()
                              if k != "backend"},
                   "rounds": rounds, "policy": str(round_dir(cfg, r) / "policy.pt")}
        write_json_atomic(out / "dagger.json", summary)
        plot_rounds(rounds, out / "dagger.png")
    return summary
