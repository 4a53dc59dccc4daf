r"""The label estimator: the three property pairs from touch, a GCN over the taxel graph.

**What it reads.** At control tick :math:`t` (after the grasp's first contact), a window of
:math:`F` skin frames :math:`x_{t - s k}`, :math:`k = 0 .. F-1` (stride :math:`s` ticks; the
paper-384 default 10 frames 50 ms apart, 0.45 s), the measured joints of the same frames (as
:math:`q_t` and :math:`q_{t-sk} - q_t`) and the time since first contact :math:`e` (clipped
to ``max_elapsed``). First contact is the first tick whose total normal force
:math:`\sum_k f_{n,k}` reaches ``contact_force``; a frame before the episode began is the first
frame.

**Features.** Each taxel is a node with :math:`3F` channels
:math:`\operatorname{asinh}(x / f_0)` (shear t1, shear t2 and normal of every frame, :math:`f_0`
= ``force_scale``: linear below :math:`f_0`, logarithmic above, so a 0.02 N touch and a 10 N
squeeze are both visible). The joints and :math:`e` are standardised with the training set's
mean and standard deviation (buffers of the model).

**Network.** Two PyG ``GCNConv`` layers (ReLU) over the taxel graph
(:mod:`learned_prior.graph`), then per hand part (index, middle, ring, thumb, palm) the mean
and the maximum of the node features, concatenated with the global features, through an MLP to
three logits :math:`z = (z_\text{heavy}, z_\text{soft}, z_\text{slippery})`; the MLP also
reads, for every frame of the window and every part, the asinh-scaled total normal force and
summed shear magnitude (how a finger's force rose while its joints closed: the contact's
stiffness);
:math:`p = \sigma(z)`. The six label probabilities are
:math:`(1 - p_h, p_h, 1 - p_s, p_s, 1 - p_l, p_l)` in :data:`plant.labels.LABEL_NAMES` order.
Trained with binary cross entropy on the true labels of every sampled tick, the network's
:math:`p` stays near the training set's base rate where touch cannot tell yet (the weight
before the object leaves the desk).

**Checkpoints** (``format = "hybrid-ctrl-label-estimator"``) carry the config, the layout
(name, fingerprint, taxels), the normalisation and the weights, and load with
``torch.load(..., weights_only=True)`` after a CRC check of every member
(:func:`learned_prior.checkpoint.check_integrity`); one made for another skin layout is refused
with a :class:`~learned_prior.checkpoint.CheckpointError` naming both.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Dict, Mapping, Optional, Tuple

import numpy as np
import torch
from torch import nn

from learned_prior.checkpoint import (
    CheckpointError,
    _identity,
    _plain,
    check_compatible,
    layout_info,
    project_version,
    read_format,
    write_checkpoint,
)
from learned_prior.graph import build_graph
from learned_prior.pyg_layers import PygGraphLayer
from plant.allegro_figures import PARTS

FORMAT = "hybrid-ctrl-label-estimator"
FORMAT_VERSION = 1
PROPERTIES = ("heavy", "soft", "slippery")  # the second name of each pair, in LABEL_PAIRS order
NUM_JOINTS = 16


@dataclass
class EstimatorConfig:
    """The estimator's window, features and sizes (stored in its checkpoint)."""

    num_taxels: int = 384
    frames: int = 10  # F: skin frames in the window
    stride: int = 5  # s: control ticks between two frames of the window
    force_scale: float = 0.05  # f0, N: asinh(x / f0) per taxel axis
    contact_force: float = 0.2  # N: total normal force that marks the first contact
    max_elapsed: float = 1.5  # s: the time since contact is clipped to this
    hidden: int = 32  # channels of both graph layers
    fc: Tuple[int, ...] = (64,)  # hidden sizes of the MLP head
    dropout: float = 0.0  # dropout before each hidden layer of the head (training only)

    @property
    def span(self) -> int:
        """Ticks from the window's oldest frame to its newest: (F - 1) s."""
        return (self.frames - 1) * self.stride

    def to_dict(self) -> dict:
        data = asdict(self)
        data["fc"] = list(self.fc)
        return data

    @classmethod
    def from_dict(cls, data: Mapping, source: str = "<checkpoint>") -> "EstimatorConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CheckpointError(f"{source}: estimator config has unknown keys {unknown}")
        values = dict(data)
        if "fc" in values:
            values["fc"] = tuple(int(v) for v in values["fc"])
        return cls(**values)


