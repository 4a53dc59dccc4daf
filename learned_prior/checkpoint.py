"""Checkpoints that carry their config, readable with ``torch.load(..., weights_only=True)``.

A checkpoint is one ``torch.save``'d dict of plain values and tensors only (no pickled
classes), so it loads with ``weights_only=True``::

    format            "hybrid-ctrl-checkpoint"     format_version   1
    model             the model's config as a dict (:func:`learned_prior.registry.config_to_dict`):
                      ``name`` (the registered model name), ``num_taxels``, ``use_labels`` and the
                      model's own fields (for TactileJointModel: gcn, fc, node_reduction, conv,
                      conv_options, in_channels, num_joints, num_labels, horizon, description;
                      a checkpoint without ``conv`` has GCNConv layers)
    layout            {name, fingerprint, num_taxels} of the skin layout it was trained on
    joint_names       the 16 input/output joints, in order (joint_0 .. joint_15)
    label_names       the 6 labels, in order (light, heavy, hard, soft, non_slippery, slippery)
    use_labels        bool (False: the no-label ablation)
    normalization     {tactile_mean, tactile_std, joints_mean, joints_std, target_mean,
                       target_std}: tensors (also in the state dict as buffers); {} for a model
                       without a ``normalization()`` method
    state_dict        the model's parameters and buffers (the normalised adjacency included)
    training          plain dict: data file, lr, batch, betas, eps, seed, epochs, preprocess
                      settings, train/validation trial ids, device, ...
    epoch, best_val, best_epoch, history   progress (history: per-epoch dicts)
    optimizer, rng    for resuming (Adam state; torch and shuffling-generator RNG states)
    project_version, torch_version, created

``load_checkpoint(path, layout, model_name)`` rebuilds the model through the registry
(:mod:`learned_prior.registry`) and refuses a checkpoint made for another skin layout
(fingerprint mismatch) or another model name with a :class:`CheckpointError` naming both, one
naming a model that is not registered with one naming it and the registered names (a model of
a plugin: import the plugin first, :func:`learned_prior.registry.load_plugins`), and a truncated
or corrupt file with one naming the file.

**Integrity.** ``torch.load`` does not check the CRC-32 that the zip container stores for each
member, so a file damaged inside its weights would load and run. :func:`read_checkpoint`
first reads every member and compares its CRC (``zipfile.ZipFile.testzip``, one pass over the
file): a mismatch is a CheckpointError naming the file and the member.

**Read once.** A scenario's policy reads its checkpoint through ``read_checkpoint(path,
cached=True)``: its validation (:func:`learned_prior.config.validate_policy`) reads and checks
the file, and the policy system built next (:func:`learned_prior.policy.policy_system`) gets
the same dict back while the file is unchanged, so the file is read and CRC-checked once.
Training, resuming and fine-tuning read afresh (they hand tensors to an optimiser).

**Sizes before allocation.** :func:`model_from_checkpoint` builds the stored config's model on
the ``meta`` device (shapes, no memory) and compares every parameter and buffer shape with the
stored state dict before it builds the real model; a missing key, an unexpected key or a shape
that differs is a CheckpointError naming the file, the key and both shapes (so a config that
says ``fc: [200000, 200000]`` over small weights fails at once instead of asking for 160 GB).
"""

from __future__ import annotations

import os
import time
import warnings
import zipfile
from importlib.metadata import version
from pathlib import Path
from typing import Dict, Mapping, Optional, Tuple

import torch

from learned_prior.demos import JOINT_NAMES, LABEL_NAMES
from learned_prior.graph import build_graph
from learned_prior.models import TactileJointModel
from learned_prior.registry import build_from_config, config_from_dict, config_to_dict, model_names

FORMAT = "hybrid-ctrl-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint is missing, unreadable, or made for another layout or model."""


def project_version() -> str:
    try:
        return version("hybrid-ctrl")
    except Exception:  # not installed
        return "unknown"


def layout_info(layout) -> dict:
    """``{name, fingerprint, num_taxels}`` of a SkinLayout (or of such a dict)."""
    if isinstance(layout, dict):
        return {"name": str(layout["name"]), "fingerprint": str(layout["fingerprint"]),
                "num_taxels": int(layout["num_taxels"])}
    return {"name": str(layout.name), "fingerprint": str(layout.fingerprint), "num_taxels": int(layout.num_taxels)}


