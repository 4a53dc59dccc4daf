r"""Excursions of the skin's total normal force over a multiple of the total limit, and how they start.

With :math:`r_t = \sum_p F_{p,t} / T_t` the total normal force over the limit at control step t
(parts p: index, middle, ring, thumb, palm), an excursion is a maximal run of steps
:math:`k..e` with :math:`r_t > \theta` (``threshold``, 1.1: the safety goal). For each one:
the ratio the step before (``before``), at onset and at its peak, the steps from onset to peak
and its length, the part whose force rose most at onset (``largest_riser``) and the parts whose
contact appeared at onset (``new_contact``: at most ``absent`` N the step before, more than
``present`` N at onset). A quasi-static filter acting on the skin reacts only from the step
after a reading, so an excursion that peaks at onset was not the filter's to prevent.
"""

from __future__ import annotations

from typing import List, Sequence

import numpy as np


def force_excursions(part_forces: np.ndarray, limit, parts: Sequence[str], times: np.ndarray,
                     threshold: float = 1.1, absent: float = 0.05, present: float = 0.5) -> List[dict]:
    """Excursions of ``part_forces`` (T, P) summed over parts, over ``threshold`` x ``limit``
    (module docstring); ``limit``: N, one value or (T,) the limit in force at each step;
    ``times`` (T,) s. An excursion under way at the first step has no step before it:
    ``before`` and the risers are then None / empty."""
    forces = np.asarray(part_forces, dtype=float)
    limit = np.asarray(limit, dtype=float)
    if not np.all(limit > 0) or forces.size == 0:
        return []
    ratio = forces.sum(1) / limit
    over = ratio > threshold
    out = []
    k, n = 0, len(ratio)
    while k < n:
        if not over[k]:
            k += 1
            continue
        e = k
        while e + 1 < n and over[e + 1]:
            e += 1
        peak = k + int(np.argmax(ratio[k:e + 1]))
        entry = {"onset_time": float(times[k]), "before": None, "onset": float(ratio[k]), "peak": float(ratio[peak]),
                 "steps_to_peak": peak - k, "steps_over": e - k + 1, "largest_riser": None, "new_contact": []}
        if k > 0:
            rise = forces[k] - forces[k - 1]
            entry["before"] = float(ratio[k - 1])
            entry["largest_riser"] = parts[int(np.argmax(rise))]
            entry["new_contact"] = [parts[p] for p in range(forces.shape[1])
                                    if forces[k - 1, p] <= absent and forces[k, p] > present]
        out.append(entry)
        k = e + 1
    return out
