"""The experiments' shared demonstrations and trained checkpoints, made once and cached.

:func:`demonstrations` collects the state-feedback expert's demonstrations of the 8 training
objects (``sims/expert.yaml``; :func:`hybrid_ctrl.demos.collect.collect`, which resumes an
interrupted collection) into ``<out>/data/demos.h5``: 10 successful trials per object as the
paper's 8 objects x 10 trials, 17 s each as the paper's recordings, pose seed
:data:`DEMO_SEED` (no experiment's trial seed). :func:`trained_checkpoint` trains a model on
them into ``<out>/models/<model>[-no-labels]/best.pt`` with one recipe for every model
(:data:`EPOCHS`, :data:`LR`, :data:`TARGET`, :data:`SEED`: the settings of ``docs/policy.md``
that train on a CPU), resuming ``last.pt`` after an interrupt and skipping a finished run whose
recipe (settings and data) is unchanged. A ``--quick`` run uses its own files
(``data/demos-quick.h5``, ``models-quick/``: :data:`DEMO_TRIALS` and :data:`EPOCHS` quick), so
quick and full runs into one folder never replace each other's.

**CPU heads.** The paper's models I-III put an 8000-wide FC layer on 384 x 112 node features
(43,030 x 8,000 = 344 M weights; 352 M parameters in all): no CPU trains that in minutes. Here
they keep the paper's graph layers with the FC head of :data:`OVERRIDES` (500-120-50, 21.6 M
parameters for model I); model IV (the MLP) and gcn-compact are at their registered sizes.
:func:`model_title` names each as the tables show it.

Each finished run writes ``training.json`` beside ``best.pt``: the recipe, train's summary, the
summed epoch times (training and validation, over every resume) and the wall time of the call
that finished it. ``last.pt`` (weights plus Adam state, 3 times ``best.pt``) is removed then.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Dict, Optional, Tuple

from hybrid_ctrl.experiments.base import ExperimentRun
from hybrid_ctrl.parallel import as_backend
from plant.jsonio import strict, write_json_atomic
from sims import scenario_path as sims_path

DEMO_OBJECTS = "train"  # the catalog's 8 training objects
DEMO_TRIALS = (1, 10)  # successful trials per object: (quick, full); the paper: 10
DEMO_DURATION = 17.0  # s per recorded trial, as the paper's
DEMO_SEED = 0  # pose seed of the demonstrations (collect's default; no experiment's trial seed)
DEMO_MAX_ATTEMPTS = 3
DEMO_KEEP_FAILED = False  # tests set it: a short episode never succeeds

EPOCHS = (1, 8)  # (quick, full)
LR = 1e-3  # the paper's 1e-5 needs thousands of GPU epochs (docs/policy.md)
TARGET = "q_commanded"  # the expert's commanded targets: they hold the squeeze
SEED = 0  # weights, shuffling and the train/validation split
CPU_HEAD = (500, 120, 50)
OVERRIDES: Dict[str, dict] = {"model-i": {"fc": CPU_HEAD}, "model-ii": {"fc": CPU_HEAD},
                              "model-iii": {"fc": CPU_HEAD}}
PAPER_NAMES = {"model-i": "Model I", "model-ii": "Model II", "model-iii": "Model III", "model-iv": "Model IV"}
INFO_FILE = "training.json"


def _suffix(run: ExperimentRun) -> str:
    return "-quick" if run.quick else ""


def demos_path(run: ExperimentRun) -> Path:
    return Path(run.out) / "data" / f"demos{_suffix(run)}.h5"


def model_folder(run: ExperimentRun, model: str, use_labels: bool = True, tag: str = "") -> Path:
    return Path(run.out) / f"models{_suffix(run)}" / f"{model}{'' if use_labels else '-no-labels'}{tag}"


def model_title(model: str, use_labels: bool = True) -> str:
    """How a table names ``model``: the paper's name and the head where it is not the paper's,
    e.g. ``Model I (CPU head: FC 500-120-50)``."""
    name = PAPER_NAMES.get(model, model)
    fc = OVERRIDES.get(model, {}).get("fc")
    if fc:
        head = f" (CPU head: FC {'-'.join(str(w) for w in fc)})"
    else:
        head = " (paper size)" if model in PAPER_NAMES else ""
    return name + head + ("" if use_labels else ", no labels")


def _collect_config(run: ExperimentRun, out: Path):
    from hybrid_ctrl.demos.collect import CollectConfig

    return CollectConfig(out=out, objects=DEMO_OBJECTS, trials=run.size(*DEMO_TRIALS),
                         backend=as_backend(run.backend), scenario=str(sims_path("expert")), controller="expert",
                         seed=DEMO_SEED, duration=DEMO_DURATION, max_attempts=DEMO_MAX_ATTEMPTS,
                         keep_failed=DEMO_KEEP_FAILED, progress=run.progress)


def demonstrations(run: ExperimentRun) -> Path:
    """The expert's demonstrations of the training objects (see the module docstring), collected
    once: a file whose manifest (``demos.json``) shows this collection finished is reused as is
    (slots that never succeeded are not tried again); otherwise collect runs the missing slots."""
    from hybrid_ctrl.demos.collect import base_scenario, collect, collection_key
    from learned_prior.demos import complete_ids

    out = demos_path(run)
    cfg = _collect_config(run, out)
    key = {"collection_key": collection_key(base_scenario(cfg)), "objects": cfg.objects, "trials": cfg.trials,
           "max_attempts": cfg.max_attempts, "keep_failed": cfg.keep_failed}
    manifest = out.with_suffix(".json")
    if out.is_file() and manifest.is_file():
        done = json.loads(manifest.read_text())
        if done.get("key") == key and done.get("trials") == complete_ids(out):
            return out
    out.parent.mkdir(parents=True, exist_ok=True)
    began = time.time()
    result = collect(cfg)
    write_json_atomic(manifest, strict({"key": key, "trials": complete_ids(out), "failed": result.failed,
                                        "episodes": result.episodes, "wall_s": round(time.time() - began, 1)}),
                      indent=1)
    if result.failed:
        print(f"demonstrations: {len(result.failed)} slot(s) without a successful trial: "
              f"{', '.join(result.failed)}", file=sys.stderr)
    return out


def train_config(run: ExperimentRun, model: str, use_labels: bool, data: Path, out: Path):
    """The one recipe every model is trained with (``resume``/``force`` set by the caller)."""
    from learned_prior.preprocess import PreprocessConfig
    from learned_prior.train import TrainConfig

    return TrainConfig(model=model, data=str(data), out=str(out), epochs=run.size(*EPOCHS), lr=LR,
                       use_labels=use_labels, seed=SEED, progress=run.progress, tensorboard=False,
                       preprocess=PreprocessConfig(seed=SEED, target_source=TARGET),
                       model_overrides=dict(OVERRIDES.get(model, {})))


def _recipe(cfg, data: Path) -> dict:
    from learned_prior.demos import complete_ids

    settings = cfg.settings()
    for key in ("out", "data", "resume", "force", "progress", "tensorboard", "threads", "device"):
        settings.pop(key, None)
    return strict({**settings, "data_trials": complete_ids(data),
                   "data_manifest": json.loads(data.with_suffix(".json").read_text()).get("key")
                   if data.with_suffix(".json").is_file() else None})


def epoch_seconds(folder: Path) -> Tuple[float, int]:
    """(summed per-epoch seconds, epochs) of ``folder/metrics.csv`` (0, 0 without one)."""
    path = Path(folder) / "metrics.csv"
    if not path.is_file():
        return 0.0, 0
    with open(path, newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r.get("seconds")]
    return sum(float(r["seconds"]) for r in rows), len(rows)


def training_info(run: ExperimentRun, model: str, use_labels: bool = True) -> Optional[dict]:
    """The ``training.json`` of a finished :func:`trained_checkpoint` run (None before)."""
    path = model_folder(run, model, use_labels) / INFO_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def trained_checkpoint(run: ExperimentRun, model: str, use_labels: bool = True) -> Path:
    """``best.pt`` of ``model`` trained on :func:`demonstrations` by the shared recipe (see the
    module docstring): reused when finished with the same recipe, resumed from ``last.pt`` when
    interrupted, trained from scratch otherwise (an earlier recipe's files replaced)."""
    from learned_prior.checkpoint import CheckpointError
    from learned_prior.train import train

    data = demonstrations(run)
    folder = model_folder(run, model, use_labels)
    cfg = train_config(run, model, use_labels, data, folder)
    recipe = _recipe(cfg, data)
    best, info_path = folder / "best.pt", folder / INFO_FILE
    if best.is_file() and info_path.is_file() and json.loads(info_path.read_text()).get("recipe") == recipe:
        return best
    began = time.time()
    resume = (folder / "last.pt").is_file() and not info_path.is_file()  # an interrupted run of this recipe
    cfg.resume, cfg.force = resume, not resume
    log = print if run.progress else (lambda *args, **kwargs: None)
    log(f"training {model_title(model, use_labels)} on {data} ({cfg.epochs} epochs) into {folder}")
    try:
        summary = train(cfg, log=log)
    except CheckpointError as error:  # last.pt of another recipe (other data, model or settings)
        log(f"{error}: training from scratch")
        cfg.resume, cfg.force = False, True
        summary = train(cfg, log=log)
    seconds, epochs = epoch_seconds(folder)
    info = strict({"model": model, "use_labels": use_labels, "title": model_title(model, use_labels),
                   "recipe": recipe, "summary": summary, "epoch_seconds": round(seconds, 1), "epochs": epochs,
                   "wall_s": round(time.time() - began, 1), "resumed": resume})
    write_json_atomic(info_path, info, indent=1)
    (folder / "last.pt").unlink(missing_ok=True)
    return best


def untrained_checkpoint(run: ExperimentRun, model: str, use_labels: bool = True) -> Path:
    """``model`` as :func:`trained_checkpoint` initialises it (the same seed, overrides and
    training-split normalisation), before any step: ``<out>/models/<model>-untrained/best.pt``
    (the paper's "before training", Sec. V-B). Rebuilt when the recipe changed."""
    import torch

    from learned_prior.checkpoint import make_checkpoint, write_checkpoint
    from learned_prior.registry import build_model
    from learned_prior.train import load_split

    data = demonstrations(run)
    folder = model_folder(run, model, use_labels, tag="-untrained")
    cfg = train_config(run, model, use_labels, data, folder)
    recipe = _recipe(cfg, data)
    path, info_path = folder / "best.pt", folder / INFO_FILE
    if path.is_file() and info_path.is_file() and json.loads(info_path.read_text()).get("recipe") == recipe:
        return path
    split, layout = load_split(data, cfg.preprocess)
    torch.manual_seed(cfg.seed)  # as train() seeds before it builds the model
    net = build_model(model, layout, use_labels, **cfg.model_overrides)
    net.set_normalization(*(torch.as_tensor(getattr(split.train, k), dtype=torch.float32)
                            for k in ("tactile", "joints", "target")))
    settings = cfg.settings()
    settings.update(train_trials=list(split.train_trials), validation_trials=list(split.validation_trials))
    write_checkpoint(path, make_checkpoint(net, layout, settings, epoch=0))
    write_json_atomic(info_path, strict({"model": model, "use_labels": use_labels, "recipe": recipe,
                                         "title": model_title(model, use_labels) + ", untrained"}), indent=1)
    return path
