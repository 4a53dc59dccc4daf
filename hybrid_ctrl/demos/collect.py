"""Collect scripted demonstrations into one HDF5 file (format: ``learned_prior.demos``).

For each object and trial slot k = 0..trials-1, attempt a = 0..max_attempts-1 simulates
pose draw ``k + DRAW_STRIDE * a`` of the scenario's randomisation (seed ``--seed``), so a
slot's data depends only on (scenario, seed, object, k), never on the number of workers or
on the order they finish. The first successful attempt is kept (the paper keeps successful
trials only); ``keep_failed`` keeps the last attempt of a slot that never succeeded, marked
``success = False`` (for tests and debugging).

The slots run on a backend (:mod:`hybrid_ctrl.parallel`: this process, spawned processes or
a Ray cluster); the worker that simulated a slot also compresses it into the bytes of a
single-trial demos file, so compression runs in parallel and the worker needs no access to
``<out>`` (it may be on another machine).

**Crash safety.** The parent writes each finished trial as its own shard
``<out>.parts/<object>__<kkkk>.h5`` (temp file + fsync + os.replace) as its result arrives,
once per slot: a Ray task whose worker died is run again and its one result is stored once.
At the end, and on any exception or Ctrl-C, the parent merges ``<out>`` and the shards into a
temp file and os.replace's it over ``<out>``, then deletes the merged shards. A kill at any
moment leaves ``<out>`` either absent or the previous complete file, and every shard
complete; a rerun counts the trials in ``<out>`` and in the shards as done. Rewriting
``<out>`` copies stored chunks (no decompression), so the cost is linear.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import signal
import sys
import tempfile
from contextlib import closing
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, List, Optional

import numpy as np
from tqdm import tqdm

from hybrid_ctrl import __version__
from hybrid_ctrl.controller import labels_ahead
from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.parallel import Backend, as_completed
from hybrid_ctrl.scenario import apply_labels, load_scenario, use_catalog, validate
from learned_prior.demos import (
    DemoFormatError,
    Header,
    Trial,
    complete_ids,
    merge_demos,
    open_demos,
    trial_id,
    write_demos,
)
from plant.config import ConfigError
from plant.objects import load_catalog
from plant.skin_layout import load_layout

DRAW_STRIDE = 1000  # pose draw of (slot k, attempt a) = k + DRAW_STRIDE * a
SUMMARY_ATTRS = ("success", "palm_distance", "orientation_error_deg", "peak_total_normal_force",
                 "compression_peak_mm", "lift", "wall_time")


@dataclass
class CollectConfig:
    out: Path
    objects: str = "train"
    trials: int = 10
    workers: int = 1  # local processes, when no backend is given
    backend: Optional[Backend] = None  # where the slots run (default: ``workers`` local processes)
    scenario: Optional[str] = None
    controller: Optional[str] = "expert"  # replaces the scenario's controller (None: keep it)
    catalog: Optional[str] = None
    seed: int = 0
    duration: float = 17.0
    max_attempts: int = 3
    keep_failed: bool = False
    progress: bool = True
    # replaces what it names of the scenario's labels and label_estimator (hybrid_ctrl.scenario.apply_labels)
    label_overrides: dict = field(default_factory=dict)


@dataclass
class CollectResult:
    out: Path
    done_before: List[str] = field(default_factory=list)
    collected: List[str] = field(default_factory=list)
    failed: List[str] = field(default_factory=list)  # slots with no successful attempt
    episodes: int = 0


def base_scenario(cfg: CollectConfig):
    """The scenario every trial starts from (no recording, no Meshcat, the given seed/duration)."""
    scenario = load_scenario(cfg.scenario, check=False)
    if cfg.controller:
        scenario.controller = cfg.controller
    if cfg.catalog:
        use_catalog(scenario, cfg.catalog)
    scenario.duration = float(cfg.duration)
    scenario.recording = False
    scenario.meshcat = False
    scenario.randomization.seed = int(cfg.seed)
    apply_labels(scenario, **cfg.label_overrides)
    return validate(scenario, str(cfg.scenario or "collect"))


def collection_key(scenario) -> str:
    """Hash of the scenario (object left out) and seed: trials from one key may share a file."""
    data = asdict(scenario)
    data["station"]["object"] = None
    data.pop("output_dir", None)
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def header_for(scenario) -> Header:
    layout = load_layout(scenario.station.skin_layout)
    data = asdict(scenario)
    data["station"]["object"] = None
    return Header.from_layout(layout, version=__version__, seed=scenario.randomization.seed,
                              scenario=json.dumps(data), collection_key=collection_key(scenario),
                              source="sim")


def trial_from_summary(tid: str, summary: dict, attrs: dict) -> Trial:
    """A demos.Trial from a ``run_episode(..., record=True)`` summary."""
    tr = summary["trajectory"]
    T = len(tr["time"])
    return Trial(tid, np.asarray(tr["time"]) - tr["time"][0], tr["q_measured"], tr["q_commanded"],
                 np.asarray(tr["tactile"]).reshape(T, -1, 3), np.asarray(summary["labels"], float),
                 tr["object_pose"], tr["finger_force"], attrs)


def run_slot(scenario, obj: str, k: int, max_attempts: int, keep_failed: bool,
             episode_fn: Optional[Callable] = None) -> dict:
    """Simulate slot (obj, k) until an attempt succeeds; runs in a worker."""
    episode_fn = episode_fn or run_episode
    scenario = copy.deepcopy(scenario)
    scenario.station.object = obj
    last = None
    for attempt in range(max_attempts):
        draw = k + DRAW_STRIDE * attempt
        try:
            summary = episode_fn(scenario, None, trial=draw, record=True)
        except RuntimeError:  # the simulation failed (e.g. diverged): a failed attempt
            continue
        attrs = {key: (np.nan if summary.get(key) is None else summary[key]) for key in SUMMARY_ATTRS}
        attrs.update(object=obj, label_class=summary["label_class"], trial=k, attempt=attempt, draw=draw,
                     seed=scenario.randomization.seed, version=__version__, source="sim:" + scenario.controller,
                     scenario=json.dumps(asdict(scenario)),
                     # q_commanded is the expert's label, already label_horizon ahead: no target shift
                     target_ahead=labels_ahead(scenario))
        last = (summary, attrs)
        if summary["success"]:
            return {"trial": trial_from_summary(trial_id(obj, k), summary, attrs), "episodes": attempt + 1}
    trial = trial_from_summary(trial_id(obj, k), *last) if keep_failed and last else None
    return {"trial": trial, "episodes": max_attempts, "failed": True}


def _worker_init() -> None:
    """Workers leave Ctrl-C to the parent, which stops them (and merges what is done)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def shard_bytes(header: Header, trial: Trial) -> bytes:
    """The bytes of a single-trial demos file holding ``trial`` (compressed as ``write_demos`` does)."""
    with tempfile.TemporaryDirectory(prefix="hybrid-ctrl-shard-") as folder:
        return write_demos(Path(folder) / "shard.h5", header, [trial]).read_bytes()


