"""Multi-process training with torch DistributedDataParallel, launched through torchrun.

``cell train pose|grounding … --devices N`` re-launches the same command under
``python -m torch.distributed.run --standalone --nproc-per-node N`` (or run
``torchrun … -m cell.core.cli.main train …`` yourself, e.g. on several nodes); each process
then calls :func:`init_process`, which reads torchrun's environment (RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR/PORT) and joins the group: NCCL on CUDA devices, gloo on CPUs.

The batch size of the command is the **global** batch: every rank draws the same seeded global
batch and trains on its slice (:func:`batch_slice`), DDP averages the gradients, so a run with
N processes sees the same samples per step as a single process with the same ``--batch``.
Rank 0 alone validates and writes checkpoints, curves and the model card; decisions that depend
on wall time (budgets) are taken by rank 0 and broadcast (:func:`broadcast_floats`), so all
ranks stop at the same step. On CUDA the forward pass runs under ``torch.autocast`` (bf16
where supported, else fp16 with a gradient scaler): :class:`Amp`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import subprocess
import sys
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, Sequence

import structlog

log = structlog.get_logger(__name__)

CHILD_ENV = "CELL_DDP_CHILD"
TIMEOUT_ENV = "CELL_DDP_TIMEOUT_MIN"
"""Minutes a collective may wait (rank 0 building caches or validating while the others
wait); default 120."""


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


SINGLE = ProcessInfo(0, 1, 0, "cpu")
"""The plain single-process CPU run (what ``cell train`` does without ``--devices``)."""


def under_torchrun() -> bool:
    """True inside a process started by torchrun (by :func:`relaunch_with_torchrun` or by the
    user calling torchrun directly)."""
    env = os.environ
    if "WORLD_SIZE" not in env:
        return False
    return env.get(CHILD_ENV) == "1" or "TORCHELASTIC_RUN_ID" in env or "LOCAL_RANK" in env


def relaunch_with_torchrun(devices: int, argv: Sequence[str] | None = None) -> int:
    """Run this command again under torchrun with ``devices`` processes on this node; returns
    its exit status. The children see ``CELL_DDP_CHILD=1`` and do not relaunch."""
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
        minutes = float(os.environ.get(TIMEOUT_ENV, "120"))
        dist.init_process_group(backend="nccl" if cuda else "gloo", timeout=timedelta(minutes=minutes))
    log.info("joined process group", rank=rank, world_size=world, backend=dist.get_backend())
    return ProcessInfo(rank, world, local, f"cuda:{local}" if cuda else "cpu")


def wrap_model(model: Any, info: ProcessInfo, *, find_unused_parameters: bool = False) -> Any:
    """``model`` wrapped in DistributedDataParallel when the group has several processes.
    ``find_unused_parameters``: for models with trainable parameters a step does not use
    (LanPose's stage 1 leaves the language branch idle)."""
    if not info.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    kw: dict[str, Any] = {"device_ids": [info.local_rank]} if info.device.startswith("cuda") else {}
    return DistributedDataParallel(model, find_unused_parameters=find_unused_parameters, **kw)


def _sync_bn_class() -> Any:
    import torch
    import torch.distributed as dist

    class _SyncBNFunction(torch.autograd.Function):
        """Batch norm over the whole global batch (statistics and their gradients all-reduced),
        as torch's SyncBatchNorm, which refuses CPU tensors."""

        @staticmethod
        def forward(ctx, x, weight, bias, eps):  # type: ignore[no-untyped-def]
            dims = [0] + list(range(2, x.dim()))
            C = x.shape[1]
            stats = torch.cat([x.sum(dims), (x * x).sum(dims),
                               x.new_tensor([x.numel() / C])]).double()
            dist.all_reduce(stats)
            n = stats[-1]
            mean = stats[:C] / n
            var = (stats[C:2 * C] / n - mean * mean).clamp_min(0)
            invstd = (var + eps).rsqrt()
            shape = [1, C] + [1] * (x.dim() - 2)
            xhat = (x - mean.to(x.dtype).view(shape)) * invstd.to(x.dtype).view(shape)
            ctx.save_for_backward(xhat, invstd.to(x.dtype), weight)
            ctx.n, ctx.dims, ctx.shape = float(n), dims, shape
            y = xhat * weight.view(shape) + bias.view(shape)
            ctx.stats = (mean, var * (n / max(float(n) - 1, 1.0)))
            return y

        @staticmethod
        def backward(ctx, gy):  # type: ignore[no-untyped-def]
            xhat, invstd, weight = ctx.saved_tensors
            dims, shape = ctx.dims, ctx.shape
            sum_dy = gy.sum(dims)
            sum_dy_xhat = (gy * xhat).sum(dims)
            g = torch.cat([sum_dy, sum_dy_xhat]).double()
            dist.all_reduce(g)
            C = sum_dy.shape[0]
            mean_dy = (g[:C] / ctx.n).to(gy.dtype).view(shape)
            mean_dy_xhat = (g[C:] / ctx.n).to(gy.dtype).view(shape)
            gx = (gy - mean_dy - xhat * mean_dy_xhat) * (invstd * weight).view(shape)
            return gx, sum_dy_xhat, sum_dy, None  # DDP averages the local weight / bias gradients

    class GlooSyncBatchNorm(torch.nn.BatchNorm2d):
        """BatchNorm2d whose training-mode statistics span every rank's slice of the batch
        (same parameters and state-dict keys as BatchNorm2d; eval mode is unchanged)."""

        def forward(self, x):  # type: ignore[no-untyped-def]
            if not (self.training and dist.is_available() and dist.is_initialized()
                    and dist.get_world_size() > 1 and self.affine and self.track_running_stats):
                return super().forward(x)
            y = _SyncBNFunction.apply(x, self.weight, self.bias, self.eps)
            mean, var = y.grad_fn.stats if y.grad_fn is not None and hasattr(y.grad_fn, "stats") else (None, None)
            if mean is None:  # no autograd (torch.no_grad in training mode): recompute the stats
                dims = [0] + list(range(2, x.dim()))
                stats = torch.cat([x.sum(dims), (x * x).sum(dims), x.new_tensor([x.numel() / x.shape[1]])]).double()
                dist.all_reduce(stats)
                C, n = x.shape[1], stats[-1]
                mean = stats[:C] / n
                var = (stats[C:2 * C] / n - mean * mean).clamp_min(0) * (n / max(float(n) - 1, 1.0))
            with torch.no_grad():
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked + 1)
                self.running_mean.mul_(1 - m).add_(mean.to(self.running_mean.dtype), alpha=m)
                self.running_var.mul_(1 - m).add_(var.to(self.running_var.dtype), alpha=m)
                self.num_batches_tracked.add_(1)
            return y

    return GlooSyncBatchNorm


