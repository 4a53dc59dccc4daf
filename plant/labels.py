"""The paper's six property labels: names, pairs, and conversions.

A label vector is six 0/1 values in the order ``[light, heavy, hard, soft, non_slippery,
slippery]`` with exactly one of each pair set; its class key is the three chosen names joined
by ``-`` (``light-hard-slippery``).
"""

from __future__ import annotations

from typing import Sequence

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
