"""Training: the paper's settings (Sec. IV-B) where they fit, resumable and seeded.

``train(TrainConfig(model=..., data="demos.h5", epochs=N, out=DIR))`` or
``hybrid-ctrl train --model NAME --data demos.h5 --epochs N --out DIR``; ``model`` is any
registered name (:mod:`learned_prior.registry`), a user's model registered by a file or module
in ``TrainConfig.plugins`` (``--plugin``), imported first:

1. reads the demonstrations (``learned_prior.demos``), rebuilds their skin layout from the
   YAML stored in the file (so a user's layout needs no file of its own) and preprocesses them
   (``learned_prior.preprocess``: trim, smooth, resample to 330 steps, target 10 steps ahead,
   70/30 split *by trial*);
2. builds the model for that layout (``model_overrides`` replace config fields, e.g.
   ``{"conv": "GraphConv"}``) and calls its ``set_normalization`` with the *training* split
   (the built-in models keep the statistics in buffers, hence in every checkpoint); with
   ``init_from`` (``--init FILE``) the model is that checkpoint's instead, its weights and
   normalisation as stored (fine-tuning: the inputs keep the scale the weights were trained on);
3. trains with Adam (lr 1e-5, betas 0.9/0.999, eps 1e-8 as the paper), batch 100 (training
   and validation), shuffled by a seeded generator, on the MSE between the predicted and the
   recorded joint vector 10 steps ahead, both standardised per joint with the training
   split's statistics, ``mean(((model(t, j, l) - target) / target_std)^2)`` (a per-joint
   weighted MSE in rad; the rad RMSE is reported too);
4. after every epoch writes ``metrics.csv`` (epoch, train_loss, val_loss, val_rmse_rad,
   lr, seconds, and per validation object ``squeeze_slope:OBJECT`` and
   ``squeeze_error_rad:OBJECT``: whether the predicted squeeze in contact is the label's,
   :mod:`learned_prior.squeeze`; the summary's ``squeeze`` holds the best epoch's; TensorBoard
   scalars too when the ``tensorboard`` package is installed),
   ``last.pt`` (model, Adam state, epoch, RNG states, history) and, when the validation loss
   improved, ``best.pt``. All writes are atomic.

**Across processes** (``torchrun --nproc_per_node N``, or :func:`learned_prior.distributed.spawn`
behind ``hybrid-ctrl train --ddp N``): DistributedDataParallel, gloo on CPU and NCCL on CUDA
(one GPU per process); ``batch`` stays the *global* batch, each process training on its share
of it, so N processes take the steps one process takes (see :mod:`learned_prior.distributed`);
process 0 alone validates and writes metrics and checkpoints, which resume as any other.

``--epochs`` is the *total*: ``--resume`` loads ``DIR/last.pt`` (same model name, labels
setting and skin layout, or an error) and runs the remaining epochs, restoring the optimizer,
the RNG states and the best-so-far, so an interrupted run continues as if it had not stopped.

**An earlier run's folder.** A ``DIR`` that holds ``best.pt``, ``last.pt`` or ``metrics.csv``
is refused unless ``resume`` (continue its ``last.pt``) or ``force`` (replace it: those files
and the TensorBoard events are removed before anything else runs, so an interrupted run leaves
nothing that looks like its own). The settings are checked first (:func:`check_settings`:
epochs and batch >= 1, a finite lr > 0, ...), and a model too large for the device's memory is
refused before it is built. The summary names only files that exist (None otherwise) and holds
no NaN or inf (None instead).

**On a CPU the paper's lr does not converge in reach**: the paper trained 5,000 epochs at
lr 1e-5 on a V100, and model I's first FC layer alone makes a CPU epoch slow. For a CPU run use
gcn-compact with ``--lr 1e-3`` and tens of epochs; ``--device auto`` (the default) uses CUDA
when present.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from tqdm.auto import tqdm

from learned_prior import distributed
from learned_prior.checkpoint import (
    CheckpointError,
    check_state,
    expected_state_shapes,
    layout_info,
    load_checkpoint,
    make_checkpoint,
    read_checkpoint,
    state_shapes,
    write_checkpoint,
)
from learned_prior.demos import load_demos, trial_id
from learned_prior.models import STD_FLOOR
from learned_prior.preprocess import PreprocessConfig, Samples, Split, build_split
from learned_prior.registry import build_model, load_plugins, make_config, registered
from learned_prior.squeeze import CONTACT_FORCE, squeeze_columns, squeeze_fit
from plant.config import ConfigError, check_range
from plant.jsonio import strict, write_text_atomic
from plant.plausibility import first_implausible, load_plausibility
from plant.skin_layout import load_layout, parse_layout

CSV_FIELDS = ("epoch", "train_loss", "val_loss", "val_rmse_rad", "lr", "seconds")
RUN_FILES = ("best.pt", "last.pt", "metrics.csv")  # what makes a folder an earlier run's
MAX_SEED = 2**32 - 1


@dataclass
class TrainConfig:
    model: str = "gcn-compact"
    data: Optional[object] = None  # a demos.h5 path, or a list of them (pooled)
    out: str = "runs/train"
    epochs: int = 10
    lr: float = 1e-5
    batch: int = 100
    betas: Tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    use_labels: bool = True
    seed: int = 0
    resume: bool = False
    force: bool = False  # replace an earlier run's files in ``out`` (not with ``resume``)
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    progress: bool = True
    tensorboard: bool = True
    threads: Optional[int] = None  # torch.set_num_threads
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    model_overrides: Dict[str, object] = field(default_factory=dict)  # config fields, e.g. {"fc": (64,)}
    plugins: List[str] = field(default_factory=list)  # files or modules imported first (registering models)
    # a checkpoint the run starts from (fine-tuning): its model, weights and input/target
    # normalisation are kept (``model`` and ``model_overrides`` are then not read)
    init_from: str = ""
    # a sample in contact (skin total > learned_prior.squeeze.CONTACT_FORCE) weighs this many
    # times one out of contact in the loss (1: the plain mean)
    contact_weight: float = 1.0

    def settings(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        d["model_overrides"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.model_overrides.items()}
        return d


def _integer(value, name: str, low: int, high: Optional[int] = None) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low or \
            (high is not None and value > high):
        span = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ConfigError("train", name, f"expected an integer {span}, got {value!r}")


def check_settings(cfg: TrainConfig) -> None:
    """ConfigError ``train: KEY: problem (got VALUE)`` for a setting no run can use."""
    _integer(cfg.epochs, "epochs", 1)
    _integer(cfg.batch, "batch", 1)
    _integer(cfg.seed, "seed", 0, MAX_SEED)
    if cfg.threads is not None:
        _integer(cfg.threads, "threads", 1, 4096)
    check_range(cfg.lr, 0.0, math.inf, "train", "lr", low_open=True)
    check_range(cfg.contact_weight, 1.0, 1000.0, "train", "contact_weight")
    check_range(cfg.eps, 0.0, 1.0, "train", "eps", low_open=True)
    if len(cfg.betas) != 2:
        raise ConfigError("train", "betas", f"expected two numbers in [0, 1), got {cfg.betas!r}")
    for i, beta in enumerate(cfg.betas):
        if check_range(beta, 0.0, 1.0, "train", f"betas[{i}]") >= 1.0:
            raise ConfigError("train", f"betas[{i}]", f"expected a number in [0, 1), got {beta!r}")
    if cfg.resume and cfg.force:
        raise ConfigError("train", "force", "--resume continues the earlier run and --force replaces it: give one")


def claim_run_dir(out: Path, resume: bool = False, force: bool = False) -> Path:
    """Make ``out`` this run's folder (see the module docstring): refuse an earlier run's files
    unless ``resume`` (with its ``last.pt``) or ``force`` (remove them first)."""
    if out.exists() and not out.is_dir():
        raise ConfigError("train", "--out", f"expected a folder, got the file {str(out)!r}")
    earlier = [name for name in RUN_FILES if (out / name).exists()]
    if force:
        for name in earlier:
            (out / name).unlink()
        for events in (out / "tensorboard").glob("events.out.tfevents.*"):
            events.unlink()
    elif resume and not (out / "last.pt").exists() and "best.pt" in earlier:
        raise ConfigError("train", "--out", f"{str(out)!r} holds an earlier run's best.pt but no last.pt to "
                                            f"continue: pass --force to replace it, or choose another folder")
    elif earlier and not resume:
        raise ConfigError("train", "--out", f"{str(out)!r} holds an earlier run's {', '.join(earlier)}: pass "
                                            f"--resume to continue it, --force to replace it, or choose another "
                                            f"folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def check_model_fits(cfg: TrainConfig, layout, device: torch.device) -> None:
    """ConfigError unless the model's fp32 weights, gradients and Adam moments (4 copies) fit
    the device's memory; sized on the ``meta`` device, nothing allocated."""
    shapes = expected_state_shapes(make_config(cfg.model, layout.num_taxels, cfg.use_labels, **cfg.model_overrides))
    if shapes is None:  # a model that cannot be sized without building it
        return
    values = sum(math.prod(shape) for shape in shapes.values())
    if device.type == "cuda":
        memory = torch.cuda.get_device_properties(device).total_memory
    else:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if 4 * 4 * values > memory:
        fields = ", ".join(f"{k}={v!r}" for k, v in cfg.model_overrides.items())
        raise ConfigError("train", "model", f"{cfg.model}{f' with {fields}' if fields else ''} holds {values:.3g} "
                                            f"values ({4 * values / 1e9:.3g} GB in fp32; training needs about 4 "
                                            f"times that), more than the {memory / 1e9:.3g} GB of {device}")


