r"""Training and measuring the label estimator (``hybrid-ctrl train-labels``, ``label-accuracy``).

**Split.** The trials of the training files are split per object: of each object's trials
(sorted by id) every ``1 / validation_fraction``-th, starting at a seeded offset, is held out
for validation, so each object is in both parts. The epoch kept (``best.pt``) is the one with
the lowest validation loss; ``--test`` files are measured with it after training and never
take part in the choice.

**Loss.** Binary cross entropy of the three logits on the true (heavy, soft, slippery) at every
sample (:mod:`learned_prior.label_data`), Adam with ``weight_decay``; each training window is
augmented as a sensor would vary (:func:`augment`: a gain per window, white noise per value).

**Decisions.** Run over a trial tick by tick from first contact, a property *latches*
(:func:`latch`) at the first tick that ends ``confirm_ticks`` consecutive ticks whose
probability is at least :math:`\tau` or at most :math:`1 - \tau` (:math:`\tau` = ``threshold``,
the filter's ``safety.label_confidence``), on the side of the last of them. The decision *at*
time :math:`e` after contact is the latched side where it latched by then, else the side of
the probability at :math:`e`. Accuracy at :math:`e` (1.0 s by default) is the fraction of
trials whose decision is the true label; ``confident_by`` the fraction latched by then. Weight
shows only once the fingers carry the object, so it is decided 0.5 s after the lift-off
(:func:`learned_prior.label_data.lift_off`) where that comes later than :math:`e`.

**Resuming.** ``last.pt`` is written after every epoch with the optimiser's and the shuffling
generator's state; a rerun with the same output folder continues from it (``resume``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch
from tqdm import tqdm

from learned_prior.checkpoint import write_checkpoint
from learned_prior.config import CONFIRM_TICKS
from learned_prior.demos import load_demos
from learned_prior.label_data import TouchSamples, TouchTrial, make_samples, touch_trials, window_ticks
from learned_prior.label_estimator import (
    PROPERTIES,
    EstimatorConfig,
    LabelEstimatorNet,
    global_features,
    load_estimator,
    save_estimator,
)
from plant.labels import CLASS_KEYS
from plant.skin_layout import load_layout

LATCH_THRESHOLD = 0.9  # safety.label_confidence's default
WEIGHT_AFTER_LIFT = 0.5  # s after lift-off at which weight is judged (when that is later than ``at``)


@dataclass
class LabelTrainConfig:
    data: List[str]
    out: Path
    test: List[str] = field(default_factory=list)
    epochs: int = 12
    batch: int = 64
    lr: float = 2e-3
    weight_decay: float = 0.0  # Adam's L2 penalty
    noise: float = 0.0  # N: white noise added to every taxel axis of a training window
    gain: float = 0.0  # each training window's forces scaled by a factor uniform in [1 - gain, 1 + gain]
    seed: int = 0
    validation_fraction: float = 0.2
    at: float = 1.0  # s after contact: the accuracy reported
    threshold: float = LATCH_THRESHOLD
    confirm_ticks: int = CONFIRM_TICKS
    progress: bool = True
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)


def latch(probabilities: np.ndarray, threshold: float = LATCH_THRESHOLD, confirm_ticks: int = CONFIRM_TICKS):
    """(choice (3,) 0/1 or -1, tick (3,) index or -1) of a (T, 3) probability sequence (module
    docstring): per property the first tick ending ``confirm_ticks`` consecutive sure ticks."""
    p = np.asarray(probabilities, float)
    choice, tick = np.full(p.shape[1], -1), np.full(p.shape[1], -1)
    for j in range(p.shape[1]):
        run, side = 0, -1
        for t, v in enumerate(p[:, j]):
            s = 1 if v >= threshold else (0 if v <= 1.0 - threshold else -1)
            run, side = (run + 1, s) if s >= 0 and s == side else ((1, s) if s >= 0 else (0, -1))
            if run >= confirm_ticks:
                choice[j], tick[j] = side, t
                break
    return choice, tick


def load_trials(paths: Sequence[str], config: EstimatorConfig, layout=None) -> List[TouchTrial]:
    out = []
    for path in paths:
        demos = load_demos(path, layout)
        out += touch_trials(demos, config)
    return out


def split_by_object(trials: List[TouchTrial], fraction: float, seed: int):
    """(train, validation) lists (module docstring)."""
    if not 0.0 < fraction < 1.0:
        return list(trials), []
    step = max(2, int(round(1.0 / fraction)))
    rng = np.random.default_rng(seed)
    by_object: Dict[str, List[TouchTrial]] = {}
    for tr in trials:
        by_object.setdefault(tr.object, []).append(tr)
    train, val = [], []
    for name in sorted(by_object):
        group = sorted(by_object[name], key=lambda t: t.id)
        offset = int(rng.integers(step))
        for k, tr in enumerate(group):
            (val if len(group) >= 2 and k % step == offset % min(step, len(group)) else train).append(tr)
    return train, val


def augment(window: torch.Tensor, noise: float, gain: float, generator: torch.Generator) -> torch.Tensor:
    """``window`` (B, F, N, 3) with each sample's forces scaled by U(1 - gain, 1 + gain) and
    white noise of sd ``noise`` added (a sensor's gain and noise; nothing added at 0)."""
    if gain > 0:
        scale = 1.0 + gain * (2.0 * torch.rand(window.shape[0], 1, 1, 1, generator=generator) - 1.0)
        window = window * scale
    if noise > 0:
        window = window + noise * torch.randn(window.shape, generator=generator)
    return window


def _loss(net, samples: TouchSamples, batch: int) -> float:
    if not len(samples):
        return float("nan")
    total, bce = 0.0, torch.nn.BCEWithLogitsLoss(reduction="sum")
    with torch.no_grad():
        for start in range(0, len(samples), batch):
            w, g, y = samples.batch(np.arange(start, min(start + batch, len(samples))))
            total += float(bce(net(w, g), y))
    return total / (3 * len(samples))


def fit(cfg: LabelTrainConfig) -> dict:
    """Train (resuming from ``out/last.pt``), write ``best.pt`` and ``metrics.json``; return the metrics."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    demos_layout = load_demos(cfg.data[0]).header.layout_name
    layout = load_layout(demos_layout)
    est = cfg.estimator
    trials = load_trials(cfg.data, est, layout)
    train, val = split_by_object(trials, cfg.validation_fraction, cfg.seed)
    if not train:
        raise ValueError(f"{cfg.data}: no trial with a contact to train on")
    train_s, val_s = make_samples(train, est), make_samples(val, est)
    net = LabelEstimatorNet(est, layout)
    g_all = torch.cat([train_s.batch(np.arange(s, min(s + 512, len(train_s))))[1] for s in range(0, len(train_s), 512)])
    net.set_normalization(g_all)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = np.random.default_rng(cfg.seed)
    aug = torch.Generator().manual_seed(cfg.seed + 1)
    history, start, best = [], 0, (math.inf, -1)
    last = out / "last.pt"
    if last.is_file():  # resume
        state = torch.load(last, map_location="cpu", weights_only=True)
        net.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        gen.bit_generator.state = json.loads(state["rng"])
        history, start, best = state["history"], int(state["epoch"]), (float(state["best"][0]), int(state["best"][1]))
    bce = torch.nn.BCEWithLogitsLoss()
    training = {"data": [str(p) for p in cfg.data], "seed": cfg.seed, "epochs": cfg.epochs, "lr": cfg.lr,
                "batch": cfg.batch, "train_trials": [t.id for t in train], "validation_trials": [t.id for t in val]}
    for epoch in range(start, cfg.epochs):
        net.train()
        order = gen.permutation(len(train_s))
        running = 0.0
        bar = tqdm(range(0, len(order), cfg.batch), desc=f"epoch {epoch + 1}/{cfg.epochs}", disable=not cfg.progress,
                   leave=False)
        for s in bar:
            w, g, y = train_s.batch(order[s:s + cfg.batch])
            w = augment(w, cfg.noise, cfg.gain, aug)
            loss = bce(net(w, g), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
            running += loss.item() * len(y)
        net.eval()
        val_loss = _loss(net, val_s, 256)
        history.append({"epoch": epoch + 1, "train_loss": running / len(order), "val_loss": val_loss})
        score = val_loss if math.isfinite(val_loss) else history[-1]["train_loss"]
        if score < best[0]:
            best = (score, epoch + 1)
            save_estimator(out / "best.pt", net, layout, {**training, "epoch": epoch + 1})
        write_checkpoint(last, {"state_dict": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1,
                                "history": history, "best": [best[0], best[1]],
                                "rng": json.dumps(gen.bit_generator.state)})
        if cfg.progress:
            tqdm.write(f"epoch {epoch + 1}: train {history[-1]['train_loss']:.4f} val {val_loss:.4f}")
    net, _ = load_estimator(out / "best.pt", layout)
    metrics = {"history": history, "best_epoch": best[1],
               "validation": measure(net, val, cfg.at, cfg.threshold, cfg.confirm_ticks)}
    for path in cfg.test:
        metrics.setdefault("test", {})[str(path)] = measure(net, load_trials([path], est, layout), cfg.at,
                                                            cfg.threshold, cfg.confirm_ticks)
    save_estimator(out / "best.pt", net, layout, {**training, "epoch": best[1]},
                   {k: v for k, v in metrics.items() if k != "history"})
    write_report(metrics, out)
    return metrics


def trial_probabilities(net: LabelEstimatorNet, tr: TouchTrial, until: float, batch: int = 128) -> np.ndarray:
    """(K, 3) probabilities at every tick from first contact to ``until`` s after it."""
    cfg = net.config
    ticks = np.arange(tr.contact, min(len(tr.tactile), tr.contact + int(round(until * tr.rate)) + 1))
    out = []
    with torch.no_grad():
        for s in range(0, ticks.size, batch):
            chunk = ticks[s:s + batch]
            win = np.stack([tr.tactile[window_ticks(int(i), cfg)] for i in chunk])
            q = np.stack([tr.q[window_ticks(int(i), cfg)] for i in chunk])
            g = global_features(q, (chunk - tr.contact) / tr.rate, cfg)
            out.append(torch.sigmoid(net(torch.from_numpy(win), torch.from_numpy(g.astype(np.float32)))).numpy())
    return np.concatenate(out) if out else np.zeros((0, 3))


def measure(net: LabelEstimatorNet, trials: List[TouchTrial], at: float = 1.0, threshold: float = LATCH_THRESHOLD,
            confirm_ticks: int = CONFIRM_TICKS, weight_after_lift: Optional[float] = WEIGHT_AFTER_LIFT) -> dict:
    """Accuracy per property, per object and over all, the fraction latched by the decision's
    time, latched-and-wrong counts, 2x2 confusion per property and the 8-class confusion
    (module docstring). Hardness and slipperiness are decided ``at`` s after first contact;
    weight, which shows only once the fingers carry the object, ``weight_after_lift`` s after
    the lift-off (:func:`learned_prior.label_data.lift_off`) or ``at`` s after contact,
    whichever is later (``at`` for a trial that never lifts; None: ``at`` always)."""
    rows = []
    for tr in trials:
        weight_at = at
        if weight_after_lift is not None and tr.lift is not None:
            weight_at = max(at, (tr.lift - tr.contact) / tr.rate + weight_after_lift)
        p_all = trial_probabilities(net, tr, weight_at)
        n_at = min(len(p_all), int(round(at * tr.rate)) + 1)
        decision, latched, latched_at = np.zeros(3, int), np.zeros(3, bool), [None, None, None]
        for j in range(3):
            p = p_all if j == 0 else p_all[:n_at]
            choice, tick = latch(p[:, j:j + 1], threshold, confirm_ticks)
            final = int(p[-1, j] >= 0.5) if len(p) else 0
            decision[j] = choice[0] if choice[0] >= 0 else final
            latched[j] = choice[0] >= 0
            latched_at[j] = tick[0] / tr.rate if tick[0] >= 0 else None
        truth = tr.properties.astype(int)
        rows.append({"id": tr.id, "object": tr.object, "truth": truth.tolist(), "decision": decision.tolist(),
                     "latched": latched.tolist(), "latched_at": latched_at, "weight_at_s": weight_at,
                     "lift_s": (tr.lift - tr.contact) / tr.rate if tr.lift is not None else None,
                     "p_at": p_all[n_at - 1].tolist() if len(p_all) else None})
    return summarize(rows, at)


def summarize(rows: List[dict], at: float) -> dict:
    out = {"at_s": at, "trials": len(rows), "per_property": {}, "per_object": {}, "confusion": {}, "rows": rows}
    if not rows:
        return out
    truth = np.array([r["truth"] for r in rows])
    dec = np.array([r["decision"] for r in rows])
    lat = np.array([r["latched"] for r in rows])
    for j, name in enumerate(PROPERTIES):
        ok = truth[:, j] == dec[:, j]
        times = [r["latched_at"][j] for r in rows if r["latched_at"][j] is not None]
        out["per_property"][name] = {"accuracy": float(ok.mean()), "confident_by": float(lat[:, j].mean()),
                                     "latched_wrong": int((lat[:, j] & ~ok).sum()),
                                     "median_latch_s": float(np.median(times)) if times else None}
        out["confusion"][name] = [[int(((truth[:, j] == a) & (dec[:, j] == b)).sum()) for b in (0, 1)] for a in (0, 1)]
    index = truth @ np.array([4, 2, 1])
    pred = dec @ np.array([4, 2, 1])
    out["confusion"]["class"] = {"keys": list(CLASS_KEYS),
                                 "counts": [[int(((index == a) & (pred == b)).sum()) for b in range(8)] for a in range(8)]}
    out["all_three"] = float((truth == dec).all(1).mean())
    for name in sorted({r["object"] for r in rows}):
        m = np.array([r["object"] == name for r in rows])
        out["per_object"][name] = {"trials": int(m.sum()),
                                   **{p: float((truth[m, j] == dec[m, j]).mean()) for j, p in enumerate(PROPERTIES)}}
    return out


def write_report(metrics: dict, out: Path) -> None:
    """``metrics.json`` and ``confusion.png`` (validation, then each test file) in ``out``."""
    out = Path(out)
    text = json.dumps(metrics, indent=1)
    tmp = out / ".metrics.json.tmp"
    tmp.write_text(text)
    tmp.replace(out / "metrics.json")
    sets = [("validation", metrics.get("validation"))] + [(Path(k).stem, v) for k, v in metrics.get("test", {}).items()]
    plot_confusion([(n, m) for n, m in sets if m and m.get("trials")], out / "confusion.png")


def plot_confusion(sets, path: Path) -> Optional[Path]:
    """One row per set: the three 2x2 property confusions and the 8-class confusion."""
    if not sets:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(sets), 4, figsize=(15, 3.6 * len(sets)), squeeze=False,
                             gridspec_kw={"width_ratios": [1, 1, 1, 2.2]})
    pairs = (("light", "heavy"), ("hard", "soft"), ("non-slip", "slippery"))
    for row, (name, m) in zip(axes, sets):
        for j, prop in enumerate(PROPERTIES):
            c = np.array(m["confusion"][prop])
            ax = row[j]
            ax.imshow(c, cmap="Blues")
            for a in range(2):
                for b in range(2):
                    ax.text(b, a, str(c[a, b]), ha="center", va="center")
            ax.set_xticks([0, 1], pairs[j])
            ax.set_yticks([0, 1], pairs[j])
            acc = m["per_property"][prop]["accuracy"]
            ax.set_title(f"{prop}: {acc:.2f}")
            ax.set_xlabel("estimated at %.1f s" % m["at_s"])
            ax.set_ylabel(f"{name}\ntrue" if j == 0 else "true")
        c = np.array(m["confusion"]["class"]["counts"])
        ax = row[3]
        ax.imshow(c, cmap="Blues")
        short = ["".join(w[0] for w in k.replace("non_", "n").split("-")) for k in CLASS_KEYS]
        ax.set_xticks(range(8), short)
        ax.set_yticks(range(8), short)
        for a in range(8):
            for b in range(8):
                if c[a, b]:
                    ax.text(b, a, str(c[a, b]), ha="center", va="center", fontsize=8)
        ax.set_title(f"class (all three right {m['all_three']:.2f})")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def accuracy_report(checkpoint, data: Sequence[str], out, at: float = 1.0, threshold: float = LATCH_THRESHOLD,
                    confirm_ticks: int = CONFIRM_TICKS) -> dict:
    """Measure ``checkpoint`` on ``data`` files (``hybrid-ctrl label-accuracy``): ``out/accuracy.json``
    and ``out/confusion.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    layout = load_layout(load_demos(data[0]).header.layout_name)
    net, _ = load_estimator(checkpoint, layout)
    metrics = {"checkpoint": str(checkpoint), "test": {str(p): measure(net, load_trials([p], net.config, layout), at,
                                                                        threshold, confirm_ticks) for p in data}}
    (out / "accuracy.json").write_text(json.dumps(metrics, indent=1))
    plot_confusion([(Path(k).stem, v) for k, v in metrics["test"].items() if v.get("trials")], out / "confusion.png")
    return metrics


def config_dict(cfg: LabelTrainConfig) -> dict:
    data = asdict(cfg)
    data["out"] = str(cfg.out)
    return data
