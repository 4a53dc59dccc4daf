"""Policy models by name: the interface a model implements and the registry that builds it.

**The interface** (:class:`PolicyModel`). A policy model is a torch ``nn.Module`` with

- ``config``: its config dataclass (one class per model class), with at least the fields
  ``name: str``, ``num_taxels: int`` and ``use_labels: bool``, which the builder sets (the
  registered name, the layout's N, and False for the no-label ablation); the rest are the
  model's own hyper-parameters, stored in every checkpoint;
- ``forward(tactile (B, N, 3), joints (B, 16), labels (B, 6)) -> (B, 16)``: newtons (s1, s2,
  f_n per taxel), rad, 0/1 -> the joint targets 10 steps (0.1 s) ahead, rad;
- ``set_normalization(tactile (n, N, 3), joints (n, 16), target (n, 16))``: called by training
  once, with the training split, before the first step; the model keeps whatever it needs to
  standardise its inputs and de-standardise its output (:class:`learned_prior.models.NormalizedModel`
  keeps the means and standard deviations as buffers).

A model class is built as ``ModelClass(config, graph)``: ``graph`` is the skin layout's
:class:`~learned_prior.graph.TaxelGraph` (``edge_index``, ``normalized``, ...), or None when a
checkpoint is loaded without a layout, in which case the state dict restores what the model
keeps of the graph in buffers. Training minimises the MSE of ``(forward(...) - target) /
target_std`` (the training split's floored per-joint std), so ``forward`` is all a model needs.

**Registering**, as LeRobot registers its policy classes::

    @dataclass(frozen=True)
    class MeanPoolConfig:
        name: str = "mean-pool"
        num_taxels: int = 384
        use_labels: bool = True
        hidden: int = 64

    @register_model("mean-pool", MeanPoolConfig)
    class MeanPool(nn.Module):
        def __init__(self, config, graph=None): ...

``register_model(name, config_class, **defaults)`` (``defaults`` replace the config class's
defaults for this name: the presets) returns the class unchanged; :func:`build_model` builds
one by name for a layout, :func:`model_names` lists them. A checkpoint carries the name and
the config as a dict (:func:`config_to_dict`) and is rebuilt through :func:`build_from_config`.
Registered here: the paper's ``model-i`` .. ``model-iv`` and ``gcn-compact``, the presets of
:class:`~learned_prior.models.TactileJointModel` (:data:`learned_prior.models.MODELS`).

**Plugins.** :func:`load_plugins` imports a user's file (``my_models.py``) or module
(``my_pkg.models``) so that what it registers can be trained and loaded: the scenario key
``policy.plugins`` and ``hybrid-ctrl train --plugin``. A plugin is loaded once per process
and kept: a scenario's validation imports it, and its policy system and every later build find
it loaded (a file already imported under its own module name, e.g. by pytest, is not run
again).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import sys
import typing
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Dict, List, Mapping, Protocol, Sequence, Tuple, runtime_checkable

import torch
from torch import nn

from learned_prior.graph import build_graph
from learned_prior.models import MODELS, ModelConfig, TactileJointModel

REQUIRED_FIELDS = ("name", "num_taxels", "use_labels")


@runtime_checkable
class PolicyModel(Protocol):
    """What the policy, training and checkpoints use of a model (see the module docstring)."""

    config: Any

    def forward(self, tactile: torch.Tensor, joints: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        ...

    def set_normalization(self, tactile: torch.Tensor, joints: torch.Tensor, target: torch.Tensor) -> Any:
        ...


@dataclass(frozen=True)
class RegisteredModel:
    """One registry entry: the model class, its config class and this name's defaults."""

    name: str
    model_class: type
    config_class: type
    defaults: Mapping[str, Any]


_REGISTRY: Dict[str, RegisteredModel] = {}


class PluginError(ValueError):
    """A plugin file or module could not be imported."""


def register_model(name: str, config_class: type, **defaults):
    """Class decorator: register ``model_class`` under ``name``, built from ``config_class``
    (a dataclass with the fields ``name``, ``num_taxels``, ``use_labels``) with ``defaults``
    replacing its field defaults. A name is registered once; registering the same class again
    (a module imported twice) replaces the entry."""
    if not dataclasses.is_dataclass(config_class) or not isinstance(config_class, type):
        raise TypeError(f"register_model({name!r}): the config class must be a dataclass, got {config_class!r}")
    fields = {f.name for f in dataclasses.fields(config_class)}
    missing = [f for f in REQUIRED_FIELDS if f not in fields]
    if missing:
        raise TypeError(f"register_model({name!r}): {config_class.__name__} lacks the field(s) {', '.join(missing)}")
    unknown = sorted(set(defaults) - fields)
    if unknown:
        raise TypeError(f"register_model({name!r}): {config_class.__name__} has no field(s) {', '.join(unknown)}")

    def decorator(model_class: type) -> type:
        if not (isinstance(model_class, type) and issubclass(model_class, nn.Module)):
            raise TypeError(f"register_model({name!r}): {model_class!r} is not a torch.nn.Module class")
        known = _REGISTRY.get(name)
        if known is not None and _qualified(known.model_class) != _qualified(model_class):
            raise ValueError(f"model name {name!r} is already registered to {_qualified(known.model_class)}")
        _REGISTRY[name] = RegisteredModel(name, model_class, config_class, dict(defaults))
        return model_class

    return decorator


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def model_names() -> Tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(_REGISTRY)