def _plain(value):
    """Tuples -> lists, numpy scalars -> Python, Paths -> str (weights_only-safe values)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, (Path, str)):
        return str(value)  # also str subclasses (e.g. torch's TorchVersion), which weights_only refuses
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy arrays and scalars
        return _plain(value.tolist())
    return value


def make_checkpoint(model: torch.nn.Module, layout, training: Optional[dict] = None, **progress) -> dict:
    """The checkpoint dict of ``model`` (see the module docstring); ``progress``: epoch,
    best_val, best_epoch, history, optimizer (a state dict), rng (a dict of tensors)."""
    cfg = model.config
    info = layout_info(layout)
    if info["num_taxels"] != cfg.num_taxels:
        raise CheckpointError(f"model {cfg.name} has {cfg.num_taxels} nodes but layout {info['name']} "
                              f"has {info['num_taxels']} taxels")
    normalization = model.normalization() if hasattr(model, "normalization") else {}
    out = {"format": FORMAT, "format_version": FORMAT_VERSION, "model": _plain(config_to_dict(cfg)), "layout": info,
           "joint_names": list(JOINT_NAMES), "label_names": list(LABEL_NAMES), "use_labels": bool(cfg.use_labels),
           "normalization": normalization,
           "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
           "training": _plain(training or {}), "project_version": project_version(),
           "torch_version": str(torch.__version__), "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    for key in ("epoch", "best_val", "best_epoch", "history"):
        out[key] = _plain(progress.get(key))
    out["optimizer"] = progress.get("optimizer")
    out["rng"] = progress.get("rng")
    return out


def save_checkpoint(path, model: torch.nn.Module, layout, training: Optional[dict] = None,
                    **progress) -> Path:
    """Write atomically (temp file beside it, then ``os.replace``)."""
    return write_checkpoint(path, make_checkpoint(model, layout, training, **progress))


def write_checkpoint(path, checkpoint: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        torch.save(checkpoint, tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def check_integrity(path) -> None:
    """Raise CheckpointError unless ``path`` is a zip whose every member matches its CRC-32."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:  # truncated, garbage, unreadable
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt?): "
                              f"{type(error).__name__}: {error}") from None
    if bad is not None:
        raise CheckpointError(f"{path}: corrupt: CRC mismatch in member {bad!r} (the file changed after it "
                              f"was written; restore or retrain it)")


_KEPT: Dict[str, Tuple[tuple, dict]] = {}  # read_checkpoint(cached=True): {"last": (file identity, dict)}