def check_resumable(ckpt: dict, path: Path, model: torch.nn.Module) -> None:
    """CheckpointError naming ``path`` unless ``ckpt`` holds what resuming ``model`` needs: the
    same config, weights of its shapes, the optimizer and RNG states and an epoch."""
    config = model.config.to_dict() if hasattr(model.config, "to_dict") else dataclasses.asdict(model.config)
    saved = ckpt["model"]
    differs = [k for k in config if k != "description" and _plain_value(saved.get(k)) != _plain_value(config[k])]
    if differs:
        k = differs[0]
        raise CheckpointError(f"{path}: cannot resume: it holds {k} {saved.get(k)!r} (requested {config[k]!r})")
    check_state(ckpt["state_dict"], state_shapes(model), path, model.config.name)
    for key, kind in (("optimizer", dict), ("rng", dict), ("epoch", int)):
        if not isinstance(ckpt.get(key), kind) or isinstance(ckpt.get(key), bool):
            raise CheckpointError(f"{path}: cannot resume: {key} is {_short(ckpt.get(key))}, expected a "
                                  f"{kind.__name__} (a best.pt holds no optimizer state: resume from last.pt)")


def _plain_value(value):
    return [_plain_value(v) for v in value] if isinstance(value, (list, tuple)) else value


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:60] + "..."


