"""Command-line arguments shared by the ``hybrid-ctrl`` sub-commands, checked as they are parsed.

Numbers are range-checked by argparse types (``--trial -5`` is "argument --trial: expected an
integer >= 0, got '-5'", never a traceback); scenario flags are applied to the scenario before
it is validated, so ``--catalog FILE`` works with any user catalog; output paths are checked
before a long run starts.
"""

import argparse
import importlib.util
import math
from pathlib import Path
from typing import Optional, Sequence

from hybrid_ctrl.parallel import BACKENDS, Backend
from hybrid_ctrl.scenario import LABEL_SOURCES, Scenario, apply_labels, load_scenario, use_catalog, validate
from plant.config import ConfigError
from plant.objects import load_catalog


def integer(low: int = 0, high: Optional[int] = None):
    """An argparse type: an integer in [low, high]."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low or (high is not None and value > high):
            span = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"expected an integer {span}, got {text!r}")
        return value
    return parse


def number(low: float = 0.0, high: float = math.inf, low_open: bool = True):
    """An argparse type: a finite number in (low, high] (``[low, high]`` unless ``low_open``)."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        below = value <= low if low_open else value < low
        if not math.isfinite(value) or below or value > high:
            span = f"{'(' if low_open else '['}{low:g}, {high:g}]"
            raise argparse.ArgumentTypeError(f"expected a finite number in {span}, got {text!r}")
        return value
    return parse


def numbers(low: float = 0.0, high: float = math.inf):
    """An argparse type: comma-separated finite numbers in (low, high], at least one."""
    one = number(low, high)

    def parse(text: str) -> list:
        parts = [p for p in text.split(",") if p.strip()]
        if not parts:
            raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}")
        return [one(p.strip()) for p in parts]
    return parse


def output_file(suffixes: Sequence[str] = ()):
    """An argparse type: a file path to write (not a folder; with one of ``suffixes`` if given)."""
    def parse(text: str) -> Path:
        path = Path(text)
        if not text or path.is_dir():
            raise argparse.ArgumentTypeError(f"expected a file to write, got the folder {text!r}")
        if suffixes and path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(f"expected a file ending in {', '.join(suffixes)}, got {text!r}")
        return path
    return parse


def add_policy_args(parser) -> None:
    """``--checkpoint`` and ``--blend`` (the learned policy's; need ``--controller policy``)."""
    parser.add_argument("--checkpoint", default=None,
                        help="policy checkpoint (default: the scenario's policy.checkpoint, else the "
                             "shipped learned_prior/data/gcn-compact.pt); needs --controller policy")
    parser.add_argument("--blend", type=number(0.0, 1.0), default=None, help="policy blend in (0, 1] (default 1)")


def add_label_args(parser) -> None:
    """``--labels`` (given or estimated from touch) and ``--label-estimator`` (its checkpoint)."""
    parser.add_argument("--labels", choices=LABEL_SOURCES, default=None,
                        help="given: the catalog's labels; estimated: from touch (default: the scenario's)")
    parser.add_argument("--label-estimator", default=None,
                        help="label-estimator checkpoint for --labels estimated (default: the scenario's, else the "
                             "shipped learned_prior/data/label-estimator.pt)")
    parser.add_argument("--unsure", default=None, metavar="NAME,NAME,NAME",
                        help="what the policy reads for a pair not yet estimated (or with --labels unknown): one "
                             "label of each pair, e.g. heavy,hard,slippery, or 'probabilities' (the estimate's; "
                             "0.5 with --labels unknown) (default: the scenario's)")
    parser.add_argument("--hold", type=number(0.0, 10.0, low_open=False), default=None,
                        help="s: from first contact the filter holds while hardness or slipperiness is unsure, at "
                             "most this long (0: never; default: the scenario's label_estimator.hold)")


def label_overrides(args) -> dict:
    """``--labels``, ``--label-estimator``, ``--unsure`` and ``--hold`` as the keyword arguments
    of :func:`hybrid_ctrl.scenario.apply_labels` (None where a flag is not given)."""
    unsure = getattr(args, "unsure", None)
    return {"labels": getattr(args, "labels", None), "checkpoint": getattr(args, "label_estimator", None),
            "unsure": unsure_names(unsure) if unsure is not None else None, "hold": getattr(args, "hold", None)}


