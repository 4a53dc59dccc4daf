"""The paper's preprocessing (Funabashi et al., Sec. IV-A), numpy only.

Per trial, in the paper's order:

1. **Trim idle ends.** With q the joint signal (T, 16) and threshold theta (rad),
   ``s = min{t : max_j |q[t,j] - q[0,j]| > theta}`` is the first moving sample and
   ``e = max{t : max_j |q[t,j] - q[T-1,j]| > theta}`` the last one before the final
   posture; samples ``[max(s-1, 0), min(e+1, T-1)]`` are kept (one still sample either
   side). A displacement (not a speed) threshold is used so that sensor noise below theta
   never counts as motion. No sample moves more than theta -> ValueError.
2. **Attach the labels** (6 values, ``[light, heavy, hard, soft, non_slippery, slippery]``).
3. **Smooth** every channel (joints, tactile) with a centred moving average of 10 samples,
   the 5 before and the 5 after t ("5 time steps before and after the target time step")::

       y[t] = (1/10) * sum_{k=1..5} (x[t-k] + x[t+k])

   symmetric, so no phase lag; ``include_centre=True`` gives the 11-sample box
   ``(1/11) sum_{k=-5..5} x[t+k]``. Edges: the trimmed trial is padded by repeating its
   first and last sample (the hand is still there by construction of step 1), so the
   output has the input's length and y = x on constant stretches.
4. **Resample** to ``steps`` = 330 samples, linear interpolation in time on the uniform grid
   ``t_k = t_0 + k (t_end - t_0) / (steps - 1)``, k = 0..steps-1 (ends kept exactly).
5. **Target** = the joint vector ``horizon`` = 10 resampled steps ahead: sample k has input
   (tactile[k], q[k], labels) and target q[k + 10]. With ``target_edge="drop"`` the last 10
   samples (no target) are dropped: 320 samples per trial; with ``"hold"`` they target the
   final posture q[329]: 330 per trial. A trial whose ``target_ahead`` attribute is true (an
   expert's labels of visited states, :mod:`hybrid_ctrl.expert`: each already the command
   ``label_horizon`` ahead) takes its target series unshifted: sample k targets target[k].
6. **Split by trial** 70/30 (seeded permutation of the trials; ``round(0.7 n)`` trials
   train, the rest validate), so no trial has samples in both sets.

**Counts.** 80 trials give 80 x 320 = 25,600 samples (56 trials = 17,920 train, 24 = 7,680
validation) with ``drop``, 80 x 330 = 26,400 (18,480 / 7,920) with ``hold``. The paper reports
26,300 total, 18,410 train, 7,890 validation: 18,410 / 26,300 = 0.7 exactly, so its split was
by *samples*, not by trial (56 of 80 trials can give neither 18,410 = 55.8 x 330 nor
57.5 x 320), and 26,300 = 79.7 x 330 is 100 fewer than 80 x 330 — e.g. one batch of 100 (its
batch size) dropped, or the 10-step target taken over the concatenated stream and the total
cut to whole batches. A sample-wise split puts neighbouring, nearly identical samples of one
trial in both sets, which inflates validation scores; this module splits by trial.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Sequence

import numpy as np

PAPER_COUNTS = {"total": 26300, "train": 18410, "validation": 7890, "steps_per_trial": 330, "trials": 80}


@dataclass
class PreprocessConfig:
    idle_threshold: float = 0.01  # rad, joint displacement that counts as motion
    smooth_before: int = 5
    smooth_after: int = 5
    include_centre: bool = False
    steps: int = 330
    horizon: int = 10
    target_edge: str = "drop"  # drop | hold
    train_fraction: float = 0.7
    seed: int = 0
    joint_source: str = "q_measured"  # input joints
    target_source: str = "q_measured"  # target joints (the paper: the same joint signal ahead)


def config_from_settings(settings) -> "PreprocessConfig":
    """The preprocessing a checkpoint's training used: its stored ``training["preprocess"]``
    settings (a mapping, or None for the defaults); keys this version does not know are ignored."""
    known = set(PreprocessConfig.__dataclass_fields__)
    return PreprocessConfig(**{k: v for k, v in (settings or {}).items() if k in known})


@dataclass
class Samples:
    """Training arrays: n samples; ``trial[i]`` indexes ``trial_ids`` of the Split."""

    tactile: np.ndarray  # (n, N, 3)
    joints: np.ndarray  # (n, 16)
    labels: np.ndarray  # (n, 6)
    target: np.ndarray  # (n, 16)
    trial: np.ndarray  # (n,) int

    def __len__(self) -> int:
        return len(self.joints)


@dataclass
class Split:
    train: Samples
    validation: Samples
    trial_ids: List[str]
    train_trials: List[str] = field(default_factory=list)
    validation_trials: List[str] = field(default_factory=list)
    config: PreprocessConfig = field(default_factory=PreprocessConfig)
    trial_objects: List[str] = field(default_factory=list)  # object name of each of trial_ids

    def objects_of(self, samples: Samples) -> List[str]:
        """The object name of each sample of ``samples`` (this split's train or validation set):
        from ``trial_objects``, else the trial id's part before its first ``/``."""
        names = self.trial_objects or [str(i).split("/")[0] for i in self.trial_ids]
        return [names[int(k)] for k in samples.trial]


def idle_bounds(q: np.ndarray, threshold: float = 0.01) -> tuple:
    """(first, last) kept sample indices of step 1 (inclusive)."""
    q = np.asarray(q, float)
    from_start = np.abs(q - q[0]).max(axis=1) > threshold
    from_end = np.abs(q - q[-1]).max(axis=1) > threshold
    if not from_start.any():
        raise ValueError(f"no joint moves more than {threshold} rad: nothing to keep")
    s = int(np.argmax(from_start))
    e = int(len(q) - 1 - np.argmax(from_end[::-1]))
    return max(s - 1, 0), min(e + 1, len(q) - 1)


def moving_average(x: np.ndarray, before: int = 5, after: int = 5, include_centre: bool = False) -> np.ndarray:
    """Centred moving average along axis 0 (step 3), edge samples repeated as padding."""
    x = np.asarray(x, float)
    padded = np.concatenate([np.repeat(x[:1], before, 0), x, np.repeat(x[-1:], after, 0)], 0)
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(padded, 0)], 0)
    T = len(x)
    # window [t - before, t + after] in padded coordinates [t, t + before + after]
    total = c[before + after + 1: before + after + 1 + T] - c[:T]
    if include_centre:
        return total / (before + after + 1)
    return (total - x) / (before + after)


