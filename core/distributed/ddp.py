"""Multi-process training with torch DistributedDataParallel, launched through torchrun.

``cell train … --devices N`` re-launches the same command under ``torch.distributed.run``
with N processes (``--nproc-per-node N``); each process then calls :func:`init_process`,
which reads torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR/PORT) and joins
the group: NCCL on CUDA devices, gloo on CPUs. Rank 0 alone writes checkpoints, curves and
the model card; gradients are averaged by DDP, so the effective batch is N × batch.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Any, Sequence

import structlog

log = structlog.get_logger(__name__)

CHILD_ENV = "CELL_DDP_CHILD"


@dataclass(frozen=True)
class ProcessInfo:
    """This process's place in the group: ``rank`` of ``world_size``, ``local_rank`` on the
    node, the torch ``device`` string, and whether it is the main (rank 0) process."""

    rank: int
    world_size: int
    local_rank: int
    device: str

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def under_torchrun() -> bool:
    """True inside a process started by torchrun for cell."""
    return os.environ.get(CHILD_ENV) == "1" and "WORLD_SIZE" in os.environ


def relaunch_with_torchrun(devices: int, argv: Sequence[str] | None = None) -> int:
    """Run this command again under torchrun with ``devices`` processes; returns its exit
    status. The children see ``CELL_DDP_CHILD=1`` and do not relaunch."""
    args = list(sys.argv if argv is None else argv)
    exe = args[0]
    if os.path.basename(exe) in ("cell", "cell.exe") or exe.endswith("main.py"):
        module = ["-m", "cell.core.cli.main"]
        rest = args[1:]
    else:
        module, rest = [], args
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={int(devices)}",
           *module, *rest]
    env = dict(os.environ, **{CHILD_ENV: "1"})
    log.info("launching torchrun", devices=devices, cmd=" ".join(cmd))
    return subprocess.call(cmd, env=env)


def init_process(prefer_cuda: bool = True) -> ProcessInfo:
    """Join the process group when started by torchrun (else a single-process info)."""
    import torch

    if "WORLD_SIZE" not in os.environ or int(os.environ["WORLD_SIZE"]) <= 1:
        dev = "cuda" if prefer_cuda and torch.cuda.is_available() else "cpu"
        return ProcessInfo(0, 1, 0, dev)
    import torch.distributed as dist

    rank, world, local = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"]), int(os.environ.get("LOCAL_RANK", 0))
    cuda = prefer_cuda and torch.cuda.is_available()
    if cuda:
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    return ProcessInfo(rank, world, local, f"cuda:{local}" if cuda else "cpu")


def wrap_model(model: Any, info: ProcessInfo) -> Any:
    """``model`` wrapped in DistributedDataParallel when the group has several processes."""
    if not info.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    kw = {"device_ids": [info.local_rank]} if info.device.startswith("cuda") else {}
    return DistributedDataParallel(model, **kw)


def shard_indices(n: int, info: ProcessInfo, *, epoch_seed: int) -> list[int]:
    """This rank's share of a seeded permutation of ``range(n)`` (equal sizes, like
    DistributedSampler with drop_last)."""
    import numpy as np

    perm = np.random.default_rng(epoch_seed).permutation(n)
    per = n // info.world_size
    return perm[info.rank * per:(info.rank + 1) * per].tolist()


def all_reduce_mean(value: float, info: ProcessInfo) -> float:
    """Mean of a scalar over all processes (for logging losses)."""
    if not info.distributed:
        return float(value)
    import torch
    import torch.distributed as dist

    t = torch.tensor([float(value)], device=info.device)
    dist.all_reduce(t)
    return float(t.item() / info.world_size)


def finish(info: ProcessInfo) -> None:
    """Leave the process group."""
    if info.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()