def node_features(window: torch.Tensor, force_scale: float) -> torch.Tensor:
    """(B, F, N, 3) skin frames -> (B, N, 3F) node channels ``asinh(x / f0)``."""
    b, f, n, c = window.shape
    return torch.asinh(window / force_scale).permute(0, 2, 1, 3).reshape(b, n, f * c)


def global_size(config: EstimatorConfig) -> int:
    """Length of :func:`global_features`' rows: q now, each older frame's q minus q now, e."""
    return NUM_JOINTS * config.frames + 1


def global_features(q_window: np.ndarray, elapsed: np.ndarray, config: EstimatorConfig) -> np.ndarray:
    """(B, G): the joints now, every older frame's joints minus now's (oldest first) and the
    clipped time since contact; ``q_window`` (B, F, 16) oldest first, ``elapsed`` (B,) s."""
    q = np.asarray(q_window, float).reshape(-1, config.frames, NUM_JOINTS)
    e = np.clip(np.asarray(elapsed, float).reshape(-1, 1), 0.0, config.max_elapsed)
    now = q[:, -1]
    return np.concatenate([now, (q[:, :-1] - now[:, None]).reshape(len(q), -1), e], axis=1)


class LabelEstimatorNet(nn.Module):
    """The network of the module docstring: forward(window (B, F, N, 3), globals (B, 33)) ->
    logits (B, 3) for (heavy, soft, slippery)."""

    def __init__(self, config: EstimatorConfig, layout):
        super().__init__()
        self.config = config
        graph = build_graph(layout)
        if graph.num_nodes != config.num_taxels:
            raise ValueError(f"layout {layout.name} has {graph.num_nodes} taxels, the config {config.num_taxels}")
        self.register_buffer("edge_index", graph.edge_index.clone(), persistent=False)
        parts = np.asarray(layout.fingers, str)
        member = torch.tensor(np.stack([parts == p for p in PARTS]), dtype=torch.float32)  # (5, N)
        self.register_buffer("part_mask", member, persistent=False)
        size = global_size(config)
        self.register_buffer("global_mean", torch.zeros(size))
        self.register_buffer("global_std", torch.ones(size))
        channels = 3 * config.frames
        self.conv1 = PygGraphLayer("GCNConv", channels, config.hidden)
        self.conv2 = PygGraphLayer("GCNConv", config.hidden, config.hidden)
        sizes = [2 * len(PARTS) * config.hidden + 2 * len(PARTS) * config.frames + size, *config.fc]
        layers = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += ([nn.Dropout(config.dropout)] if config.dropout > 0 else []) + [nn.Linear(a, b), nn.ReLU()]
        self.head = nn.Sequential(*layers, nn.Linear(sizes[-1], len(PROPERTIES)))

    def set_normalization(self, globals_: torch.Tensor) -> None:
        """Standardise the global features with the mean and sd of ``globals_`` (M, 33)."""
        self.global_mean.copy_(globals_.mean(0))
        self.global_std.copy_(globals_.std(0).clamp_min(1e-3))

    def forward(self, window: torch.Tensor, globals_: torch.Tensor) -> torch.Tensor:
        h = node_features(window, self.config.force_scale)
        h = torch.relu(self.conv1(h, self.edge_index))
        h = torch.relu(self.conv2(h, self.edge_index))  # (B, N, H)
        mask = self.part_mask  # (5, N)
        counts = mask.sum(1).clamp_min(1.0)
        mean = torch.einsum("pn,bnh->bph", mask, h) / counts[None, :, None]
        peak = torch.where(mask[None, :, :, None] > 0, h[:, None], torch.zeros((), dtype=h.dtype)).amax(2)
        g = (globals_ - self.global_mean) / self.global_std
        parts = self.part_totals(window)
        return self.head(torch.cat([mean.flatten(1), peak.flatten(1), parts, g], dim=1))

    def part_totals(self, window: torch.Tensor) -> torch.Tensor:
        """(B, 2 P F): per frame and hand part, asinh of the total normal force and of the
        summed shear magnitude over the part's taxels, scaled by ``force_scale``."""
        normal = torch.einsum("pn,bfn->bfp", self.part_mask, window[..., 2].clamp_min(0.0))
        shear = torch.einsum("pn,bfn->bfp", self.part_mask, window[..., :2].norm(dim=-1))
        return torch.asinh(torch.cat([normal, shear], dim=2) / self.config.force_scale).flatten(1)