def _existing(path: Path) -> Optional[str]:
    return str(path) if path.is_file() else None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available to this torch build")
    return device


def layout_from_demos(demos):
    """The skin layout of a demo file, rebuilt from its stored YAML (fingerprint checked)."""
    header = demos.header
    if header.layout_yaml:
        layout = parse_layout(header.layout_yaml, f"{demos.path}:/layout/yaml")
    else:
        layout = load_layout(header.layout_name, check_surface=False)
    if layout.fingerprint != header.layout_fingerprint:
        raise ValueError(f"{demos.path}: stored layout {header.layout_name!r} has fingerprint {layout.fingerprint}, "
                         f"the file says {header.layout_fingerprint}")
    return layout


POOL_STRIDE = 1000  # pooled files: slot k of file i becomes slot k + POOL_STRIDE * i


def load_split(data, preprocess: PreprocessConfig = PreprocessConfig()) -> Tuple[Split, object]:
    """(preprocessed split, skin layout) of a demo file, or of several (a list of paths).

    Several files must share the skin layout (fingerprint). They are pooled as one merged file
    would be read: file i's trial ``object/k`` becomes ``object/(k + 1000 i)`` (so equal ids
    from different files stay apart) and the trials are ordered by id, as a file lists them;
    then the split by trial runs on the pool."""
    paths = [data] if isinstance(data, (str, Path)) else list(data)
    if not paths:
        raise ValueError("no data: give at least one demos.h5")
    files = [load_demos(p) for p in paths]
    layout = layout_from_demos(files[0])
    for demos in files[1:]:
        if demos.header.layout_fingerprint != layout.fingerprint:
            raise ValueError(f"{demos.path}: skin layout {demos.header.layout_name!r} "
                             f"({demos.header.layout_fingerprint}) differs from {files[0].path}'s "
                             f"{layout.name!r} ({layout.fingerprint}); pooled files need one layout")
    if len(files) == 1:
        return build_split(files[0], preprocess), layout
    pooled = []
    for i, demos in enumerate(files):
        for t in demos:
            obj, _, slot = t.id.rpartition("/")
            if not slot.isdigit() or int(slot) >= POOL_STRIDE:
                raise ValueError(f"{demos.path}: trial {t.id!r}: pooling needs ids object/k with k < {POOL_STRIDE}")
            pooled.append(dataclasses.replace(t, id=trial_id(obj, int(slot) + POOL_STRIDE * i),
                                              attrs={**t.attrs, "pooled_from": str(demos.path)}))
    pooled.sort(key=lambda t: t.id)
    return build_split(pooled, preprocess), layout