def resample(time: np.ndarray, x: np.ndarray, steps: int) -> np.ndarray:
    """x (T, ...) sampled at ``time`` -> (steps, ...) on the uniform grid of step 4."""
    time = np.asarray(time, float)
    grid = np.linspace(time[0], time[-1], steps)
    flat = np.asarray(x, float).reshape(len(time), -1)
    out = np.empty((steps, flat.shape[1]))
    for j in range(flat.shape[1]):
        out[:, j] = np.interp(grid, time, flat[:, j])
    return out.reshape((steps,) + np.shape(x)[1:])


def preprocess_trial(trial, cfg: PreprocessConfig = PreprocessConfig()) -> Dict[str, np.ndarray]:
    """Steps 1-4 on one trial (a ``demos.Trial`` or anything with the same attributes).

    Returns ``tactile`` (steps, N, 3), ``joints`` and ``target_joints`` (steps, 16),
    ``labels`` (6,), ``kept`` (first, last) raw indices."""
    q = np.asarray(getattr(trial, cfg.joint_source), float)
    a, b = idle_bounds(q, cfg.idle_threshold)
    keep = slice(a, b + 1)
    time = np.asarray(trial.time, float)[keep]
    if len(time) < 2:
        raise ValueError("fewer than 2 samples left after trimming")
    out = {}
    for name, source in (("joints", cfg.joint_source), ("target_joints", cfg.target_source),
                         ("tactile", "tactile")):
        x = np.asarray(getattr(trial, source), float)[keep]
        smooth = moving_average(x, cfg.smooth_before, cfg.smooth_after, cfg.include_centre)
        out[name] = resample(time, smooth, cfg.steps)
    out["labels"] = np.asarray(trial.labels, float)
    out["kept"] = np.array([a, b])
    # an expert's trial stores the label of each state as its commanded joints: taken unshifted
    # when that is the target; its measured joints are still a signal to look ahead along
    out["target_ahead"] = (bool(getattr(trial, "attrs", {}).get("target_ahead", False))
                           and cfg.target_source == "q_commanded")
    return out


