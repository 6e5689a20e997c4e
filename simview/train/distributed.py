"""Data-parallel fine-tuning with ``torch.distributed`` (docs/scale.md).

``simview finetune --nproc N`` starts N processes on this machine (:func:`launch`); under
``torchrun`` each process finds its rank in the environment (:func:`from_env`). Every rank runs
:func:`simview.train.fit.finetune` with a :class:`DistContext`:

- every rank draws the same global batch of ``batch_size`` pairs (the paper's 32) from the same
  seeded generator, and trains on its contiguous shard of it (16 pairs each for N = 2);
- the step runs through :class:`~torch.nn.parallel.DistributedDataParallel` (gloo on CPU, NCCL
  on CUDA), which averages the gradients; each rank's loss is weighted by its share of the
  batch, so the averaged gradient is the gradient of the global batch mean;
- BatchNorm layers that train use *global* batch statistics (:func:`sync_batchnorm`: the
  per-channel sums are all-reduced with autograd, as ``nn.SyncBatchNorm`` does on GPUs), so
  each step computes what the single-process step computes, up to float summation order;
- the logged loss terms are the global batch means; rank 0 alone writes ``metrics.jsonl``,
  ``checkpoint.pt``, ``summary.json`` and ``simview.pt``, in the single-process formats, so a
  run resumes with any number of processes.

The bank of frozen-part outputs (cached presets) is built by every rank alike (the same seeded
views); only the trained part's forward and backward are split.
"""

from __future__ import annotations

import datetime
import logging
import os
import socket
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist
import torch.distributed.nn.functional as dist_fn
from torch import nn
from torch.nn.modules.batchnorm import _BatchNorm
from torch.nn.parallel import DistributedDataParallel

from simview.errors import SimViewError
from simview.train.losses import SimViewTask

log = logging.getLogger(__name__)

__all__ = [
    "DataParallelTask",
    "DistContext",
    "check_nproc",
    "from_env",
    "launch",
    "shard_bounds",
    "sync_batchnorm",
]

#: Seconds a rank waits for the others (start-up, each collective).
TIMEOUT_S = 600


@dataclass(frozen=True)
class DistContext:
    """This process's place in a data-parallel run (the process group is initialised).

    Attributes:
        rank: 0 … world - 1; rank 0 writes the run directory.
        world: number of processes.
    """

    rank: int
    world: int

    @property
    def main(self) -> bool:
        """Whether this rank writes the run's files."""
        return self.rank == 0

    def barrier(self) -> None:
        """Wait for every rank."""
        dist.barrier()


def shard_bounds(batch: int, rank: int, world: int) -> tuple[int, int]:
    """Rows ``[lo, hi)`` of a global batch of ``batch`` rows that ``rank`` trains on.

    Contiguous, sizes differ by at most one (``torch.tensor_split``'s rule).
    """
    q, r = divmod(batch, world)
    lo = rank * q + min(rank, r)
    return lo, lo + q + (1 if rank < r else 0)


# --------------------------------------------------------------------------- BatchNorm