class _Tensors:
    """A Samples set as float32 tensors on a device."""

    def __init__(self, samples: Samples, device):
        self.tactile = torch.as_tensor(np.asarray(samples.tactile), dtype=torch.float32, device=device)
        self.joints = torch.as_tensor(np.asarray(samples.joints), dtype=torch.float32, device=device)
        self.labels = torch.as_tensor(np.asarray(samples.labels), dtype=torch.float32, device=device)
        self.target = torch.as_tensor(np.asarray(samples.target), dtype=torch.float32, device=device)

    def __len__(self) -> int:
        return len(self.joints)

    def batch(self, index):
        return self.tactile[index], self.joints[index], self.labels[index], self.target[index]


class _Loss:
    """The normalised MSE ``mean(w_i ((pred - target) / std)^2)`` with the training split's
    floored per-joint target std and per-sample weights ``w_i = c / mean(c)`` over the training
    split, ``c = contact_weight`` for a sample in contact (skin total over
    :data:`learned_prior.squeeze.CONTACT_FORCE`) and 1 otherwise (all 1: the plain mean); the
    RMSE in rad beside it (unweighted)."""

    def __init__(self, train: "_Tensors", contact_weight: float = 1.0):
        std = train.target.double().std(0, unbiased=False).clamp_min(STD_FLOOR["target"])
        self.std = std.to(train.target.dtype)
        self.contact_weight = float(contact_weight)
        self.scale = 1.0
        if self.contact_weight != 1.0 and len(train):
            self.scale = 1.0 / float(self._raw_weights(train.tactile).mean())

    def _raw_weights(self, tactile: torch.Tensor) -> torch.Tensor:
        contact = torch.linalg.vector_norm(tactile, dim=2).sum(1) > CONTACT_FORCE
        return 1.0 + (self.contact_weight - 1.0) * contact.to(tactile.dtype)

    def __call__(self, model, tactile, joints, labels, target, weight: Optional[float] = None) -> torch.Tensor:
        """The mean; with a ``weight`` (one DDP process's share), ``weight * sum / joints``."""
        squared = ((model(tactile, joints, labels) - target) / self.std) ** 2
        if self.contact_weight != 1.0:
            squared = squared * (self.scale * self._raw_weights(tactile))[:, None]
        return torch.mean(squared) if weight is None else torch.sum(squared) * (weight / squared.shape[1])

    @torch.inference_mode()
    def evaluate(self, model, data: _Tensors, batch: int = 100) -> Tuple[float, float, np.ndarray]:
        """(normalised MSE, RMSE in rad, the predictions (n, 16)) over ``data``, in batches."""
        model.eval()
        total, sq_rad, n = 0.0, 0.0, len(data)
        predictions = []
        for start in range(0, n, batch):
            t, j, l, y = data.batch(slice(start, start + batch))
            prediction = model(t, j, l)
            error = prediction - y
            total += float(torch.sum((error / self.std) ** 2))
            sq_rad += float(torch.sum(error ** 2))
            predictions.append(prediction.detach().cpu().numpy())
        count = max(n, 1) * data.target.shape[1]
        return total / count, math.sqrt(sq_rad / count), (np.concatenate(predictions) if predictions
                                                          else np.zeros((0, data.target.shape[1])))


