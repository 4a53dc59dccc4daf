"""Fig. 10 (Sec. V-B): a PCA map of Model I's last graph layer at the final grasp postures, and
whether its clusters per finger and per segment come from training.

The paper's protocol (:func:`learned_prior.features.analyze`): the last 45 preprocessed steps of
every demonstration of the training data (8 objects x 10 trials) through the graph layers, the
nodes' (steps x trials x 112 filters) features compressed by PCA to 2 components per node. Run
for Model I as :func:`hybrid_ctrl.experiments.training.trained_checkpoint` trains it (the
paper's graph layers, a CPU-sized FC head that the graph layers do not see) and for the same
model before its first step (same seed and normalisation:
:func:`~hybrid_ctrl.experiments.training.untrained_checkpoint`), the paper's "those clusters did
not emerge before training".

How clustered a map is, two ways, per grouping of the 384 nodes (finger: index, middle, ring,
thumb, palm; segment: DP, MP, PP2, PP1, palm): the mean silhouette of the 2-D coordinates
(:func:`silhouette`: 1 tight and apart, 0 overlapping, < 0 mixed) and
:func:`learned_prior.features.separation` (the between-group share of the 2-D variance).
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from hybrid_ctrl.experiments import base, training

NAME = "features"
TITLE = "Node features of the last graph layer (Fig. 10)"
PAPER = "Fig. 10, Sec. V-B"
MODEL = "model-i"
LAST_STEPS = 45  # final-posture steps per trial, as the paper
TRIALS = "all"  # every demonstration: the paper's 8 objects x 10 trials of training data
GROUPINGS = ("finger", "segment")
CLUSTERED = 0.1  # a silhouette this much above the untrained one counts as clusters that training made


def silhouette_samples(points, groups: Sequence) -> np.ndarray:
    """Each point's silhouette (Rousseeuw 1987) under the Euclidean distance d::

        a(i) = mean of d(i, j) over the other points j of i's group
        b(i) = min over the other groups G of the mean of d(i, j), j in G
        s(i) = (b(i) - a(i)) / max(a(i), b(i))

    and s(i) = 0 for a point alone in its group (and where a = b = 0). ``points`` (n, d),
    ``groups`` n labels of at least 2 distinct groups."""
    x = np.asarray(points, float)
    x = x.reshape(len(x), -1)
    names, group = np.unique(np.asarray(groups), return_inverse=True)
    if len(x) != len(group):
        raise ValueError(f"silhouette: {len(x)} points but {len(group)} labels")
    if len(names) < 2:
        raise ValueError("silhouette: needs at least 2 groups")
    squared = (x * x).sum(axis=1)
    distance = np.sqrt(np.clip(squared[:, None] + squared[None, :] - 2 * x @ x.T, 0.0, None))
    np.fill_diagonal(distance, 0.0)
    onehot = np.zeros((len(x), len(names)))
    onehot[np.arange(len(x)), group] = 1.0
    sums = distance @ onehot  # (n, groups): summed distance from i to each group
    counts = onehot.sum(axis=0)
    own = counts[group]
    a = np.divide(sums[np.arange(len(x)), group], own - 1, out=np.zeros(len(x)), where=own > 1)
    mean_to = sums / counts[None, :]
    mean_to[np.arange(len(x)), group] = np.inf
    b = mean_to.min(axis=1)
    top = np.maximum(a, b)
    s = np.divide(b - a, top, out=np.zeros(len(x)), where=top > 0)
    s[own <= 1] = 0.0
    return s


def silhouette(points, groups: Sequence) -> float:
    """The mean silhouette of ``points`` grouped by ``groups`` (:func:`silhouette_samples`)."""
    return float(silhouette_samples(points, groups).mean())


def scores(result: dict) -> dict:
    """Silhouette and separation per grouping of an ``analyze`` result's 2-D node coordinates."""
    coords = np.array([[n["pc1"], n["pc2"]] for n in result["nodes"]])
    out = {}
    for grouping in GROUPINGS:
        labels = [n[grouping] for n in result["nodes"]]
        out[grouping] = {"silhouette": silhouette(coords, labels), "separation": result["separation"][grouping]}
    return out


def _verdict(trained: dict, untrained: dict) -> str:
    parts, made = [], []
    for grouping in GROUPINGS:
        t, u = trained[grouping]["silhouette"], untrained[grouping]["silhouette"]
        parts.append(f"by {grouping} {t:.2f} (untrained {u:.2f})")
        if t >= u + CLUSTERED:
            made.append(grouping)
    said = (f"training made clusters by {' and '.join(made)}, as the paper's Fig. 10" if made else
            "training made no clearer clusters than the untrained model's, unlike the paper (clusters per finger and "
            "segment, none before training)")
    return f"Silhouette of the trained Model I's map {', '.join(parts)}: {said}."


def run(run: base.ExperimentRun) -> dict:
    from learned_prior.features import analyze

    started = time.time()
    data = training.demonstrations(run)
    checkpoints = {"trained": training.trained_checkpoint(run, MODEL),
                   "untrained": training.untrained_checkpoint(run, MODEL)}
    folder = run.folder(NAME)
    numbers, rows, figures = {}, [], []
    for key, checkpoint in checkpoints.items():
        result = analyze(checkpoint, data, folder / key, last_steps=LAST_STEPS, trials=TRIALS, force=True)
        got = scores(result)
        numbers[key] = {"checkpoint": str(checkpoint), "trials": result["trials"], "samples": result["samples"],
                        "dimensions": result["dimensions"], "filters": result["filters"],
                        "explained_variance_ratio": result["explained_variance_ratio"], **got}
        figures.append(f"{key}/pca.png")
        rows.append([f"{training.model_title(MODEL)}, {key}",
                     f"{result['trials']} x {LAST_STEPS} x {result['filters']}",
                     f"{got['finger']['silhouette']:.3f}", f"{got['segment']['silhouette']:.3f}",
                     f"{got['finger']['separation']:.3f}", f"{got['segment']['separation']:.3f}",
                     f"{sum(result['explained_variance_ratio']):.3f}"])
    table = base.Table("Clusters of the last graph layer's node features (PC1-PC2)",
                       ["model", "trials x steps x filters", "silhouette by finger", "silhouette by segment",
                        "separation by finger", "separation by segment", "variance in PC1+PC2"],
                       rows, verdict=_verdict(numbers["trained"], numbers["untrained"]), paper="features",
                       notes=[f"the last {LAST_STEPS} preprocessed steps of every demonstration "
                              f"({numbers['trained']['trials']} trials) through the graph layers; untrained: the "
                              f"same model, seed {training.SEED} and normalisation before its first step",
                              "silhouette: mean over the 384 nodes of (b - a) / max(a, b) in the PC1-PC2 plane "
                              "(1 tight and apart, 0 overlapping); separation: the between-group share of the "
                              "2-D variance; the paper gives the map alone (no score)"])
    value = base.result(NAME, TITLE, PAPER, run, [table], numbers, figures=figures,
                        seeds={"demonstrations": training.DEMO_SEED, "training": training.SEED}, started=started)
    base.write_result(run, value)
    return value