class _GlobalStats:
    """Forward of a BatchNorm layer with statistics over every rank's shard (training only).

    Also for timm's ``BatchNormAct2d`` (BatchNorm, then its ``drop`` and ``act`` modules).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102 - BatchNorm's forward
        bn: Any = self
        if not (bn.training and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)  # type: ignore[misc]
        dims = [0, *range(2, x.dim())]
        xf = x.float()
        count = torch.tensor([xf.numel() / xf.shape[1]], dtype=torch.float32, device=x.device)
        c = xf.shape[1]
        shape = [1, c] + [1] * (x.dim() - 2)
        # two passes (mean, then squared deviations): E[x²] - E[x]² cancels badly in float32
        total = _all_reduce(torch.cat([xf.sum(dims), count]))  # gradients reach every rank
        n = total[-1]
        mean = total[:c] / n
        d = xf - mean.view(shape)
        var = _all_reduce((d * d).sum(dims)) / n
        if bn.track_running_stats and bn.running_mean is not None:
            with torch.no_grad():
                m = bn.momentum if bn.momentum is not None else 0.1
                unbiased = var * (n / (n - 1).clamp_min(1.0))
                bn.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
                bn.running_var.mul_(1 - m).add_(unbiased.detach(), alpha=m)
                bn.num_batches_tracked.add_(1)
        y = d * torch.rsqrt(var.view(shape) + bn.eps)
        if bn.affine:
            y = y * bn.weight.view(shape) + bn.bias.view(shape)
        y = y.to(x.dtype)
        # timm's BatchNormAct layers (EfficientNet-Lite) end in dropout and an activation: the
        # same rule as timm's own SyncBatchNormAct
        if isinstance(getattr(bn, "drop", None), nn.Module):
            y = bn.drop(y)
        if isinstance(getattr(bn, "act", None), nn.Module):
            y = bn.act(y)
        return y


def _all_reduce(t: torch.Tensor) -> torch.Tensor:
    """Sum over ranks, differentiable (the backward sums the gradients of every rank)."""
    with warnings.catch_warnings():  # deprecated in favour of a private module; kept public
        warnings.simplefilter("ignore", FutureWarning)
        return dist_fn.all_reduce(t)


_CLASSES: dict[type, type] = {}


def sync_batchnorm(module: nn.Module) -> int:
    """Make every BatchNorm layer of ``module`` use global batch statistics when training.

    The layers keep their parameters, buffers and state-dict keys (their class becomes a
    subclass of their own), so checkpoints and exports are those of a single-process run.

    Returns:
        The number of layers changed.
    """
    n = 0
    for m in module.modules():
        if isinstance(m, _BatchNorm) and not isinstance(m, _GlobalStats):
            cls = type(m)
            if cls not in _CLASSES:
                _CLASSES[cls] = type(f"Global{cls.__name__}", (_GlobalStats, cls), {})
            m.__class__ = _CLASSES[cls]
            n += 1
    return n


# --------------------------------------------------------------------------- the step


class _Step(nn.Module):
    """The training step's forward as a module, for DistributedDataParallel."""

    def __init__(self, model: nn.Module, task: SimViewTask) -> None:
        super().__init__()
        self.model = model
        self.task = task

    def forward(
        self, v1: torch.Tensor, v2: torch.Tensor, labels: torch.Tensor, from_frozen: bool
    ) -> dict[str, torch.Tensor]:
        return self.task(v1, v2, labels, from_frozen=from_frozen)


class DataParallelTask:
    """:class:`~simview.train.losses.SimViewTask` over a global batch, this rank's shard.

    Called with the whole global batch (every rank draws the same); returns the terms of the
    global batch: each value is the all-ranks mean (so every rank sees the same loss and the
    same non-finite check), and ``loss`` back-propagates this rank's weighted share, which
    DistributedDataParallel averages into the gradient of the global mean.

    Args:
        model: the :class:`~simview.train.model.SimViewModel` (its BatchNorm layers made global
            with :func:`sync_batchnorm` before the optimiser is built).
        ctx: this rank.
        device: the rank's device.
    """

    def __init__(self, model: nn.Module, ctx: DistContext, device: torch.device) -> None:
        self.ctx = ctx
        ids = [device.index or 0] if device.type == "cuda" else None
        with warnings.catch_warnings():  # its successor still syncs buffers at init: kept
            warnings.simplefilter("ignore", FutureWarning)
            self.ddp = DistributedDataParallel(
                _Step(model, SimViewTask(model)),  # type: ignore[arg-type]
                device_ids=ids,
                broadcast_buffers=False,  # BN statistics are global already: equal on all ranks
            )

    def __call__(
        self, v1: torch.Tensor, v2: torch.Tensor, labels: torch.Tensor, *, from_frozen: bool = False
    ) -> dict[str, torch.Tensor]:
        """Loss terms of the global batch (see the class docstring)."""
        b = v1.shape[0]
        lo, hi = shard_bounds(b, self.ctx.rank, self.ctx.world)
        terms = self.ddp(v1[lo:hi], v2[lo:hi], labels[lo:hi], from_frozen)
        share = (hi - lo) / b
        keys = sorted(terms)
        local = torch.stack([terms[k].detach().float() * share for k in keys])
        dist.all_reduce(local)  # the global means (shares add up to 1)
        out = {k: local[i] for i, k in enumerate(keys)}
        weighted = terms["loss"] * (share * self.ctx.world)
        out["loss"] = weighted + (out["loss"] - weighted).detach()  # global value, own gradient
        return out


