"""Data parallelism over processes started by ``torchrun`` (gloo on CPU, NCCL on GPU).

Each process computes its share of a step's batch (samples rank, rank + world, …) and the
summed gradients are all-reduced, so W processes with the same total batch take the same
steps as one (up to the order of floating-point sums). Gradients are reduced explicitly
after the backward passes rather than by wrapping the model in
``DistributedDataParallel``, because the unrolls call the network's parts (encoders, update
operator) directly rather than through one ``forward``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def samples(self, batch_size: int) -> range:
        """This process's samples of a batch."""
        return range(self.rank, batch_size, self.world_size)


def init_from_env(device: torch.device) -> DistInfo:
    """Join the process group ``torchrun`` describes in the environment (no-op alone)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size())


def current() -> DistInfo:
    if dist.is_available() and dist.is_initialized():
        return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size())
    return DistInfo()


def all_reduce_sum(tensor: torch.Tensor, info: DistInfo) -> torch.Tensor:
    if info.world_size > 1:
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
    return tensor


def reduce_gradients(parameters: list[torch.nn.Parameter], info: DistInfo) -> None:
    """Sum the gradients of every process (one flat buffer: one collective per step)."""
    if info.world_size <= 1:
        return
    grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in parameters]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    offset = 0
    for p, g in zip(parameters, grads, strict=True):
        size = g.numel()
        p.grad = flat[offset : offset + size].view_as(p).clone()
        offset += size


def barrier(info: DistInfo) -> None:
    if info.world_size > 1:
        dist.barrier()
