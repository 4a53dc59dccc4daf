"""The policy's config (``policy:`` in a scenario) and its validation.

::

    controller: policy
    policy:
      checkpoint: runs/mine/best.pt   # empty: the shipped learned_prior/data/gcn-compact.pt
      plugins: [my_models.py]         # files or modules that register the checkpoint's model
      blend: 1.0
      threads: 1

:func:`validate_policy` checks the values, imports the plugins (so the models they register
are known) and reads the checkpoint: it must exist, pass its CRC check, fit the skin layout and
hold a registered model whose stored config fits the stored weights (compared on the ``meta``
device, nothing allocated). Errors are :class:`plant.config.ConfigError` naming the source,
the key (``policy.<key>``) and the value. The plugins stay loaded
(:func:`learned_prior.registry.load_plugin`) and the checkpoint's dict stays kept
(``read_checkpoint(..., cached=True)``), so the policy system built from the same config
(:func:`learned_prior.policy.policy_system`) imports nothing and reads nothing again while the
file is unchanged. (No ``from __future__ import annotations`` here: Drake's
``yaml_load_typed`` reads the dataclass's field types, which must be types, not strings.)
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import List

from plant.config import ConfigError
from plant.skin_layout import load_layout

DEFAULT_CHECKPOINT = Path(__file__).parent / "data" / "gcn-compact.pt"  # the shipped policy (package data)
DEFAULT_ESTIMATOR = Path(__file__).parent / "data" / "label-estimator.pt"  # the shipped label estimator
TRAINED_PERIOD = 0.01  # s: the rate the label estimator's windows and elapsed times assume (100 Hz)
CONFIRM_TICKS = 5  # consecutive sure ticks before an estimated pair latches


@dataclass
class PolicyConfig:
    """The learned policy (``controller: policy``).

    ``checkpoint``: a checkpoint file (``hybrid-ctrl train`` writes them; relative to the working
    directory); empty: the shipped default ``learned_prior/data/gcn-compact.pt``. ``plugins``:
    Python files (``my_models.py``, relative to the working directory) or module names
    (``my_pkg.models``) imported, in order, before the checkpoint is loaded, so a model they
    register (:func:`learned_prior.registry.register_model`) can be rebuilt. ``blend`` in
    (0, 1]: 1 drives the hand with each prediction directly, < 1 low-passes the proposals.
    ``threads``: threads for the forward pass, torch's and numpy's BLAS (process-wide; 0: leave
    their defaults); 1 keeps parallel evaluation workers from oversubscribing the CPU."""

    checkpoint: str = ""
    blend: float = 1.0
    threads: int = 1
    plugins: List[str] = field(default_factory=list)


def policy_checkpoint(policy: PolicyConfig) -> Path:
    """The checkpoint file ``policy`` names (the shipped default when empty)."""
    return Path(policy.checkpoint) if policy.checkpoint else DEFAULT_CHECKPOINT


def validate_policy(policy: PolicyConfig, layout_name: str, source: str = "<scenario>") -> PolicyConfig:
    """Check ``policy`` for a station with the skin layout ``layout_name``; import its plugins."""
    # torch comes with these (over a second to import): only a policy scenario needs them
    from learned_prior.checkpoint import CheckpointError, check_compatible, check_fits, read_checkpoint
    from learned_prior.registry import PluginError, load_plugin, model_names

    if not 0.0 < policy.blend <= 1.0:
        raise ConfigError(source, "policy.blend", f"expected a number in (0, 1], got {policy.blend!r}")
    if policy.threads < 0:
        raise ConfigError(source, "policy.threads", f"expected an integer >= 0, got {policy.threads!r}")
    for k, plugin in enumerate(policy.plugins):
        if not str(plugin).strip():
            raise ConfigError(source, f"policy.plugins[{k}]", f"expected a file or module name, got {plugin!r}")
        try:
            load_plugin(plugin)
        except PluginError as error:
            raise ConfigError(source, f"policy.plugins[{k}]", str(error)) from error
    path = policy_checkpoint(policy)
    if not path.is_file():
        what = (f"no such checkpoint file {policy.checkpoint!r}" if policy.checkpoint else
                f"empty (the shipped default) but {str(path)!r} does not exist; train one with "
                f"`hybrid-ctrl train --model gcn-compact ...` and pass its file")
        raise ConfigError(source, "policy.checkpoint", what)
    try:
        ckpt = read_checkpoint(path, cached=True)  # kept for the policy system built next
        check_compatible(ckpt, path, load_layout(layout_name))
    except CheckpointError as error:
        raise ConfigError(source, "policy.checkpoint", str(error)) from None
    name = ckpt["model"].get("name")
    if name not in model_names():
        raise ConfigError(source, "policy.checkpoint",
                          f"{path} holds model {name!r}, which is not registered (registered: "
                          f"{', '.join(model_names())}); add the file or module that registers it to "
                          f"policy.plugins")
    try:
        check_fits(ckpt, path)
    except CheckpointError as error:
        raise ConfigError(source, "policy.checkpoint", str(error)) from None
    return policy


@dataclass
class LabelEstimatorConfig:
    """``label_estimator:`` in a scenario (read when ``labels: estimated``).

    ``checkpoint``: a ``hybrid-ctrl train-labels`` checkpoint; empty: the shipped
    ``learned_prior/data/label-estimator.pt``. ``unsure``: what the policy reads for a pair that
    has not latched: one label name of each pair, that pair's 0/1 until it latches (the default
    ``[heavy, hard, non_slippery]``: the prior with which the shipped policy touched and lifted
    the most objects told nothing, docs/labels.md); empty: the estimator's current probabilities.
    ``confirm_ticks``: consecutive sure ticks before a pair latches. ``hold`` (s, 0: off): from
    the first contact the filter holds its command (its ``hold`` input) while hardness or
    slipperiness has not latched, for at most ``hold`` s, so the policy reads those labels
    before the grasp goes on."""

    checkpoint: str = ""
    unsure: List[str] = field(default_factory=lambda: ["heavy", "hard", "non_slippery"])
    confirm_ticks: int = CONFIRM_TICKS
    hold: float = 0.6  # s (0: never)


def estimator_checkpoint(config: LabelEstimatorConfig) -> Path:
    """The label-estimator checkpoint ``config`` names (the shipped one when empty)."""
    return Path(config.checkpoint) if config.checkpoint else DEFAULT_ESTIMATOR
