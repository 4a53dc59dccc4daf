"""Training across processes: torch DistributedDataParallel (gloo on CPU, NCCL on CUDA).

A process learns its place from the environment torchrun sets (``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK``, ``MASTER_ADDR``, ``MASTER_PORT``); :func:`spawn` starts N processes on this
machine with that environment (``hybrid-ctrl train --ddp N``), so both ways run one code path
in :func:`learned_prior.train.train`.

**Sampling.** Every process draws the same shuffled order of the training samples (one
seeded generator) and takes a strided share of each *global* batch: process r of N trains on
``order[b*B:(b+1)*B][r::N]``, where ``B`` is ``TrainConfig.batch``, the global batch. This is
the strided split of torch's ``DistributedSampler``, done per batch instead of per epoch and
without padding, so global batch b is exactly the samples of the single-process batch b. Each
process's loss is its share's sum of squared errors times ``N / (|batch| * joints)``; DDP's
all-reduce averages the gradients over the N processes, which gives the gradient of the
single-process batch mean, uneven shares included. A process whose share of a short last
batch is empty runs one sample with weight 0, so every process joins every all-reduce.
"""

from __future__ import annotations

import gc
import os
import pickle
import socket
from dataclasses import dataclass
from typing import Callable

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.nn.parallel import DistributedDataParallel

LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class Group:
    """This process's place: ``rank`` of ``world`` processes, ``local_rank`` on its machine."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        """The process that writes checkpoints, metrics and logs (rank 0)."""
        return self.rank == 0


def from_environment() -> Group:
    """The group torchrun (or :func:`spawn`) describes in the environment; one process if none."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Group()
    rank = int(os.environ["RANK"])
    return Group(rank, world, int(os.environ.get("LOCAL_RANK", rank)))


def device_for(device: torch.device, group: Group) -> torch.device:
    """A CUDA device becomes this process's own GPU (``cuda:LOCAL_RANK``); a CPU stays."""
    if group.world == 1 or device.type != "cuda":
        return device
    if group.local_rank >= torch.cuda.device_count():
        raise ValueError(f"DDP: process {group.local_rank} on this machine has no GPU of its own "
                         f"({torch.cuda.device_count()} visible); use at most one process per GPU")
    torch.cuda.set_device(group.local_rank)
    return torch.device("cuda", group.local_rank)


def join(group: Group, device: torch.device) -> None:
    """Join the process group (env:// rendezvous): NCCL on CUDA, gloo on CPU; nothing alone."""
    if group.world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", rank=group.rank, world_size=group.world)


def leave(group: Group, finished: bool = True) -> None:
    """Leave the process group. Drop every DistributedDataParallel wrapper first: its reducer
    holds the group, and a gloo group freed later, by the garbage collector after a peer has
    exited, blocks forever joining its threads. A run that ``finished`` waits at a barrier so no
    process leaves while another still talks to it; one that raised does not (its peers may
    never reach the barrier, and :func:`spawn` stops them)."""
    if group.world > 1 and dist.is_initialized():
        gc.collect()  # a DDP wrapper sits in reference cycles: free its reducer while the group lives
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def wrap(model: torch.nn.Module, group: Group, device: torch.device) -> torch.nn.Module:
    """``model`` itself alone, else in DistributedDataParallel (buffers such as the
    normalisation statistics are equal on every process and never change in training, so they
    are synchronised once, not at every step)."""
    if group.world == 1:
        return model
    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(model, device_ids=ids, forward_sync_buffers=False)


def share(batch_index: torch.Tensor, group: Group) -> tuple:
    """(this process's indices of a global batch, its loss weight per squared error sum).

    The weight makes the all-reduced mean of the N losses the global batch's mean (see the
    module docstring); alone it is None (use the plain mean)."""
    if group.world == 1:
        return batch_index, None
    mine = batch_index[group.rank::group.world]
    if len(mine) == 0:
        return batch_index[:1], 0.0
    return mine, group.world / len(batch_index)


def total(value: float, group: Group, device: torch.device) -> float:
    """``value`` summed over the processes (all-reduce); itself alone."""
    if group.world == 1:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=device)
    dist.all_reduce(tensor)
    return float(tensor.item())


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _portable(error: BaseException) -> BaseException:
    """``error`` if it survives pickling (to reach the parent), else a RuntimeError with its text."""
    try:
        pickle.loads(pickle.dumps(error))
        return error
    except Exception:
        return RuntimeError(f"{type(error).__name__}: {error}")


def _process(index: int, world: int, port: int, threads: int, function: Callable, args: tuple, results) -> None:
    os.environ.update(RANK=str(index), LOCAL_RANK=str(index), WORLD_SIZE=str(world),
                      MASTER_ADDR=LOOPBACK, MASTER_PORT=str(port))
    # one machine: gloo's and NCCL's own connections stay on loopback too
    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")
    os.environ.setdefault("NCCL_SOCKET_IFNAME", "lo")
    torch.set_num_threads(threads)
    try:
        value = function(*args)
    except Exception as error:
        results.put((index, _portable(error)))
        raise
    if index == 0:
        results.put((0, value))


def spawn(processes: int, function: Callable, *args, threads: int | None = None):
    """Run ``function(*args)`` in ``processes`` spawned processes forming one group on this
    machine (rendezvous on loopback), each with ``threads`` torch threads (default: this
    machine's cores shared out); -> rank 0's return value. An exception in any process stops
    the others and is raised here (the first one reported)."""
    if processes < 1:
        raise ValueError(f"DDP: expected at least 1 process, got {processes}")
    threads = threads or max(1, (os.cpu_count() or 1) // processes)
    results = mp.get_context("spawn").SimpleQueue()
    try:
        mp.spawn(_process, args=(processes, _free_port(), threads, function, args, results), nprocs=processes)
    except (mp.ProcessRaisedException, mp.ProcessExitedException):
        while not results.empty():
            _, value = results.get()
            if isinstance(value, BaseException):
                raise value from None
        raise
    while not results.empty():
        index, value = results.get()
        if index == 0 and not isinstance(value, BaseException):
            return value
    raise RuntimeError("DDP: process 0 returned nothing")
