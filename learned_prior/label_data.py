"""Touch samples for the label estimator, cut from recorded trials (:mod:`learned_prior.demos`).

A trial contributes the ticks :math:`i_0 + \\operatorname{round}(e \\cdot r)` for the elapsed
times :math:`e` of a grid (default 0 .. 0.28 s in 0.02 s steps, where the window still holds
frames from before the contact and a latch must not come too soon, then 0.3 .. 1.5 s in 0.05 s
steps; :math:`r` the recording rate, 100 Hz, equal to the control rate), :math:`i_0` its first-contact tick
(:func:`first_contact`); a trial that never touches contributes nothing. A sample is the window
of :mod:`learned_prior.label_estimator` ending at that tick, the global features and the
trial's true (heavy, soft, slippery). The windows are gathered from each trial's tactile array
when a batch is asked for, so memory holds every trial once, not every window.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, List, Optional, Sequence

import numpy as np
import torch

from learned_prior.label_estimator import EstimatorConfig, global_features, true_properties

ELAPSED_GRID = tuple(np.round(np.concatenate([np.arange(0.0, 0.3, 0.02), np.arange(0.3, 1.5001, 0.05)]), 3))


def first_contact(tactile: np.ndarray, contact_force: float) -> Optional[int]:
    """The first tick whose total normal force (sum of the positive normals) reaches
    ``contact_force``; None if none does. ``tactile``: (T, N, 3)."""
    total = np.clip(tactile[:, :, 2], 0.0, None).sum(axis=1)
    hits = np.flatnonzero(total >= contact_force)
    return int(hits[0]) if hits.size else None


def window_ticks(tick: int, config: EstimatorConfig) -> np.ndarray:
    """Ticks of the window ending at ``tick``, oldest first, clipped at 0 (:math:`F` values)."""
    ticks = tick - config.stride * np.arange(config.frames - 1, -1, -1)
    return np.clip(ticks, 0, None)


@dataclass
class TouchTrial:
    id: str
    object: str
    tactile: np.ndarray  # (T, N, 3) float32
    q: np.ndarray  # (T, 16)
    properties: np.ndarray  # (3,) 0/1
    contact: int  # first-contact tick
    rate: float = 100.0
    lift: Optional[int] = None  # lift-off tick (the object 3 mm above its start; None: never, or no pose)


@dataclass
class TouchSamples:
    """Samples (trial index, tick, elapsed) over ``trials``; :meth:`batch` builds tensors."""

    config: EstimatorConfig
    trials: List[TouchTrial]
    trial: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    tick: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    elapsed: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return int(self.trial.size)

    def batch(self, index: Sequence[int]):
        """(window (B, F, N, 3), globals (B, G), targets (B, 3)) as float32 tensors."""
        index = np.asarray(index, int)
        cfg = self.config
        windows = np.empty((index.size, cfg.frames, cfg.num_taxels, 3), np.float32)
        q = np.empty((index.size, cfg.frames, 16))
        targets = np.empty((index.size, 3), np.float32)
        for row, i in enumerate(index):
            tr = self.trials[self.trial[i]]
            ticks = window_ticks(int(self.tick[i]), cfg)
            windows[row] = tr.tactile[ticks]
            q[row] = tr.q[ticks]
            targets[row] = tr.properties
        g = global_features(q, self.elapsed[index], cfg)
        return torch.from_numpy(windows), torch.from_numpy(g.astype(np.float32)), torch.from_numpy(targets)


LIFT_HEIGHT = 0.003  # m above its start: the object has left the desk (hybrid_ctrl.success's off-desk margin)


def lift_off(trial) -> Optional[int]:
    """The first tick at which the object's centre is :data:`LIFT_HEIGHT` above its start
    (``object_pose`` z), None if it never is or the trial has no pose (a real recording)."""
    if trial.attrs.get("has_object_pose") is False:
        return None
    z = np.asarray(trial.object_pose, float)[:, 6]
    hits = np.flatnonzero(z > z[0] + LIFT_HEIGHT)
    return int(hits[0]) if hits.size else None


def touch_trials(trials: Iterable, config: EstimatorConfig) -> List[TouchTrial]:
    """The trials (``learned_prior.demos.Trial``) that touch, with their first-contact tick."""
    out = []
    for t in trials:
        tactile = np.asarray(t.tactile, np.float32)
        if tactile.shape[1] != config.num_taxels:
            raise ValueError(f"trial {t.id}: {tactile.shape[1]} taxels, the estimator reads {config.num_taxels}")
        i0 = first_contact(tactile, config.contact_force)
        if i0 is None:
            continue
        dt = float(np.median(np.diff(t.time))) if len(t.time) > 1 else 0.01
        out.append(TouchTrial(t.id, str(t.attrs.get("object", t.id.split("/")[0])), tactile,
                              np.asarray(t.q_measured, float), true_properties(t.labels), i0, round(1.0 / dt, 6),
                              lift_off(t)))
    return out


def make_samples(trials: List[TouchTrial], config: EstimatorConfig,
                 grid: Sequence[float] = ELAPSED_GRID) -> TouchSamples:
    """Every (trial, grid time) whose tick lies inside the trial."""
    rows_t, rows_i, rows_e = [], [], []
    for k, tr in enumerate(trials):
        for e in grid:
            tick = tr.contact + int(round(e * tr.rate))
            if tick < len(tr.tactile):
                rows_t.append(k)
                rows_i.append(tick)
                rows_e.append(float(e))
    return TouchSamples(config, trials, np.asarray(rows_t, int), np.asarray(rows_i, int), np.asarray(rows_e))