def _run_job(args) -> tuple:
    """One slot, simulated and compressed where it runs; -> (obj, k, reply with the shard's
    bytes, or None when nothing is stored)."""
    scenario, obj, k, max_attempts, keep_failed, episode_fn, header = args
    reply = run_slot(scenario, obj, k, max_attempts, keep_failed, episode_fn)
    trial = reply.pop("trial")
    reply["shard"] = None if trial is None else shard_bytes(header, trial)
    return obj, k, reply


def _store_shard(path: Path, data: bytes) -> None:
    """Write a shard's bytes atomically: temp file beside it, fsync, os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _shard_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _shard_path(out: Path, tid: str) -> Path:
    return _shard_dir(out) / (tid.replace("/", "__") + ".h5")


def _check_key(path: Path, key: str) -> None:
    found = open_demos(path).header.attrs.get("collection_key")
    if found is None:
        raise ConfigError(str(path), "", "holds no collection key (imported or foreign data); collect into "
                                         "another --out (files can be merged with learned_prior.demos.merge_demos)")
    if found != key:
        raise ConfigError(str(path), "", f"was collected with another scenario or seed (collection key "
                                         f"{found}, this run {key}); use another --out or the same settings")


def _done_ids(out: Path, key: str) -> tuple:
    """(ids in out, {id: shard path}) of finished trials; stale temp files are removed."""
    in_out = []
    for stale in out.parent.glob(f".{out.name}.tmp-*"):  # left by a kill during a merge
        stale.unlink()
    if out.is_file():
        _check_key(out, key)
        in_out = complete_ids(out)
    shards = {}
    parts = _shard_dir(out)
    if parts.is_dir():
        for stale in parts.glob(".*.tmp-*"):
            stale.unlink()
        for shard in sorted(parts.glob("*.h5")):
            try:
                ids = complete_ids(shard)
            except DemoFormatError as error:  # cannot happen with atomic writes; redo it anyway
                print(f"warning: ignoring {error}", file=sys.stderr)
                shard.unlink()
                continue
            _check_key(shard, key)
            shards.update({tid: shard for tid in ids if tid not in in_out})
    return in_out, shards


def finalize(out: Path, header: Header, key: str) -> List[str]:
    """Merge ``out`` and its shards into ``out`` (atomically); delete merged shards. -> ids."""
    in_out, shards = _done_ids(out, key)
    if shards:
        merge_demos(out, header, ([out] if out.is_file() else []) + sorted(set(shards.values())))
    elif not out.is_file():
        write_demos(out, header, [])
    parts = _shard_dir(out)
    if parts.is_dir():
        for shard in parts.glob("*.h5"):
            shard.unlink()
        try:
            parts.rmdir()
        except OSError:  # something else was put there: leave it
            pass
    return sorted(in_out + list(shards))


def collect(cfg: CollectConfig, episode_fn: Optional[Callable] = None) -> CollectResult:
    """Collect the missing trials of ``cfg`` into ``cfg.out``; see the module docstring."""

    if not 1 <= cfg.trials <= DRAW_STRIDE:
        raise ConfigError("collect", "trials", f"expected 1..{DRAW_STRIDE}, got {cfg.trials}")
    if cfg.max_attempts < 1 or cfg.workers < 1:
        raise ConfigError("collect", "max_attempts/workers", "expected at least 1")
    backend = cfg.backend or Backend(workers=cfg.workers)
    out = Path(cfg.out)
    scenario = base_scenario(cfg)
    objects = load_catalog(scenario.station.catalog or None).names(cfg.objects)
    key, header = collection_key(scenario), header_for(scenario)
    in_out, shards = _done_ids(out, key)
    done = set(in_out) | set(shards)
    jobs = [(o, k) for o in objects for k in range(cfg.trials) if trial_id(o, k) not in done]
    result = CollectResult(out, done_before=sorted(done & {trial_id(o, k) for o in objects for k in range(cfg.trials)}))

    bar = tqdm(total=len(objects) * cfg.trials, initial=len(result.done_before), unit="trial",
               desc="collect", disable=not cfg.progress, file=sys.stderr)

    def record(obj, k, reply):
        result.episodes += reply["episodes"]
        tid = trial_id(obj, k)
        if reply.get("failed"):
            result.failed.append(tid)
        if reply["shard"] is not None:
            _store_shard(_shard_path(out, tid), reply["shard"])
            result.collected.append(tid)
        bar.set_postfix(stored=len(result.collected), failed=len(result.failed), refresh=False)
        bar.update(1)

    try:
        args = [(scenario, o, k, cfg.max_attempts, cfg.keep_failed, episode_fn, header) for o, k in jobs]
        with closing(as_completed(_run_job, args, backend, initializer=_worker_init)) as finished:
            for _, (obj, k, reply) in finished:  # on Ctrl-C or an error: closing stops the running episodes
                record(obj, k, reply)
    finally:
        bar.close()
        finalize(out, header, key)
    return result