# --------------------------------------------------------------------------- processes


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_nproc(nproc: int, device: str) -> None:
    """Refuse a process count this machine cannot run, before anything starts.

    Raises:
        SimViewError: fewer than 1, more than the CPU cores (CPU), more than the GPUs (CUDA).
    """
    if nproc < 1:
        raise SimViewError(f"--nproc must be >= 1, got {nproc}")
    cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if cuda:
        n = torch.cuda.device_count()
        if n == 0:
            raise SimViewError(
                "device cuda requested but no CUDA GPU is available; use --device cpu"
            )
        if nproc > n:
            raise SimViewError(f"--nproc {nproc} is more than the {n} CUDA GPUs here")
        return
    cores = usable_cores()
    if nproc > cores:
        raise SimViewError(
            f"--nproc {nproc} is more than the {cores} CPU cores here; use --nproc {cores} or "
            "fewer (one process per core), or torchrun across machines"
        )


def _backend(cuda: bool) -> str:
    return "nccl" if cuda else "gloo"


def from_env() -> DistContext | None:
    """Join the process group that ``torchrun`` describes (``WORLD_SIZE`` > 1), or None."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return None
    cuda = torch.cuda.is_available() and os.environ.get("SIMVIEW_DEVICE", "auto") != "cpu"
    if cuda:
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    if not dist.is_initialized():
        dist.init_process_group(
            _backend(cuda), init_method="env://", timeout=datetime.timedelta(seconds=TIMEOUT_S)
        )
    return DistContext(dist.get_rank(), dist.get_world_size())


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _child(
    rank: int, world: int, port: int, cuda: bool, threads: int, fn: Callable[[DistContext], Any]
) -> None:
    torch.set_num_threads(threads)
    if cuda:
        torch.cuda.set_device(rank)
    dist.init_process_group(
        _backend(cuda),
        init_method=f"tcp://127.0.0.1:{port}",
        rank=rank,
        world_size=world,
        timeout=datetime.timedelta(seconds=TIMEOUT_S),
    )
    try:
        fn(DistContext(rank, world))
    finally:
        dist.destroy_process_group()


def launch(nproc: int, device: str, fn: Callable[[DistContext], Any]) -> None:
    """Run ``fn(ctx)`` in ``nproc`` processes of one process group on this machine.

    ``fn`` must be picklable (a module-level function or a ``functools.partial`` of one).
    Each process gets ``cores // nproc`` torch threads (CPU) or GPU ``rank`` (CUDA).

    Raises:
        SimViewError: a bad ``nproc`` (:func:`check_nproc`), or a rank's own error (its line).
    """
    import torch.multiprocessing as mp

    check_nproc(nproc, device)
    cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    threads = max(1, usable_cores() // nproc)
    try:
        mp.start_processes(
            _child,
            args=(nproc, _free_port(), cuda, threads, fn),
            nprocs=nproc,
            join=True,
            start_method="spawn",
        )
    except mp.ProcessRaisedException as e:
        msg = str(e).strip().splitlines()
        last = msg[-1] if msg else type(e).__name__
        if "SimViewError" in last:
            raise SimViewError(last.split("SimViewError:", 1)[-1].strip()) from None
        raise