def _rng_state(generator: torch.Generator) -> dict:
    state = {"torch": torch.get_rng_state(), "shuffle": generator.get_state(),
             "python": torch.tensor(list(random.getstate()[1]), dtype=torch.int64)}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _restore_rng(state: dict, generator: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    generator.set_state(state["shuffle"])
    random.setstate((3, tuple(int(x) for x in state["python"].tolist()), None))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _write_csv(path: Path, rows: List[dict], fields: Sequence[str] = CSV_FIELDS) -> None:
    """Write the log atomically (:func:`plant.jsonio.write_text_atomic`)."""
    handle = io.StringIO(newline="")
    writer = csv.DictWriter(handle, fieldnames=list(fields))
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k) for k in fields})
    write_text_atomic(path, handle.getvalue())


def _tensorboard(out: Path, enabled: bool):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # the tensorboard package is optional
        return None
    return SummaryWriter(str(out / "tensorboard"))


def check_normalization(stats, source: str, bounds=None) -> None:
    """Refuse normalisation statistics (``model.normalization()``: tactile, joints and target
    mean and std) that are not finite or that no hand produces (``plant/data/plausibility.yaml``:
    taxel forces, joint limits plus the margin); :class:`ConfigError` names the statistic, the
    index and the value (a demonstrations file with tactile values of 1e30 stops here)."""
    b = bounds or load_plausibility()
    reach = np.maximum(np.abs(b.q_low), np.abs(b.q_high))
    span = b.q_high - b.q_low
    limits = {"tactile_mean": (-b.taxel_force_max, b.taxel_force_max, "N"),
              "tactile_std": (0.0, b.taxel_force_max, "N"),
              "joints_mean": (b.q_low, b.q_high, "rad"), "joints_std": (0.0, span, "rad"),
              "target_mean": (-reach, reach, "rad"), "target_std": (0.0, span, "rad")}
    for name, (low, high, unit) in limits.items():
        if name not in stats:
            continue
        values = np.asarray(torch.as_tensor(stats[name]).detach().cpu().double())
        hit = first_implausible(values, low, high)
        if hit:
            index, value = hit
            lo = np.broadcast_to(low, values.shape)[tuple(index)]
            hi = np.broadcast_to(high, values.shape)[tuple(index)]
            raise ConfigError(source, f"normalization.{name}{index}",
                              f"{value:.4g} is not finite or outside [{lo:.4g}, {hi:.4g}] {unit} "
                              f"({Path(b.source).name}); the training data hold implausible values")


def _data_statistics(data) -> dict:
    """Mean and std of the training tensors, as a model's normalisation would take them (any
    registered model, whether or not it keeps a normalisation of its own)."""
    return {f"{name}_{stat}": getattr(getattr(data, name).double(), stat)(0)
            for name in ("tactile", "joints", "target") for stat in ("mean", "std")}


def initial_model(cfg: TrainConfig, layout) -> Tuple[torch.nn.Module, TrainConfig]:
    """The model of ``cfg.init_from`` (weights and normalisation as stored) in training mode, and
    ``cfg`` with ``model`` set to its name; CheckpointError when it was trained with another
    label use or for another skin layout than the data's."""
    model, ckpt = load_checkpoint(cfg.init_from, layout)
    if bool(ckpt["model"]["use_labels"]) != cfg.use_labels:
        raise CheckpointError(f"{cfg.init_from}: use_labels {ckpt['model']['use_labels']} "
                              f"(requested {cfg.use_labels})")
    return model.train(), dataclasses.replace(cfg, model=ckpt["model"]["name"])


