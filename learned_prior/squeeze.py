"""Does the prior predict the squeeze? Its offset against the label's, in contact, per object.

On a grasp the gap between the commanded and the measured joints *is* the squeeze, so a
prior that gets the joints right but the gap wrong presses too hard or too softly. For each
sample ``i`` the label's offset is ``y_i - q_i`` (target minus measured joints) and the
prediction's is ``p_i - q_i``. Over an object's in-contact samples (skin total
``sum_taxels |f| > contact_force``) and its *gripping joints* (those whose mean label offset
magnitude there exceeds ``active_offset``), the figures are:

- ``slope``: the least-squares slope through the origin of the predicted offset on the label's,
  ``sum(po * lo) / sum(lo * lo)`` over those samples and joints: 1 is the label's squeeze,
  1.2 a squeeze 20 % deeper than the label's;
- ``error_rad``: the mean ``|po - lo|``;
- ``label_offset_rad``, ``samples``: the mean ``|lo|`` and the number of samples.

An object with fewer than ``min_samples`` in-contact samples, or no gripping joint, is left out.
"""

from __future__ import annotations

import dataclasses
from typing import Dict, Optional, Sequence

import numpy as np

CONTACT_FORCE = 1.0  # N, skin total above which a sample is in contact
ACTIVE_OFFSET = 0.01  # rad, mean |label offset| in contact that makes a joint a gripping joint
MIN_SAMPLES = 5


def squeeze_fit(prediction: np.ndarray, joints: np.ndarray, target: np.ndarray, tactile: np.ndarray,
                objects: Sequence[str], contact_force: float = CONTACT_FORCE, active_offset: float = ACTIVE_OFFSET,
                min_samples: int = MIN_SAMPLES) -> Dict[str, dict]:
    """Per object (``objects[i]`` names sample ``i``'s object): ``{slope, error_rad,
    label_offset_rad, samples}`` (module docstring). ``prediction``, ``joints``, ``target``:
    (n, 16) rad; ``tactile``: (n, N, 3) N."""
    prediction, joints, target = (np.asarray(a, float) for a in (prediction, joints, target))
    force = np.linalg.norm(np.asarray(tactile, float), axis=2).sum(1)
    names = np.asarray(objects)
    out = {}
    for name in sorted(set(names.tolist())):
        rows = (names == name) & (force > contact_force)
        if rows.sum() < min_samples:
            continue
        label = target[rows] - joints[rows]
        active = np.abs(label).mean(0) > active_offset
        if not active.any():
            continue
        lo, po = label[:, active], prediction[rows][:, active] - joints[rows][:, active]
        out[name] = {"slope": float(np.sum(po * lo) / np.sum(lo * lo)),
                     "error_rad": float(np.mean(np.abs(po - lo))),
                     "label_offset_rad": float(np.mean(np.abs(lo))), "samples": int(rows.sum())}
    return out


def squeeze_columns(fit: Dict[str, dict], objects: Sequence[str]) -> Dict[str, float]:
    """``squeeze_slope:OBJECT`` and ``squeeze_error_rad:OBJECT`` for each of ``objects`` (NaN
    where the fit left it out), for one row of ``metrics.csv``."""
    row = {}
    for name in objects:
        entry = fit.get(name, {})
        row[f"squeeze_slope:{name}"] = entry.get("slope", float("nan"))
        row[f"squeeze_error_rad:{name}"] = entry.get("error_rad", float("nan"))
    return row


def checkpoint_squeeze(checkpoint, data, target_source: Optional[str] = None, batch: int = 256) -> dict:
    """The squeeze figures (:func:`squeeze_fit`) of ``checkpoint`` on every trial of the
    demonstrations ``data``, preprocessed as the checkpoint's training was (``target_source``
    replaces its target signal, e.g. ``q_commanded``): ``{checkpoint, data, target_source,
    trials, objects: {name: figures}}``."""
    import torch

    from learned_prior.checkpoint import load_checkpoint
    from learned_prior.demos import load_demos
    from learned_prior.preprocess import build_split, config_from_settings
    from learned_prior.train import layout_from_demos

    demos = load_demos(data)
    model, ckpt = load_checkpoint(checkpoint, layout_from_demos(demos))
    cfg = config_from_settings((ckpt.get("training") or {}).get("preprocess"))
    cfg = dataclasses.replace(cfg, target_source=target_source or cfg.target_source,
                              train_fraction=1.0)  # every trial, in one set
    split = build_split(demos, cfg)
    samples = split.train
    model.eval()
    predictions = []
    with torch.inference_mode():
        for start in range(0, len(samples), batch):
            rows = slice(start, start + batch)
            predictions.append(model(*(torch.as_tensor(np.asarray(a[rows]), dtype=torch.float32)
                                       for a in (samples.tactile, samples.joints, samples.labels))).numpy())
    prediction = np.concatenate(predictions) if predictions else np.zeros((0, 16))
    return {"checkpoint": str(checkpoint), "data": str(data),
            "target_source": cfg.target_source,
            "trials": len(split.trial_ids),
            "objects": squeeze_fit(prediction, samples.joints, samples.target, samples.tactile,
                                   split.objects_of(samples))}
