"""The paper's six property labels: names, pairs, class keys, and conversions.

A label vector is six 0/1 values in the order ``[light, heavy, hard, soft, non_slippery,
slippery]`` with exactly one of each pair set; its class key is the three chosen names joined
by ``-`` (``light-hard-slippery``). :data:`CLASS_KEYS` lists the 8 classes in a fixed order
(weight, then hardness, then slipperiness, the first name of each pair first), so class
``CLASS_KEYS[i]`` has index :math:`i = 4 w + 2 h + s` with w, h, s in {0, 1} the pairs' choices.

A label vector from an estimator holds *probabilities* instead, six values in [0, 1];
:func:`plausible_classes` says which classes it leaves plausible at a confidence threshold and
:func:`class_mask` / :func:`mask_classes` encode such a set as a bitmask (bit i: ``CLASS_KEYS[i]``).
"""

from __future__ import annotations

from typing import Iterable, Sequence, Tuple

import numpy as np

from plant.config import ConfigError

LABEL_NAMES = ("light", "heavy", "hard", "soft", "non_slippery", "slippery")
LABEL_PAIRS = (("light", "heavy"), ("hard", "soft"), ("non_slippery", "slippery"))
NUM_LABELS = len(LABEL_NAMES)
CLASS_KEYS = tuple(f"{w}-{h}-{s}" for w in LABEL_PAIRS[0] for h in LABEL_PAIRS[1] for s in LABEL_PAIRS[2])


def label_class(labels: Sequence[float]) -> str:
    """The class key of a 0/1 label vector; ValueError if it is not one of each pair."""
    values = np.asarray(labels, dtype=float)
    if values.shape != (NUM_LABELS,) or not np.all(np.isin(values, (0.0, 1.0))):
        raise ValueError(f"labels must be six 0/1 values in the order {LABEL_NAMES}, got {list(labels)}")
    names = []
    for i, pair in enumerate(LABEL_PAIRS):
        a, b = values[2 * i], values[2 * i + 1]
        if a + b != 1:
            raise ValueError(f"labels must set exactly one of {pair}, got {list(labels)}")
        names.append(pair[0] if a else pair[1])
    return "-".join(names)


def labels_from_names(names: Sequence[str], source: str = "<labels>", key: str = "labels") -> tuple:
    """The 0/1 vector of label names (one of each pair); ConfigError naming ``source`` and ``key``."""
    values = [0.0] * NUM_LABELS
    for name in names:
        if name not in LABEL_NAMES:
            raise ConfigError(source, key, f"unknown label {name!r}; known: {', '.join(LABEL_NAMES)}")
        values[LABEL_NAMES.index(name)] = 1.0
    try:
        label_class(values)
    except ValueError:
        raise ConfigError(source, key, f"needs exactly one of each pair {LABEL_PAIRS}, got {list(names)}") from None
    return tuple(values)


def label_names_of(labels: Sequence[float]) -> list:
    """The names of the labels set in a 0/1 vector, in order."""
    return [name for name, value in zip(LABEL_NAMES, labels) if value]


def plausible_classes(probabilities: Sequence[float], threshold: float) -> Tuple[str, ...]:
    r"""The class keys (in :data:`CLASS_KEYS` order) that per-label ``probabilities`` leave plausible.

    For each pair with probabilities :math:`(a, b)` of its two names and the confidence threshold
    :math:`\tau \in (0.5, 1]`, the pair is *sure* of its first name when :math:`a \ge \tau` and
    :math:`b \le 1 - \tau`, of its second when :math:`b \ge \tau` and :math:`a \le 1 - \tau`;
    otherwise both names are plausible. For a normalised pair (:math:`a + b = 1`) this is "its
    larger probability is at least :math:`\tau`"; a pair claiming both names (0.95, 0.95) or
    neither (0.1, 0.1) is unsure. The plausible classes are the product of the pairs' plausible
    names: 1 class when every pair is sure, up to 8. (:math:`1 - \tau` is compared with a
    1e-9 tolerance, so that the normalised pair (0.9, 0.1) is sure at :math:`\tau` = 0.9.)

    A vector that is not six finite values in [0, 1] (NaN, inf, -0.2, 1.3) says nothing about
    the object: every class is plausible. ValueError if ``threshold`` is not in (0.5, 1].
    """
    if not 0.5 < threshold <= 1.0:
        raise ValueError(f"threshold: expected a probability in (0.5, 1], got {threshold!r}")
    values = np.asarray(probabilities, dtype=float).reshape(-1)
    if values.shape != (NUM_LABELS,) or not np.all((values >= 0.0) & (values <= 1.0)):  # NaN fails both
        return CLASS_KEYS
    choices = []
    other = 1.0 - threshold + 1e-9  # 1 - tau, with (0.9, 0.1) sure at tau = 0.9 despite rounding
    for i, pair in enumerate(LABEL_PAIRS):
        a, b = float(values[2 * i]), float(values[2 * i + 1])
        if a >= threshold and b <= other:
            choices.append((pair[0],))
        elif b >= threshold and a <= other:
            choices.append((pair[1],))
        else:
            choices.append(pair)
    return tuple(f"{w}-{h}-{s}" for w in choices[0] for h in choices[1] for s in choices[2])


def class_mask(keys: Iterable[str]) -> int:
    """The bitmask of class keys: bit i set for ``CLASS_KEYS[i]`` (0..255); ValueError for a
    key that is not one of the 8 classes (the limits table's ``default`` row is none)."""
    mask = 0
    for key in keys:
        if key not in CLASS_KEYS:
            raise ValueError(f"unknown class key {key!r}; known: {', '.join(CLASS_KEYS)}")
        mask |= 1 << CLASS_KEYS.index(key)
    return mask


def mask_classes(mask: int) -> Tuple[str, ...]:
    """The class keys of a :func:`class_mask` bitmask, in :data:`CLASS_KEYS` order."""
    mask = int(mask)
    if not 0 <= mask < 1 << len(CLASS_KEYS):
        raise ValueError(f"class mask: expected an integer in [0, {(1 << len(CLASS_KEYS)) - 1}], got {mask}")
    return tuple(key for i, key in enumerate(CLASS_KEYS) if mask >> i & 1)
