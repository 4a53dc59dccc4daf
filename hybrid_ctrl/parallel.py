"""Running many independent tasks (episodes) on a backend, with a progress bar.

A caller passes ``(function, tasks)`` and a :class:`Backend`; :func:`parallel_map` returns
``[function(t) for t in tasks]`` in order, :func:`as_completed` yields ``(index, result)`` as
each task finishes. Backends:

- ``local``: in this process with one worker, else in spawned processes on this machine. A
  task whose worker process dies (killed, out of memory, a crash in native code) is run again
  in a fresh pool with every task that was in flight with it, up to ``max_retries`` times, as on
  Ray; each task's result is taken once. Workers ignore Ctrl-C (the terminal sends it to the
  whole group): the caller stops them; an error, an interrupt (Ctrl-C, SIGTERM) or closing the
  iterator early kills the running workers, so none outlives the caller's command;
- ``ray``: as Ray tasks, on the cluster at ``address`` (``ray start --head`` on one machine,
  ``ray start --address HEAD:6379`` on the others) or, without an address, on a local Ray
  instance that listens on loopback only. A task whose worker process dies (a crashed or lost
  machine, a killed process) is run again, up to ``max_retries`` times; each task's result is
  taken once, so nothing is lost or counted twice. Exceptions the function raises are not
  retried: they reach the caller as with the local backend.

pydrake diagrams, contexts and simulators do not pickle, so every task travels with its
scenarios as YAML text (``yaml_dump_typed``; a task is a :class:`Scenario` or a tuple holding
some) and the worker loads them (``yaml_load_typed``) and builds its own diagram. Both
backends do this, so they run the same episodes: results are equal for the same seeds
(wall-clock fields aside). ``function`` must be importable (module level) or, for Ray,
picklable by cloudpickle. Files a scenario names (catalogs, limits, checkpoints, layouts)
are read by the worker: on a cluster every machine needs them at the same path (a Ray worker
starts each task in the caller's working directory when that folder exists there).
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import signal
import tempfile
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import closing
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any, Callable, Iterator, List, Optional, Sequence, Tuple

from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from tqdm import tqdm

from hybrid_ctrl.scenario import Scenario

BACKENDS = ("local", "ray")
LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class Backend:
    """Where tasks run.

    ``kind``: ``local`` or ``ray``. ``workers``: local, the number of processes (None: 1);
    ray, the most tasks in flight at once (None: as many as the cluster schedules, one CPU
    each) and the CPUs of a local instance (None: this machine's). ``address``: ray, the
    cluster's ``HOST:PORT`` (None: start a local instance). ``max_retries``: how many times a
    task whose worker died is run again (both backends)."""

    kind: str = "local"
    workers: Optional[int] = None
    address: Optional[str] = None
    max_retries: int = 3

    def __post_init__(self):
        if self.kind not in BACKENDS:
            raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {self.kind!r}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers: expected at least 1, got {self.workers}")
        if self.address is not None and self.kind != "ray":
            raise ValueError("address: only the ray backend connects to a cluster")
        if self.max_retries < 0:
            raise ValueError(f"max_retries: expected at least 0, got {self.max_retries}")


def as_backend(backend: Backend | int | None) -> Backend:
    """``backend`` itself, or the local backend with that many workers (an int; None: 1)."""
    return backend if isinstance(backend, Backend) else Backend("local", workers=int(backend or 1))


@dataclass(frozen=True)
class _ScenarioText:
    yaml: str


def pack(task):
    """``task`` with every :class:`Scenario` (the task, or an item of a tuple) as YAML text."""
    if isinstance(task, Scenario):
        return _ScenarioText(yaml_dump_typed(task))
    if isinstance(task, tuple):
        return tuple(pack(item) for item in task)
    return task


def unpack(task):
    """The inverse of :func:`pack`: scenarios loaded back from their YAML text."""
    if isinstance(task, _ScenarioText):
        return yaml_load_typed(schema=Scenario, data=task.yaml)
    if isinstance(task, tuple):
        return tuple(unpack(item) for item in task)
    return task


def text_file(text: str, suffix: str = ".txt") -> Path:
    """``text`` as a file on the machine this runs on: in its temp folder, named by the text's
    hash, written once (atomically, so workers writing the same one at once are safe). For a
    task that carries a file's content because its worker may not see the caller's files."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:24]
    path = Path(tempfile.gettempdir()) / "hybrid-ctrl-files" / f"{digest}{suffix}"
    if not path.is_file():
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    return path


def _call(function: Callable, task) -> Any:
    return function(unpack(task))


def _call_indexed(job: tuple) -> tuple:
    function, index, task = job
    return index, _call(function, task)


def _call_in_ray(function: Callable, task, cwd: str) -> Any:
    """One Ray task: in the caller's working directory where this machine has it."""
    if os.path.isdir(cwd) and os.getcwd() != cwd:
        os.chdir(cwd)
    return _call(function, task)


def as_completed(function: Callable, tasks: Sequence, backend: Backend | int | None = None,
                 initializer: Callable | None = None) -> Iterator[Tuple[int, Any]]:
    """``(i, function(tasks[i]))`` for every task, each once, in the order they finish.

    ``initializer`` runs once in each spawned local process (not in this process, not on
    Ray). Closing the iterator early (an exception, Ctrl-C) stops the running tasks."""
    backend = as_backend(backend)
    packed = [pack(task) for task in tasks]
    if backend.kind == "ray":
        return _ray_completed(function, packed, backend)
    return _local_completed(function, packed, backend.workers or 1, initializer, backend.max_retries)


def parallel_map(function: Callable, tasks: Sequence, backend: Backend | int | None = 1, progress: bool = False,
                 desc: str = "", unit: str = "task", initializer: Callable | None = None) -> List:
    """``[function(t) for t in tasks]`` in order, on ``backend`` (an int: that many local
    processes), with a progress bar when ``progress``; see :func:`as_completed`."""
    results: List = [None] * len(tasks)
    with tqdm(total=len(tasks), desc=desc, unit=unit, disable=not progress) as bar, \
            closing(as_completed(function, tasks, backend, initializer)) as finished:
        for index, result in finished:
            results[index] = result
            bar.update()
    return results


def _worker_start(initializer) -> None:
    """Every local worker: Ctrl-C (SIGINT, sent to the whole terminal group) and SIGTERM are the
    parent's to handle; the parent stops the workers itself. Then the caller's initializer."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if initializer is not None:
        initializer()


def _stop(executor) -> None:
    """Stop a process pool now: its workers are killed (a running episode is not waited for)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    for process in processes:
        if process.is_alive():
            process.terminate()
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.join(5)
        if process.is_alive():
            process.kill()
            process.join()


def _local_completed(function, packed, workers: int, initializer,
                     max_retries: int = 3) -> Iterator[Tuple[int, Any]]:
    if workers <= 1 or len(packed) <= 1:
        for index, task in enumerate(packed):
            yield index, _call(function, task)
        return
    workers = min(workers, len(packed))
    context = multiprocessing.get_context("spawn")
    todo = list(range(len(packed)))[::-1]  # a stack: the next task at the end
    deaths = [0] * len(packed)
    while todo:
        executor = ProcessPoolExecutor(workers, mp_context=context, initializer=_worker_start,
                                       initargs=(initializer,))
        pending = {}
        try:
            def submit() -> None:
                while todo and len(pending) < workers:  # only as many as run at once
                    index = todo.pop()
                    pending[executor.submit(_call, function, packed[index])] = index

            submit()
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broken = []
                for future in done:
                    index = pending.pop(future)
                    try:
                        result = future.result()
                    except BrokenProcessPool:
                        broken.append(index)
                        continue
                    yield index, result
                if broken:  # a worker died: every task that was in flight runs again in a new pool
                    lost = sorted(broken + list(pending.values()))
                    for index in lost:
                        deaths[index] += 1
                        if deaths[index] > max_retries:
                            raise RuntimeError(f"task {index}: a worker died running it {deaths[index]} "
                                               f"time(s) (max_retries = {max_retries})")
                    todo.extend(lost[::-1])
                    pending.clear()
                    break
                submit()
        finally:
            _stop(executor)  # on an error, Ctrl-C, SIGTERM or an early close: stop the running tasks now


def _ray_completed(function, packed, backend: Backend) -> Iterator[Tuple[int, Any]]:
    ray = connect_ray(backend)
    remote = ray.remote(_call_in_ray).options(num_cpus=1, max_retries=backend.max_retries, retry_exceptions=False)
    function_ref, cwd = ray.put(function), os.getcwd()
    todo = enumerate(packed)
    pending = {}

    def submit(count: int) -> None:
        for index, task in islice(todo, count):
            pending[remote.remote(function_ref, task, cwd)] = index

    submit(backend.workers or len(packed))
    try:
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ref)
            result = ray.get(ref)
            submit(1)
            yield index, result
    finally:
        for ref in pending:  # an error or Ctrl-C here: the rest is not wanted
            ray.cancel(ref, force=True)