def unsure_names(text: str) -> list:
    """``--unsure``'s value as ``label_estimator.unsure``: names, or [] for ``probabilities``."""
    return [] if text.strip() == "probabilities" else [n.strip() for n in text.split(",") if n.strip()]


def add_scenario_args(parser, duration_default: Optional[float] = None) -> None:
    """``--scenario``, ``--catalog`` and ``--duration``, which every episode-running command takes."""
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: sims/default.yaml)")
    parser.add_argument("--catalog", default=None, help="object catalog YAML (default: the built-in one)")
    parser.add_argument("--duration", type=number(0.0), default=duration_default,
                        help="seconds per episode (default: the scenario's)")


def add_backend_args(parser, what: str = "episodes") -> None:
    """``--workers``, ``--backend local|ray`` and ``--ray-address`` (:mod:`hybrid_ctrl.parallel`)."""
    parser.add_argument("--workers", type=integer(1, 4096), default=None,
                        help=f"{what} at once: local, spawned processes (default 1); ray, tasks in flight "
                             "(default: as many as the cluster has CPUs)")
    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help="local: this machine; ray: a Ray cluster (pip install -e \".[ray]\")")
    parser.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                        help="the Ray cluster's head (ray start --head); default with --backend ray: a "
                             "local Ray instance on loopback")


def backend_from_args(args) -> Backend:
    """The :class:`~hybrid_ctrl.parallel.Backend` of ``--workers/--backend/--ray-address``."""
    if args.ray_address and args.backend != "ray":
        raise ConfigError("command line", "--ray-address", "is for the Ray backend (add --backend ray)")
    if args.backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ConfigError("command line", "--backend", 'ray needs Ray installed: pip install -e ".[ray]"')
    return Backend(args.backend, workers=args.workers, address=args.ray_address)


def batch_from_args(args) -> tuple:
    """(scenario, object names, backend) of a command that runs trials per object: the scenario
    of :func:`scenario_from_args`, ``--objects`` in its catalog, :func:`backend_from_args`."""
    scenario = scenario_from_args(args)
    objects = load_catalog(scenario.station.catalog or None).names(args.objects)
    return scenario, objects, backend_from_args(args)


def scenario_from_args(args, source: Optional[str] = None) -> Scenario:
    """The scenario of ``--scenario`` (the shipped default when absent) with the flags that are
    given applied (``--object``, ``--catalog``, ``--controller``, ``--checkpoint``, ``--blend``,
    ``--duration``, ``--takeover``, ``--labels``, ``--label-estimator``, ``--unsure``, ``--meshcat``,
    ``--out``), then validated as a whole. With ``--catalog`` and
    no ``--object``, a catalog without the scenario's object runs its first object (commands
    that take ``--objects`` choose their own)."""
    path = getattr(args, "scenario", None)
    source = source or str(path or "command line")
    scenario = load_scenario(path, check=False)
    for flag, apply in (("object", lambda v: setattr(scenario.station, "object", v)),
                        ("catalog", lambda v: setattr(scenario.station, "catalog", str(v))),
                        ("controller", lambda v: setattr(scenario, "controller", v)),
                        ("duration", lambda v: setattr(scenario, "duration", float(v))),
                        ("takeover", lambda v: setattr(scenario, "takeover", float(v))),
                        ("out", lambda v: setattr(scenario, "output_dir", str(v)))):
        value = getattr(args, flag, None)
        if value is not None:
            apply(value)
    if getattr(args, "meshcat", False):
        scenario.meshcat = True
    if getattr(args, "catalog", None) is not None and getattr(args, "object", None) is None:
        use_catalog(scenario, scenario.station.catalog)  # a user catalog without the scenario's object
    _apply_policy_args(scenario, args, source)
    apply_labels(scenario, **label_overrides(args))
    return validate(scenario, source)


def _apply_policy_args(scenario: Scenario, args, source: str) -> None:
    for flag, key in (("--checkpoint", "checkpoint"), ("--blend", "blend")):
        value = getattr(args, key, None)
        if value is None:
            continue
        if scenario.controller != "policy":
            raise ConfigError(source, flag, f"is for the policy controller, but the controller is "
                                            f"{scenario.controller!r} (add --controller policy)")
        setattr(scenario.policy, key, str(value) if key == "checkpoint" else float(value))