def sync_batchnorm(model: Any, info: ProcessInfo) -> Any:
    """``model`` with its BatchNorm2d layers normalising over the global batch: torch's
    SyncBatchNorm on CUDA, a gloo version on CPUs (no-op for a single process). Without it
    each rank would normalise over its own slice and the run would differ from one process."""
    if not info.distributed:
        return model
    import torch

    if info.device.startswith("cuda"):
        return torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    cls = _sync_bn_class()

    def convert(m: Any) -> Any:
        if type(m) is torch.nn.BatchNorm2d:
            new = cls(m.num_features, m.eps, m.momentum, m.affine, m.track_running_stats)
            new.load_state_dict(m.state_dict())
            new.train(m.training)
            return new
        for name, child in list(m.named_children()):
            setattr(m, name, convert(child))
        return m

    return convert(model)


def batch_slice(global_batch: int, info: ProcessInfo) -> tuple[int, int]:
    """[lo, hi) of this rank's rows in a global batch of ``global_batch`` rows (equal shares;
    the global batch must divide by the world size)."""
    if global_batch % info.world_size:
        raise ValueError(f"the batch ({global_batch}) must be a multiple of the number of processes "
                         f"({info.world_size}): it is the global batch, split evenly over the processes")
    per = global_batch // info.world_size
    return info.rank * per, (info.rank + 1) * per