def make_samples(processed: Sequence[Dict[str, np.ndarray]], trial_index: Sequence[int],
                 cfg: PreprocessConfig = PreprocessConfig()) -> Samples:
    """Step 5 on preprocessed trials; ``trial_index[i]`` is stored for every sample of trial i."""
    parts = {k: [] for k in ("tactile", "joints", "labels", "target", "trial")}
    h = cfg.horizon
    for p, index in zip(processed, trial_index):
        n = len(p["joints"])
        if p.get("target_ahead", False):  # the target series is already the label of each state
            rows, ahead = np.arange(n), np.arange(n)
        elif cfg.target_edge == "drop":
            rows, ahead = np.arange(n - h), np.arange(h, n)
        elif cfg.target_edge == "hold":
            rows, ahead = np.arange(n), np.minimum(np.arange(n) + h, n - 1)
        else:
            raise ValueError(f"target_edge must be 'drop' or 'hold', got {cfg.target_edge!r}")
        parts["tactile"].append(p["tactile"][rows].astype(np.float32))
        parts["joints"].append(p["joints"][rows])
        parts["labels"].append(np.repeat(p["labels"][None], len(rows), 0))
        parts["target"].append(p["target_joints"][ahead])
        parts["trial"].append(np.full(len(rows), index))
    if not processed:
        return Samples(np.zeros((0, 0, 3)), np.zeros((0, 16)), np.zeros((0, 6)), np.zeros((0, 16)),
                       np.zeros(0, int))
    return Samples(*(np.concatenate(parts[k]) for k in ("tactile", "joints", "labels", "target", "trial")))


def split_trials(n: int, fraction: float = 0.7, seed: int = 0) -> tuple:
    """Step 6: (train, validation) trial indices, disjoint, together 0..n-1, sorted."""
    order = np.random.default_rng(seed).permutation(n)
    n_train = int(round(fraction * n))
    return np.sort(order[:n_train]), np.sort(order[n_train:])


def build_split(trials: Iterable, cfg: PreprocessConfig = PreprocessConfig()) -> Split:
    """Steps 1-6 over trials (e.g. a ``demos.Demos``); trial ids from each trial's ``.id``."""
    processed, ids, objects = [], [], []
    for i, trial in enumerate(trials):
        try:
            processed.append(preprocess_trial(trial, cfg))
        except ValueError as error:
            raise ValueError(f"trial {getattr(trial, 'id', i)}: {error}") from None
        ids.append(str(getattr(trial, "id", i)))
        objects.append(str(getattr(trial, "object", None) or ids[-1].split("/")[0]))
    train, val = split_trials(len(ids), cfg.train_fraction, cfg.seed)
    return Split(make_samples([processed[i] for i in train], train, cfg),
                 make_samples([processed[i] for i in val], val, cfg),
                 ids, [ids[i] for i in train], [ids[i] for i in val], cfg, objects)


def describe_split(split: Split, file=None) -> dict:
    """Print (to ``file``, default stdout) and return the sizes next to the paper's."""
    total = len(split.train) + len(split.validation)
    sizes = {"trials": len(split.trial_ids), "train_trials": len(split.train_trials),
             "validation_trials": len(split.validation_trials), "steps_per_trial": split.config.steps,
             "total": total, "train": len(split.train), "validation": len(split.validation),
             "horizon": split.config.horizon, "target_edge": split.config.target_edge}
    print(f"{sizes['trials']} trials x {sizes['steps_per_trial']} steps, target {sizes['horizon']} steps "
          f"ahead ({sizes['target_edge']}): {total} samples = {sizes['train']} train "
          f"({sizes['train_trials']} trials) + {sizes['validation']} validation "
          f"({sizes['validation_trials']} trials); paper: {PAPER_COUNTS['total']} = "
          f"{PAPER_COUNTS['train']} + {PAPER_COUNTS['validation']}", file=file or sys.stdout)
    return sizes
