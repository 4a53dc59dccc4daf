"""The safety filter's config (``safety:`` in a scenario) and its validation.

::

    safety:
      enabled: true
      horizon: 1
      limits: my_limits.yaml      # empty: the shipped safety_qp/data/limits.yaml
      force_rise_time: 0.2

:class:`safety_qp.filter.SafetyCore` and :class:`safety_qp.system.SafetyFilter` are built from a
:class:`SafetyConfig` (a new setting is a field here, read where it is used).
:func:`validate_safety` checks the values; errors are :class:`plant.config.ConfigError` naming
the source, the key (``safety.<field>``) and the value. (No ``from __future__ import
annotations`` here: Drake's ``yaml_load_typed`` reads the dataclass's field types, which must be
types, not strings.)
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

from plant.config import ConfigError
from plant.labels import labels_from_names
from safety_qp.limits import load_limits


@dataclass
class SafetyConfig:
    """The OSQP safety filter between the controller and the station (``safety_qp``).

    ``enabled``: the scenario puts the filter in (read by the diagram). ``horizon``: H control
    steps of the QP. ``limits``: a limits YAML (empty: the shipped ``safety_qp/data/limits.yaml``).
    ``labels_override``: label names the filter is told instead of the object's, one of each
    pair (e.g. ``[heavy, hard, slippery]``: the wrong-label test); the filter then uses that
    label row alone, without the object's per-name overrides. Empty: the object's labels.
    ``contact_memory``: seconds a finger the skin stops reading is still predicted from its last
    reading (``safety_qp.filter``, step 3c); 0: off. ``force_rise_time``: seconds a finger's
    (and the hand's total) force takes at the fastest to rise from 0 to its limit
    (``safety_qp.filter``, step 4b); 0: no limit on the rise. ``free_finger_speed``: rad/s a
    finger the skin does not read may move at while the hand presses with at least
    ``free_finger_engage`` of the total limit (step 5b); off at or above ``max_joint_speed``;
    ``free_finger_ramp`` (at most ``free_finger_engage``): the rate falls linearly from
    ``max_joint_speed`` at this fraction of the total limit to ``free_finger_speed`` at the
    engage fraction (equal, or unset: a step). A limits row's own ``free_finger_speed``,
    ``free_finger_ramp`` and ``contact_memory`` replace these for its class (the shipped soft rows).
    ``max_joint_speed``: rad/s, the filter's joint rate limit (times the control period per
    tick; the Allegro's own velocity limit is 7 rad/s). ``contact_finger_speed``: rad/s, the
    joints of a finger the skin reads (step 4d). ``min_grip_engage``: the minimum grip engages
    once the hand presses with this fraction of it (step 4). ``servo_lag``: the held command's
    force includes the servo error not yet turned into force (step 3b). ``label_confidence``:
    the probability in (0.5, 1] at which a label pair is sure when the labels are probabilities
    (an estimator's): below it both classes of the pair are plausible and the filter uses the
    cautious row over the plausible classes (:mod:`safety_qp.row_in_force`); 0/1 labels are
    always sure."""

    enabled: bool = False
    horizon: int = 1
    limits: str = ""
    labels_override: List[str] = field(default_factory=list)
    contact_memory: float = 0.0
    force_rise_time: float = 0.2
    free_finger_speed: float = 1.0
    free_finger_engage: float = 0.5
    free_finger_ramp: Optional[float] = None  # None: free_finger_engage (a step)
    max_joint_speed: float = 7.0
    contact_finger_speed: float = 2.0
    min_grip_engage: float = 0.5
    servo_lag: bool = True
    label_confidence: float = 0.9


def validate_safety(config: SafetyConfig, source: str = "<scenario>", files: bool = True) -> SafetyConfig:
    """Check ``config``'s values; with ``files``, also the label names of ``labels_override``
    and the limits table ``limits`` names (loaded: its own errors name that file, key and value)."""

    def fail(name: str, expected: str):
        raise ConfigError(source, f"safety.{name}", f"expected {expected}, got {getattr(config, name)!r}")

    c = config
    if c.horizon < 1:
        fail("horizon", "an integer >= 1")
    for name, value in (("contact_memory", c.contact_memory), ("force_rise_time", c.force_rise_time)):
        if not value >= 0:
            fail(name, "seconds >= 0")
    for name in ("free_finger_speed", "contact_finger_speed"):
        if not getattr(c, name) > 0.0:
            fail(name, "rad/s > 0")
    if not 0.0 <= c.free_finger_engage:
        fail("free_finger_engage", "a fraction >= 0 of the total limit")
    if c.free_finger_ramp is not None and not 0.0 <= c.free_finger_ramp <= c.free_finger_engage:
        fail("free_finger_ramp", f"a fraction in [0, free_finger_engage = {c.free_finger_engage!r}] of the total limit")
    if not 0.0 < c.max_joint_speed <= 1e3:
        fail("max_joint_speed", "rad/s in (0, 1000]")
    if not 0.0 <= c.min_grip_engage:
        fail("min_grip_engage", "a fraction >= 0 of the minimum grip")
    if not 0.5 < c.label_confidence <= 1.0:
        fail("label_confidence", "a probability in (0.5, 1]")
    if files and c.labels_override:
        labels_from_names(c.labels_override, source, "safety.labels_override")
    if files and c.limits:
        if not Path(c.limits).is_file():
            raise ConfigError(source, "safety.limits", f"no such limits file {c.limits!r}")
        load_limits(c.limits)
    return config