def _ray_module(local: bool):
    """The ``ray`` module; Ray is an optional dependency (``pip install -e ".[ray]"``), so it is
    imported here, when the ray backend is used, and nowhere else at import time.

    ``local``: a local instance is to be started. Ray resolves a node address of 127.0.0.1 to
    the machine's outward address unless it believes it runs outside a cluster, which it reads
    from the environment when it is imported; hence the variable set first."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # Ray's usage report would leave the machine
    if local:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray  # optional dependency, see the docstring
    except ImportError as error:
        raise ImportError('the ray backend needs Ray: pip install -e ".[ray]"') from error
    return ray


def start_local_ray(cpus: Optional[int] = None):
    """Start a local Ray instance (no dashboard) whose servers listen on loopback only; -> ray.
    The node address is checked once it runs (see :func:`_ray_module`)."""
    ray = _ray_module(local=True)
    ray.init(num_cpus=int(cpus or os.cpu_count() or 1), include_dashboard=False, _node_ip_address=LOOPBACK,
             logging_level="WARNING")
    address = ray.util.get_node_ip_address()
    if address != LOOPBACK:
        ray.shutdown()
        raise RuntimeError(f"the local Ray instance came up on {address}, not on loopback ({LOOPBACK}); start "
                           f"Python with RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 or pass a cluster address")
    return ray


def connect_ray(backend: Backend):
    """The ``ray`` module, connected: to a Ray session this process already has, else to the
    cluster at ``backend.address``, else to a new local instance (:func:`start_local_ray`)."""
    ray = _ray_module(local=not backend.address)
    if ray.is_initialized():
        return ray
    if backend.address:
        ray.init(address=backend.address, logging_level="WARNING")
        return ray
    return start_local_ray(backend.workers)