def shard_indices(n: int, info: ProcessInfo, *, epoch_seed: int) -> list[int]:
    """This rank's share of a seeded permutation of ``range(n)`` (equal sizes, like
    DistributedSampler with drop_last)."""
    import numpy as np

    perm = np.random.default_rng(epoch_seed).permutation(n)
    per = n // info.world_size
    return perm[info.rank * per:(info.rank + 1) * per].tolist()


def _reduce_device(info: ProcessInfo) -> str:
    return info.device if info.device.startswith("cuda") else "cpu"


def all_reduce_mean(value: float, info: ProcessInfo) -> float:
    """Mean of a scalar over all processes (for logging losses)."""
    return all_reduce_means([value], info)[0]


def all_reduce_means(values: Sequence[float], info: ProcessInfo) -> list[float]:
    """Element-wise mean of equally long float lists over all processes."""
    if not info.distributed:
        return [float(v) for v in values]
    import torch
    import torch.distributed as dist

    t = torch.tensor([float(v) for v in values], dtype=torch.float64, device=_reduce_device(info))
    dist.all_reduce(t)
    return (t / info.world_size).tolist()


def broadcast_floats(values: Sequence[float], info: ProcessInfo) -> list[float]:
    """Rank 0's ``values`` on every rank (stop decisions, schedule lengths, elapsed time)."""
    if not info.distributed:
        return [float(v) for v in values]
    import torch
    import torch.distributed as dist

    t = torch.tensor([float(v) for v in values], dtype=torch.float64, device=_reduce_device(info))
    dist.broadcast(t, src=0)
    return t.tolist()


def barrier(info: ProcessInfo) -> None:
    """Wait for every process (no-op alone)."""
    if info.distributed:
        import torch.distributed as dist

        dist.barrier()


def to_device(obj: Any, device: Any) -> Any:
    """Tensors in (nested dicts / lists / tuples of) ``obj`` moved to ``device``."""
    import torch

    if torch.is_tensor(obj):
        return obj.to(device, non_blocking=True)
    if isinstance(obj, dict):
        return {k: to_device(v, device) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_device(v, device) for v in obj)
    return obj


def to_float(obj: Any) -> Any:
    """Floating tensors in ``obj`` (nested dicts / lists / tuples / dataclasses) as float32 —
    autocast outputs before the losses (the Hungarian matcher needs numpy-compatible dtypes)."""
    import torch

    if torch.is_tensor(obj):
        return obj.float() if obj.is_floating_point() and obj.dtype != torch.float32 else obj
    if isinstance(obj, dict):
        return {k: to_float(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_float(v) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.replace(obj, **{f.name: to_float(getattr(obj, f.name)) for f in dataclasses.fields(obj)})
    return obj


class Amp:
    """Mixed precision on CUDA (bf16 autocast where supported, else fp16 + GradScaler); on
    the CPU a no-op, so the step is exactly ``backward``, clip, ``step``."""

    def __init__(self, device: str, enabled: bool = True) -> None:
        import torch

        self.on = bool(enabled) and str(device).startswith("cuda")
        self.dtype = None
        self.scaler = None
        if self.on:
            self.dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
            if self.dtype == torch.float16:
                self.scaler = torch.amp.GradScaler("cuda")

    def autocast(self) -> Any:
        """Context manager for the forward pass."""
        if not self.on:
            return contextlib.nullcontext()
        import torch

        return torch.autocast(device_type="cuda", dtype=self.dtype)

    def step(self, loss: Any, opt: Any, params: Sequence[Any], clip: float) -> None:
        """``loss.backward()``, gradient-norm clipping at ``clip`` (if > 0), ``opt.step()``."""
        import torch

        if self.scaler is None:
            loss.backward()
            if clip > 0:
                torch.nn.utils.clip_grad_norm_(params, clip)
            opt.step()
            return
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(opt)
        if clip > 0:
            torch.nn.utils.clip_grad_norm_(params, clip)
        self.scaler.step(opt)
        self.scaler.update()


def finish(info: ProcessInfo) -> None:
    """Leave the process group."""
    if info.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.barrier()
            dist.destroy_process_group()