def six_probabilities(p: np.ndarray) -> np.ndarray:
    """(…, 3) probabilities of (heavy, soft, slippery) -> (…, 6) in LABEL_NAMES order."""
    p = np.asarray(p, float)
    out = np.empty(p.shape[:-1] + (6,))
    out[..., 0::2], out[..., 1::2] = 1.0 - p, p
    return out


def true_properties(labels: np.ndarray) -> np.ndarray:
    """(…, 6) 0/1 labels -> (…, 3) 0/1 of (heavy, soft, slippery)."""
    return np.asarray(labels, float)[..., 1::2]


# ----------------------------------------------------------------------------- checkpoints


def save_estimator(path, net: LabelEstimatorNet, layout, training: Optional[dict] = None,
                   metrics: Optional[dict] = None) -> Path:
    """Write ``net``'s checkpoint atomically (module docstring)."""
    ckpt = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": net.config.to_dict(),
            "layout": layout_info(layout), "properties": list(PROPERTIES),
            "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
            "training": _plain(training or {}), "metrics": _plain(metrics or {}),
            "project_version": project_version(), "torch_version": str(torch.__version__),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    return write_checkpoint(path, ckpt)


_KEPT: Dict[str, Tuple[tuple, dict]] = {}  # read_estimator(cached=True): {"last": (file identity, dict)}


def read_estimator(path, cached: bool = False) -> dict:
    """The checkpoint dict, CRC-checked and loaded with ``weights_only=True``; CheckpointError
    naming the file for a missing, corrupt or foreign file. ``cached``: the dict last read with
    ``cached=True`` comes back unread while the file is the same (as
    :func:`learned_prior.checkpoint.read_checkpoint`'s), so a scenario's validation and the
    system built next read the file once; do not change the dict."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such label-estimator checkpoint")
    if cached:
        identity = _identity(path, "cpu")
        kept = _KEPT.get("last")
        if kept is not None and kept[0] == identity:
            return kept[1]
        ckpt = read_estimator(path)
        _KEPT["last"] = (identity, ckpt)
        return ckpt
    ckpt = read_format(path, FORMAT, FORMAT_VERSION, ("config", "layout", "state_dict", "properties"),
                       "label-estimator checkpoint")
    if tuple(ckpt["properties"]) != PROPERTIES:
        raise CheckpointError(f"{path}: properties {ckpt['properties']} differ from {list(PROPERTIES)}")
    return ckpt


def load_estimator(path, layout, cached: bool = False) -> Tuple[LabelEstimatorNet, dict]:
    """(network in eval mode, checkpoint dict) for ``layout``; CheckpointError for a checkpoint
    of another skin layout (both fingerprints named) or weights that do not fit its config.
    ``cached``: read through :func:`read_estimator`'s cache (the network copies the weights)."""
    ckpt = read_estimator(path, cached)
    check_compatible(ckpt, path, layout)
    config = EstimatorConfig.from_dict(ckpt["config"], str(path))
    net = LabelEstimatorNet(config, layout)
    expected = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    stored = {k: tuple(v.shape) for k, v in ckpt["state_dict"].items()}
    if expected != stored:
        diff = sorted(set(expected.items()) ^ set(stored.items()))[:3]
        raise CheckpointError(f"{path}: weights do not fit the stored config (first differences: {diff})")
    net.load_state_dict(ckpt["state_dict"])
    return net.eval(), ckpt


def estimator_summary(ckpt: dict) -> Dict[str, object]:
    """What ``hybrid-ctrl info``-like output shows of a checkpoint."""
    return {"layout": ckpt["layout"], "config": ckpt["config"], "metrics": ckpt.get("metrics", {}),
            "created": ckpt.get("created")}
