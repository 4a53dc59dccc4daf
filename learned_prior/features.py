"""PCA of the graph layers' node features at the final grasp postures (the paper's Fig. 7).

The paper (Sec. V-B) took Model I's last graph layer at the time steps after the final
grasping posture was reached (45 steps of each of 8 objects x 10 trials of the training
data) and compressed "45 x 8 x 10 x 112 dimensions" to 2 principal components per node,
giving a [384 nodes, 2] map in which the fingers, their segments and the palm form clusters.

Here, for every trial used (default: the checkpoint's training trials that are in the file),
the trial is preprocessed as for training (the checkpoint's preprocessing settings), its
last ``last_steps`` = 45 resampled steps are run through the graph layers, and the features
``F`` (S samples, N nodes, C filters) are arranged as one row per node,
``X = F.permute(1, 0, 2).reshape(N, S * C)``: each node is a point in an (S x C)-dimensional
space. The PCA of those N points (columns centred over the nodes; computed from the N x N
Gram matrix accumulated over chunks of samples, so X is never held whole: at S = 3,600 and
C = 112 it would be 620 MB) gives ``coords`` [N, 2] = the nodes' first two PC scores.

``analyze(checkpoint, data, out)`` writes ``pca.png`` (nodes coloured by finger as the paper:
index blue, middle purple, ring red, thumb green, palm brown; marker by segment: DP diamond,
MP triangle down, PP2 triangle up, PP1 circle, palm cross) and ``pca.json`` (coordinates per
node with its finger, segment and patch, the explained variance ratios and a separation score
per grouping: the share of the 2-D variance that lies between the groups' centroids, 1 for
perfectly tight clusters, about 0 for none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, List, Sequence

import numpy as np
import torch

from learned_prior.checkpoint import load_checkpoint
from learned_prior.demos import load_demos
from learned_prior.preprocess import PreprocessConfig, config_from_settings, preprocess_trial
from learned_prior.train import layout_from_demos
from plant.config import ConfigError
from plant.jsonio import write_json_atomic

FINGER_COLOURS = {"index": "tab:blue", "middle": "tab:purple", "ring": "tab:red", "thumb": "tab:green",
                  "palm": "tab:brown"}
SEGMENT_MARKERS = {"DP": "D", "MP": "v", "PP2": "^", "PP1": "o", "palm": "x"}


@torch.inference_mode()
def node_gram(model, tactile_chunks: Iterable[np.ndarray], layer: int = -1, batch: int = 256) -> tuple:
    """(G (N, N) float64, samples S, channels C): the Gram matrix of the column-centred X."""
    model.eval()
    device = next(iter(model.buffers())).device
    gram, samples, channels = None, 0, 0
    for tactile in tactile_chunks:
        for start in range(0, len(tactile), batch):
            t = torch.as_tensor(np.asarray(tactile[start:start + batch], np.float32), device=device)
            f = model.node_features(t, layer).double()  # (s, N, C)
            s, n, c = f.shape
            x = f.permute(1, 0, 2).reshape(n, s * c)
            x = x - x.mean(dim=0, keepdim=True)
            g = (x @ x.t()).cpu()
            gram = g if gram is None else gram + g
            samples, channels = samples + s, c
    if gram is None:
        raise ValueError("no samples to analyse")
    return gram.numpy(), samples, channels


def pca_from_gram(gram: np.ndarray, components: int = 2) -> tuple:
    """(scores (N, k), explained variance ratio (k,)) from a centred Gram matrix."""
    values, vectors = np.linalg.eigh((gram + gram.T) / 2)
    order = np.argsort(values)[::-1]
    values, vectors = np.clip(values[order], 0, None), vectors[:, order]
    k = components
    scores = vectors[:, :k] * np.sqrt(values[:k])[None]
    # a deterministic sign: the largest-magnitude score of each PC is positive
    signs = np.sign(scores[np.abs(scores).argmax(axis=0), np.arange(k)])
    signs[signs == 0] = 1
    total = values.sum()
    return scores * signs, (values[:k] / total if total > 0 else np.zeros(k))


def pca_nodes(features: np.ndarray, components: int = 2) -> tuple:
    """PCA of features (S, N, C) with the nodes as points: (scores (N, k), ratio (k,))."""
    f = np.asarray(features, float)
    s, n, c = f.shape
    x = f.transpose(1, 0, 2).reshape(n, s * c)
    x = x - x.mean(axis=0, keepdims=True)
    return pca_from_gram(x @ x.T, components)


def separation(coords: np.ndarray, groups: Sequence[str]) -> float:
    """Between-group share of the total variance of ``coords`` (0..1)."""
    coords, groups = np.asarray(coords, float), np.asarray(groups)
    centre = coords.mean(axis=0)
    total = float(((coords - centre) ** 2).sum())
    if total <= 0:
        return 0.0
    between = sum(float((groups == g).sum()) * float(((coords[groups == g].mean(axis=0) - centre) ** 2).sum())
                  for g in np.unique(groups))
    return between / total


def final_posture_tactile(trials, last_steps: int = 45, preprocess=None) -> List[np.ndarray]:
    """Per trial, the tactile of the last ``last_steps`` preprocessed steps: (last_steps, N, 3)."""
    cfg = preprocess or PreprocessConfig()
    out = []
    for trial in trials:
        p = preprocess_trial(trial, cfg)
        out.append(p["tactile"][-last_steps:])
    return out


def plot_pca(coords: np.ndarray, fingers: Sequence[str], segments: Sequence[str], path, title: str = "") -> Path:
    import matplotlib  # heavy, and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fingers, segments = np.asarray(fingers), np.asarray(segments)
    fig, ax = plt.subplots(figsize=(6.5, 5.5), dpi=120)
    for finger, colour in FINGER_COLOURS.items():
        for segment, marker in SEGMENT_MARKERS.items():
            mask = (fingers == finger) & (segments == segment)
            if mask.any():
                kwargs = {} if marker == "x" else {"edgecolors": "none"}
                ax.scatter(coords[mask, 0], coords[mask, 1], c=colour, marker=marker, s=22, alpha=0.85,
                           label=f"{finger} {segment}" if finger != "palm" else "palm", **kwargs)
    ax.set_xlabel("PC1")
    ax.set_ylabel("PC2")
    ax.set_title(title or "node features at the final grasp postures")
    ax.legend(fontsize=6, ncol=3, loc="best", frameon=False)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def analyze(checkpoint, data, out, last_steps: int = 45, trials: str = "train", layer: int = -1,
            batch: int = 256, force: bool = False) -> dict:
    """PCA of ``checkpoint``'s graph layer ``layer`` on the final postures of ``data``'s trials.

    ``trials``: "train" (the checkpoint's training trials found in the file; all trials when
    the checkpoint records none), "validation", or "all". Writes out/pca.png and out/pca.json
    (strict JSON, atomically); an ``out`` holding an earlier pca.json is a ConfigError unless
    ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError("analyze-features", "out", f"expected a folder, got the file {str(out)!r}")
    if (out / "pca.json").exists() and not force:
        raise ConfigError("analyze-features", "out", f"{str(out)!r} holds an earlier pca.json: pass force "
                                                     f"(--force) to replace it, or choose another folder")
    demos = load_demos(data)
    layout = layout_from_demos(demos)
    model, ckpt = load_checkpoint(checkpoint, layout)
    if not getattr(model.config, "gcn", ()):
        raise ValueError(f"{checkpoint}: {model.config.name} has no graph layers to analyse")
    training = ckpt.get("training") or {}
    cfg = config_from_settings(training.get("preprocess"))
    ids = list(demos.ids)
    if trials in ("train", "validation"):
        wanted = [t for t in training.get(f"{trials}_trials", []) if t in demos.ids]
        if wanted or trials == "validation":
            ids = wanted
    elif trials != "all":
        raise ValueError(f"trials must be train, validation or all, got {trials!r}")
    if not ids:
        raise ValueError(f"{data}: none of the checkpoint's {trials} trials is in the file")
    chunks = final_posture_tactile((demos[t] for t in ids), last_steps, cfg)
    gram, samples, channels = node_gram(model, chunks, layer, batch)
    coords, ratio = pca_from_gram(gram)
    out.mkdir(parents=True, exist_ok=True)
    layer_index = range(len(model.config.gcn))[layer]
    title = (f"{model.config.name}, graph layer {layer_index + 1}/{len(model.config.gcn)}: "
             f"{len(ids)} trials x {last_steps} steps x {channels} filters")
    png = plot_pca(coords, layout.fingers, layout.segments, out / "pca.png", title)
    result = {"checkpoint": str(checkpoint), "data": str(data), "model": model.config.name,
              "layout": layout.name, "layer": layer_index, "filters": channels, "trials": len(ids),
              "last_steps": last_steps, "samples": samples, "dimensions": samples * channels,
              "explained_variance_ratio": [float(r) for r in ratio],
              "separation": {"finger": separation(coords, layout.fingers),
                             "segment": separation(coords, layout.segments),
                             "patch": separation(coords, layout.patches)},
              "nodes": [{"id": k, "finger": str(layout.fingers[k]), "segment": str(layout.segments[k]),
                         "patch": str(layout.patches[k]), "pc1": float(coords[k, 0]), "pc2": float(coords[k, 1])}
                        for k in range(layout.num_taxels)],
              "png": str(png)}
    write_json_atomic(out / "pca.json", result, indent=1)
    return result