def train(cfg: TrainConfig, split: Optional[Split] = None, layout=None, log=print) -> dict:
    """Train (or resume) per ``cfg``; ``split`` and ``layout`` replace reading ``cfg.data``.

    Returns a summary: best_val, best_epoch, epochs_run, last_epoch, paths (None: not written),
    sizes; strict (no NaN or inf)."""
    check_settings(cfg)
    load_plugins(cfg.plugins)
    if not cfg.init_from:  # fine-tuning: the model is the checkpoint's (initial_model)
        registered(cfg.model)  # KeyError naming the registered models
    ddp = distributed.from_environment()
    device = distributed.device_for(resolve_device(cfg.device), ddp)
    # process 0 owns the folder (and reports for the group); the others write nothing
    out = claim_run_dir(Path(cfg.out), cfg.resume, cfg.force) if ddp.main else Path(cfg.out)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    if not ddp.main:
        log = lambda *args, **kwargs: None  # noqa: E731
    if split is None:
        if cfg.data is None:
            raise ValueError("no data: give TrainConfig.data (a demos.h5, or a list of them) or a split")
        split, file_layout = load_split(cfg.data, cfg.preprocess)
        layout = layout or file_layout
    if layout is None:
        raise ValueError("a split needs its skin layout")
    if len(split.train) == 0:
        raise ValueError("the training split is empty (too few trials?)")
    if split.train.tactile.shape[1] != layout.num_taxels:
        raise ValueError(f"data has {split.train.tactile.shape[1]} taxels, layout {layout.name} has "
                         f"{layout.num_taxels}")

    random.seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    torch.manual_seed(cfg.seed)
    generator = torch.Generator().manual_seed(cfg.seed)
    train_set, val_set = _Tensors(split.train, device), _Tensors(split.validation, device)
    if cfg.init_from:
        model, cfg = initial_model(cfg, layout)
    else:
        check_model_fits(cfg, layout, device)
        model = build_model(cfg.model, layout, cfg.use_labels, **cfg.model_overrides)
        model.set_normalization(train_set.tactile.cpu(), train_set.joints.cpu(), train_set.target.cpu())
    check_normalization(_data_statistics(train_set) if not cfg.init_from or not hasattr(model, "normalization")
                        else model.normalization(), str(cfg.init_from or cfg.data or "training data"))
    model.to(device)
    loss_of = _Loss(train_set, cfg.contact_weight)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), eps=cfg.eps)

    settings = cfg.settings()
    settings.update(train_trials=list(split.train_trials), validation_trials=list(split.validation_trials),
                    train_samples=len(split.train), validation_samples=len(split.validation),
                    device=str(device), processes=ddp.world)
    history: List[dict] = []
    start, best_val, best_epoch = 1, math.inf, 0
    last_path, best_path, csv_path = out / "last.pt", out / "best.pt", out / "metrics.csv"
    if cfg.resume and last_path.is_file():
        ckpt = read_checkpoint(last_path)
        saved = ckpt["model"]
        problems = []
        if saved["name"] != cfg.model:
            problems.append(f"model {saved['name']!r} (requested {cfg.model!r})")
        if bool(saved["use_labels"]) != cfg.use_labels:
            problems.append(f"use_labels {saved['use_labels']} (requested {cfg.use_labels})")
        if ckpt["layout"]["fingerprint"] != layout.fingerprint:
            problems.append(f"skin layout {ckpt['layout']['name']!r} fingerprint {ckpt['layout']['fingerprint']} "
                            f"(data: {layout.name!r} {layout.fingerprint})")
        saved_trials = (ckpt.get("training") or {}).get("train_trials")
        if saved_trials is not None and list(saved_trials) != list(split.train_trials):
            problems.append("another train/validation split (other data or --seed?)")
        if problems:
            raise CheckpointError(f"{last_path}: cannot resume: it holds " + "; ".join(problems))
        check_resumable(ckpt, last_path, model)
        model.load_state_dict(ckpt["state_dict"])
        optimizer.load_state_dict(ckpt["optimizer"])
        for group in optimizer.param_groups:  # an explicit --lr on resume wins
            group["lr"] = cfg.lr
        _restore_rng(ckpt["rng"], generator)
        history = list(ckpt.get("history") or [])
        start = int(ckpt["epoch"]) + 1
        best_val = float(ckpt["best_val"]) if ckpt.get("best_val") is not None else math.inf
        best_epoch = int(ckpt.get("best_epoch") or 0)
        log(f"resuming {cfg.model} from {last_path} after epoch {start - 1} (best val {best_val:.6g} "
            f"at epoch {best_epoch})")
    elif cfg.resume:
        log(f"--resume: no {last_path} yet, starting from scratch")
    val_objects = split.objects_of(split.validation)
    squeeze_objects = sorted(set(val_objects))
    fields = list(CSV_FIELDS) + [f"squeeze_{k}:{name}" for name in squeeze_objects for k in ("slope", "error_rad")]
    best_squeeze = {}
    if ddp.main:
        _write_csv(csv_path, history, fields)  # the checkpoint's history is authoritative on resume
    writer = _tensorboard(out, cfg.tensorboard and ddp.main)
    if not len(val_set):
        log("warning: the validation split is empty; best.pt follows the training loss")

    n = len(train_set)
    batches = math.ceil(n / cfg.batch)
    epochs_run = 0
    distributed.join(ddp, device)
    net = distributed.wrap(model, ddp, device)  # model itself in one process
    finished = False
    try:
        for epoch in range(start, cfg.epochs + 1):
            began = time.perf_counter()
            model.train()
            order = torch.randperm(n, generator=generator).to(device)
            running = 0.0
            bar = tqdm(range(batches), desc=f"epoch {epoch}/{cfg.epochs}", leave=False,
                       disable=not (cfg.progress and ddp.main), file=sys.stderr)
            for b in bar:
                batch = order[b * cfg.batch:(b + 1) * cfg.batch]
                index, weight = distributed.share(batch, ddp)
                loss = loss_of(net, *train_set.batch(index), weight=weight)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                value = float(loss.detach())
                running += value * len(batch) / ddp.world  # this process's part of the batch's loss sum
                bar.set_postfix(loss=f"{value:.4g}")
            bar.close()
            train_loss = distributed.total(running, ddp, device) / n
            if not ddp.main:
                epochs_run += 1
                continue
            squeeze = {}
            if len(val_set):
                val_loss, val_rmse, prediction = loss_of.evaluate(model, val_set, cfg.batch)
                squeeze = squeeze_fit(prediction, split.validation.joints, split.validation.target,
                                      split.validation.tactile, val_objects)
            else:
                val_loss, val_rmse = train_loss, math.nan
            row = {"epoch": epoch, "train_loss": train_loss, "val_loss": val_loss, "val_rmse_rad": val_rmse,
                   "lr": optimizer.param_groups[0]["lr"], "seconds": round(time.perf_counter() - began, 3),
                   **squeeze_columns(squeeze, squeeze_objects)}
            history.append(row)
            improved = val_loss < best_val
            if improved:
                best_val, best_epoch, best_squeeze = val_loss, epoch, squeeze
            progress = dict(epoch=epoch, best_val=best_val, best_epoch=best_epoch, history=history)
            if improved:
                write_checkpoint(best_path, make_checkpoint(model, layout, settings, **progress))
            write_checkpoint(last_path, make_checkpoint(model, layout, settings, optimizer=optimizer.state_dict(),
                                                        rng=_rng_state(generator), **progress))
            with open(csv_path, "a", newline="") as handle:
                csv.DictWriter(handle, fieldnames=fields).writerow(row)
            if writer is not None:
                for key in ("train_loss", "val_loss", "val_rmse_rad"):
                    writer.add_scalar(key, row[key], epoch)
                writer.flush()
            epochs_run += 1
            if cfg.progress:
                slopes = [v["slope"] for v in squeeze.values()]
                said = f", squeeze slope {min(slopes):.2f}-{max(slopes):.2f}" if slopes else ""
                log(f"epoch {epoch}/{cfg.epochs}: train {train_loss:.6g} val {val_loss:.6g} "
                    f"(rmse {val_rmse:.4g} rad{said}){' *' if improved else ''} [{row['seconds']:.1f} s]")
        finished = True
    finally:
        if writer is not None:
            writer.close()
        net = None  # the DDP wrapper goes before the process group it holds
        distributed.leave(ddp, finished)
    return strict({"model": cfg.model, "processes": ddp.world, "use_labels": cfg.use_labels,
                   "layout": layout_info(layout), "parameters": sum(p.numel() for p in model.parameters()),
                   "device": str(device), "epochs_run": epochs_run, "last_epoch": start - 1 + epochs_run,
                   "best_val": best_val, "best_epoch": best_epoch or None, "train_samples": len(split.train),
                   "validation_samples": len(split.validation), "squeeze": best_squeeze or None,
                   "best": _existing(best_path),
                   "last": _existing(last_path), "metrics": _existing(csv_path)})