def _identity(path: Path, map_location) -> tuple:
    """What says a file is unchanged: its resolved path, device, inode, size, mtime and ctime
    (ns) from one ``stat``, and the ``map_location`` it was read with."""
    st = path.stat()
    return (str(path.resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns, str(map_location))


def clear_checkpoint_cache() -> None:
    """Drop the checkpoint kept by ``read_checkpoint(..., cached=True)``."""
    _KEPT.clear()


def read_checkpoint(path, map_location="cpu", cached: bool = False) -> dict:
    """The checkpoint dict, CRC-checked (:func:`check_integrity`), loaded with
    ``weights_only=True`` and checked for its format and the types of its entries.

    ``cached``: the dict last read with ``cached=True`` is returned again, without reading
    the file, while the file is the same (:func:`_identity`: path, inode, size, mtime, ctime),
    so a scenario's validation, its policy system and every later episode in the process read
    and CRC-check it once. One file is kept (:func:`clear_checkpoint_cache` drops it); the dict
    is shared by every cached reader: read it, do not change it (a model built from it copies
    the weights)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if cached:
        identity = _identity(path, map_location)
        kept = _KEPT.get("last")
        if kept is not None and kept[0] == identity:
            return kept[1]
        ckpt = read_checkpoint(path, map_location)
        _KEPT["last"] = (identity, ckpt)  # a file that fails its checks is not kept
        return ckpt
    ckpt = read_format(path, FORMAT, FORMAT_VERSION, ("model", "layout", "state_dict", "label_names"),
                       "hybrid-ctrl checkpoint", map_location)
    _check_entries(ckpt, path)
    if tuple(ckpt["label_names"]) != LABEL_NAMES:
        raise CheckpointError(f"{path}: label order {ckpt['label_names']} differs from {list(LABEL_NAMES)}")
    return ckpt


def read_format(path, fmt: str, version: int, required, kind: str, map_location="cpu") -> dict:
    """The dict a checkpoint file of format ``fmt`` holds: CRC-checked (:func:`check_integrity`),
    loaded with ``weights_only=True``, its ``format``, ``format_version`` and ``required`` keys
    checked; CheckpointError naming the file otherwise (``kind`` names what was expected)."""
    check_integrity(path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as error:  # truncated zip, garbage, unsafe pickle, ...
        lines = [line.strip() for line in str(error).splitlines() if line.strip()]
        unsafe = [line for line in lines if "WeightsUnpickler error" in line]
        detail = unsafe[0] if unsafe else (lines[0] if lines else "")
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt?): "
                              f"{type(error).__name__}: {detail}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != fmt:
        raise CheckpointError(f"{path}: not a {kind} (no format {fmt!r})")
    if ckpt.get("format_version") != version:
        raise CheckpointError(f"{path}: {kind} format_version {ckpt.get('format_version')!r} is not "
                              f"supported (this reader reads {version})")
    for key in required:
        if key not in ckpt:
            raise CheckpointError(f"{path}: checkpoint lacks {key!r}")
    return ckpt


def _check_entries(ckpt: dict, path) -> None:
    """CheckpointError naming the entry whose type or keys do not follow the format."""
    model, layout, state = ckpt["model"], ckpt["layout"], ckpt["state_dict"]
    if not isinstance(model, dict) or not isinstance(model.get("name"), str):
        raise CheckpointError(f"{path}: model: expected a dict with a string 'name', got {_brief(model)}")
    if not isinstance(layout, dict) or any(k not in layout for k in ("name", "fingerprint", "num_taxels")):
        raise CheckpointError(f"{path}: layout: expected a dict with name, fingerprint and num_taxels, "
                              f"got {_brief(layout)}")
    if not isinstance(state, dict):
        raise CheckpointError(f"{path}: state_dict: expected a dict of tensors, got {_brief(state)}")
    for key, value in state.items():
        if not isinstance(value, torch.Tensor):
            raise CheckpointError(f"{path}: state_dict[{key!r}]: expected a tensor, got {_brief(value)}")
    if not isinstance(ckpt["label_names"], (list, tuple)):
        raise CheckpointError(f"{path}: label_names: expected a list, got {_brief(ckpt['label_names'])}")


def _brief(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def check_compatible(ckpt: dict, path, layout=None, model_name: Optional[str] = None) -> None:
    """Raise CheckpointError unless ``ckpt`` is for ``layout`` (fingerprint) and ``model_name``."""
    saved = ckpt["layout"]
    if layout is not None:
        fingerprint = layout if isinstance(layout, str) else layout.fingerprint
        name = "" if isinstance(layout, str) else f" {layout.name!r}"
        if fingerprint != saved["fingerprint"]:
            raise CheckpointError(f"{path}: checkpoint was trained for skin layout {saved['name']!r} (fingerprint "
                                  f"{saved['fingerprint']}), but the given layout{name} has fingerprint "
                                  f"{fingerprint}: retrain on demonstrations recorded with this layout")
    if model_name is not None and model_name != ckpt["model"]["name"]:
        raise CheckpointError(f"{path}: checkpoint holds model {ckpt['model']['name']!r}, not the requested "
                              f"{model_name!r}")


def state_shapes(module: torch.nn.Module) -> Dict[str, Tuple[int, ...]]:
    """``{key: shape}`` of a module's state dict (parameters and persistent buffers)."""
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def check_state(state: Mapping[str, torch.Tensor], expected: Mapping[str, Tuple[int, ...]], path,
                name: str) -> None:
    """CheckpointError naming ``path``, the key and both shapes unless the stored ``state``
    has exactly the keys of ``expected`` (a model's :func:`state_shapes`) with those shapes."""
    for key, shape in expected.items():
        if key in state and tuple(state[key].shape) != tuple(shape):
            raise CheckpointError(f"{path}: state_dict[{key!r}]: stored shape {list(state[key].shape)}, but "
                                  f"the stored model config gives {list(shape)}")
    missing = [k for k in expected if k not in state]
    if missing:
        raise CheckpointError(f"{path}: state_dict lacks {len(missing)} key(s) of model {name!r}, first "
                              f"{missing[0]!r} (shape {list(expected[missing[0]])})")
    unexpected = [k for k in state if k not in expected]
    if unexpected:
        raise CheckpointError(f"{path}: state_dict has {len(unexpected)} key(s) that model {name!r} lacks, "
                              f"first {unexpected[0]!r} (stored shape {list(state[unexpected[0]].shape)})")


def expected_state_shapes(config) -> Optional[Dict[str, Tuple[int, ...]]]:
    """The state-dict shapes of the model ``config`` describes, from a build on the ``meta``
    device (nothing allocated); None for a model class that cannot be built there."""
    try:
        return state_shapes(build_from_config(config, None, device="meta"))
    except Exception:  # a plugin model that does real work in its constructor: checked after building
        return None


def _require_registered(ckpt: dict, path) -> str:
    name = ckpt["model"].get("name")
    if name not in model_names():
        plugins = (ckpt.get("training") or {}).get("plugins") or []
        hint = f" (it was trained with the plugins {', '.join(map(str, plugins))})" if plugins else ""
        raise CheckpointError(f"{path}: checkpoint holds model {name!r}, which is not registered{hint}; "
                              f"registered: {', '.join(model_names())}; import the file or module that "
                              f"registers it first (scenario policy.plugins, hybrid-ctrl train --plugin)")
    return name


def check_fits(ckpt: dict, path="<checkpoint>") -> Tuple[object, Optional[Dict[str, Tuple[int, ...]]]]:
    """(the stored model config, its state-dict shapes or None) after checking, on the ``meta``
    device, that the stored weights have exactly those shapes (:func:`check_state`); a model
    that is not registered or a config that does not parse is a CheckpointError naming it."""
    name = _require_registered(ckpt, path)
    try:
        config = config_from_dict(ckpt["model"])
    except (TypeError, KeyError, ValueError) as error:
        raise CheckpointError(f"{path}: model: the stored config of {name!r} is invalid: "
                              f"{type(error).__name__}: {str(error).splitlines()[0]}") from None
    expected = expected_state_shapes(config)
    if expected is not None:
        check_state(ckpt["state_dict"], expected, path, name)
    return config, expected


def model_from_checkpoint(ckpt: dict, path="<checkpoint>", device="cpu", graph=None) -> torch.nn.Module:
    """The checkpoint's model, rebuilt through the registry (``graph``: the layout's TaxelGraph,
    passed to the model's constructor; the stored state dict wins), in eval mode on ``device``.

    The stored config's shapes are compared with the stored weights first (:func:`check_fits`),
    so a config that does not fit its weights allocates nothing."""
    config, expected = check_fits(ckpt, path)
    name = config.name
    try:
        model = build_from_config(config, graph)
        if expected is None:
            check_state(ckpt["state_dict"], state_shapes(model), path, name)
        model.load_state_dict(ckpt["state_dict"])
    except CheckpointError:
        raise
    except (RuntimeError, TypeError, KeyError, ValueError) as error:
        raise CheckpointError(f"{path}: state does not fit model {name!r}: "
                              f"{str(error).splitlines()[0]}") from None
    return model.to(device).eval()


def load_checkpoint(path, layout=None, model_name: Optional[str] = None, device="cpu",
                    check_graph: bool = True, cached: bool = False) -> Tuple[torch.nn.Module, dict]:
    """(model in eval mode, checkpoint dict). ``layout``: a SkinLayout or a fingerprint;
    ``cached``: as :func:`read_checkpoint`'s (the dict is then shared: read only).

    With a SkinLayout its taxel graph is built and handed to the model's constructor; with
    ``check_graph`` it is also compared with the adjacency stored in a GCN checkpoint: a
    difference (the graph construction changed since training) is a warning and the stored one
    is used, so the model computes what it was trained to compute."""
    ckpt = read_checkpoint(path, cached=cached)
    check_compatible(ckpt, path, layout, model_name)
    graph = build_graph(layout) if layout is not None and not isinstance(layout, str) else None
    model = model_from_checkpoint(ckpt, path, device, graph)
    if check_graph and graph is not None and isinstance(model, TactileJointModel) and model.config.gcn:
        if not torch.allclose(graph.normalized, model.adjacency.cpu(), atol=1e-6):
            warnings.warn(f"{path}: the taxel graph of {layout.name!r} built now differs from the one stored "
                          f"in the checkpoint; using the stored one", stacklevel=2)
    return model, ckpt