def registered(name: str) -> RegisteredModel:
    """The entry for ``name``; KeyError naming it and the registered names otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"no model named {name!r}; known: {', '.join(_REGISTRY)} (a model of your own: "
                       f"register it with learned_prior.registry.register_model in a plugin file)") from None


def make_config(name: str, num_taxels: int, use_labels: bool = True, **overrides):
    """The config of model ``name`` for ``num_taxels`` nodes; ``overrides`` replace fields
    (a field the config lacks is a ValueError naming its fields)."""
    entry = registered(name)
    fields = [f.name for f in dataclasses.fields(entry.config_class)]
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"model {name!r} ({entry.config_class.__name__}) has no field(s) {', '.join(unknown)}; "
                         f"its fields: {', '.join(fields)}")
    values = {**entry.defaults, **overrides, "name": name, "num_taxels": int(num_taxels),
              "use_labels": bool(use_labels)}
    return config_from_dict(values)


def config_to_dict(config) -> dict:
    """A config as plain data (tuples as lists), what a checkpoint stores under ``model``."""
    if hasattr(config, "to_dict"):
        return config.to_dict()
    return _lists(dataclasses.asdict(config))


def _lists(value):
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_lists(v) for v in value]
    return value


def config_from_dict(data: Mapping[str, Any]):
    """The config dataclass of the model ``data["name"]`` from plain data (keys the class does
    not have are dropped; lists become tuples where the field is a tuple)."""
    entry = registered(data["name"])
    cls = entry.config_class
    if hasattr(cls, "from_dict"):
        return cls.from_dict(dict(data))
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            value = data[f.name]
            if typing.get_origin(hints.get(f.name)) is tuple and isinstance(value, list):
                value = tuple(value)
            values[f.name] = value
    return cls(**values)


def build_from_config(config, graph=None, device=None) -> nn.Module:
    """The registered model ``config.name`` for ``config`` (``graph``: the layout's TaxelGraph
    or None); ``device="meta"`` allocates nothing where the model allows it."""
    entry = registered(config.name)
    if device is not None and torch.device(device).type == "meta":
        with torch.device("meta"):
            return entry.model_class(config, graph)
    model = entry.model_class(config, graph)
    return model.to(device) if device is not None else model


def build_model(name: str, layout, use_labels: bool = True, device=None, graph=None, **overrides) -> nn.Module:
    """Model ``name`` for a skin layout (its taxel graph built here unless ``graph`` is given);
    ``overrides`` replace config fields (e.g. ``fc=(64, 32)``, ``conv="GraphConv"``)."""
    config = make_config(name, layout.num_taxels, use_labels, **overrides)
    return build_from_config(config, graph if graph is not None else build_graph(layout), device)


# ----------------------------------------------------------------------------- plugins


_PLUGINS: Dict[str, ModuleType] = {}  # loaded plugins by key (a file's resolved path, a module's name)


def load_plugins(plugins: Sequence[str]) -> List[ModuleType]:
    """Import each plugin (a ``.py`` file path, or a module name importable from ``sys.path``),
    in order, and return the modules; PluginError naming the plugin when one fails."""
    return [load_plugin(p) for p in plugins]


def load_plugin(plugin: str) -> ModuleType:
    """One plugin: a file path (anything ending in ``.py`` or naming an existing file) or a
    module name. Loaded once per process: the module is kept by its key (a file's resolved
    path, a module's name) and a later call with the same key returns it without importing or
    searching again; a plugin that fails to import is not kept. A file is imported under a
    module name made from its resolved path."""
    plugin = str(plugin)
    path = Path(plugin)
    is_file = plugin.endswith(".py") or path.is_file()
    key = f"file:{path.resolve()}" if is_file else f"module:{plugin}"
    module = _PLUGINS.get(key)
    if module is not None:
        return module
    if is_file:
        module = _load_file(path)
    else:
        try:
            module = importlib.import_module(plugin)
        except ImportError as error:
            raise PluginError(f"plugin {plugin!r}: no such file, and not an importable module ({error})") from None
    _PLUGINS[key] = module
    return module


def _load_file(path: Path) -> ModuleType:
    if not path.is_file():
        raise PluginError(f"plugin {str(path)!r}: no such file")
    resolved = path.resolve()
    for module in list(sys.modules.values()):  # imported already, e.g. as a test module
        file = getattr(module, "__file__", None)
        if file and Path(file).resolve() == resolved:
            return module
    name = f"hybrid_ctrl_plugin_{resolved.stem}_{hashlib.sha1(str(resolved).encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, resolved)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise PluginError(f"plugin {str(path)!r} failed to import: {type(error).__name__}: {error}") from error
    return module


# ----------------------------------------------------------------------------- built-ins

for _name, _preset in MODELS.items():
    register_model(_name, ModelConfig, **{f.name: getattr(_preset, f.name) for f in dataclasses.fields(_preset)
                                         if f.name not in REQUIRED_FIELDS})(TactileJointModel)
