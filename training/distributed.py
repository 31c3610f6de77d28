"""DistributedDataParallel set-up from the environment `torchrun` provides.

`torchrun --nproc_per_node N -m semarflow_ros.cli train CONFIG ...` sets RANK,
WORLD_SIZE, LOCAL_RANK and MASTER_ADDR/PORT; we initialise the process group with nccl on
GPUs and gloo on CPU, pin each process to its local GPU, and wrap the model in DDP. Without
those variables everything runs in one process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass
class DistInfo:
    """Rank, world size and (for GPU runs) the device of this process."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device | None = None

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def init_from_env(device: str = "auto") -> DistInfo:
    """Initialise torch.distributed when launched by torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = (torch.cuda.is_available() and device == "auto") or device.startswith("cuda")
    dev = None
    if use_cuda:
        torch.cuda.set_device(local)
        dev = torch.device("cuda", local)
    else:
        dev = torch.device("cpu")
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return DistInfo(rank=rank, world_size=world, local_rank=local, device=dev)


def wrap_model(model: nn.Module, info: DistInfo) -> nn.Module:
    """DDP-wrapped model for multi-process runs, the model itself otherwise."""
    if not info.enabled:
        return model
    ids = [info.device.index] if info.device is not None and info.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=ids)


def cleanup() -> None:
    """Destroy the process group if one was created."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def agreed_signal(signum: int | None, info: DistInfo) -> int | None:
    """The stop signal any rank received (the largest number if several), the same on
    every rank, so that all of them save and stop after the same iteration; one process:
    `signum` itself. A collective: every rank calls it once per iteration."""
    if not info.enabled:
        return signum
    flag = torch.tensor([signum or 0], dtype=torch.int64, device=info.device)
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return int(flag.item()) or None
