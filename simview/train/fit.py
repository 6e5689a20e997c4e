"""The fine-tuning loop: ``finetune(obs_dir, cfg, run_dir) -> run_dir/simview.pt`` (SimView §III-B).

Per run directory:

- ``checkpoint.pt``: written atomically after every epoch, ``{format, epoch, model, optimizer,
  scheduler, rng, config}``; ``resume=True`` continues from it to the same weights an
  uninterrupted run with the same config reaches.
- ``metrics.jsonl``: one line per epoch: ``epoch``, ``step`` (global steps done), the mean loss
  terms (``loss``, ``simsiam``, ``ce``, ``acc``), ``lr`` and ``seconds`` (training time of the
  epoch, without checkpointing).
- ``summary.json``: crops, instances, freeze point, trained / frozen parameter counts, bank
  build seconds, per-epoch seconds, total seconds.
- ``simview.pt``: the fine-tuned encoder in the ``simview-finetune/1`` format of
  docs/contracts.md, accepted by ``--encoder simview:PATH``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn
from tqdm import tqdm

from simview.errors import SimViewError
from simview.io import atomic_path, atomic_write, output_lock, prepare_out_dir
from simview.models import FINETUNE_FORMAT, Encoder, build_encoder
from simview.train.augment import BatchAugment
from simview.train.cache import FeatureBank, build_bank
from simview.train.config import RESUME_FREE, FinetuneConfig
from simview.train.data import (
    CropSet,
    PairSampler,
    load_crops,
    read_observations,
    subsample,
    with_context,
)
from simview.train.distributed import DataParallelTask, DistContext, sync_batchnorm
from simview.train.losses import SimViewTask
from simview.train.model import SimViewModel
from simview.train.presets import get_preset

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "simview-train-checkpoint/1"
EXPORT_FORMAT = FINETUNE_FORMAT


# --------------------------------------------------------------------------- small helpers


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when available, else CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SimViewError("device cuda requested but no CUDA GPU is available; use --device cpu")
    return torch.device(name)


def resolve_autocast(precision: str, device: torch.device) -> torch.dtype | None:
    """bf16 autocast dtype, or None for float32 (``auto``: bf16 only where it is fast)."""
    if precision == "fp32":
        return None
    if precision == "bf16":
        return torch.bfloat16
    if device.type == "cuda":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else None
    try:  # CPUs with AVX512-BF16 / AMX; elsewhere bf16 is emulated and slower than fp32
        fast = bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        fast = False
    return torch.bfloat16 if fast else None


def _check_shared(encoder: nn.Module, parts: tuple[nn.Module, nn.Module]) -> None:
    """Check that ``Encoder.split`` returned the encoder's own modules (so they get exported)."""
    own = {id(t) for t in list(encoder.parameters()) + list(encoder.buffers())}
    for part in parts:
        for t in list(part.parameters()) + list(part.buffers()):
            if id(t) not in own:
                raise RuntimeError(
                    "Encoder.split returned parameters that are not the encoder's own; "
                    "the fine-tuned weights could not be exported"
                )


def _freeze_point(cfg: FinetuneConfig, encoder: Encoder) -> str:
    if not get_preset(cfg.preset).partial:
        return "none"
    point = cfg.freeze_until or encoder.default_freeze
    allowed = tuple(dict.fromkeys((*encoder.freeze_points, "none")))
    if point not in allowed:
        raise SimViewError(
            f"--freeze-until {point!r} is not a split point of {cfg.encoder}; "
            f"choose one of {', '.join(allowed)}"
        )
    return str(point)


def _cosine(epochs: int) -> Callable[[int], float]:
    """SimSiam's per-epoch cosine decay: lr(e) = lr · ½ (1 + cos(π e / E))."""
    return lambda e: 0.5 * (1.0 + math.cos(math.pi * e / epochs))


def _rng_state(g: torch.Generator) -> dict[str, Any]:
    st: dict[str, Any] = {"generator": g.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(g: torch.Generator, st: dict[str, Any]) -> None:
    g.set_state(st["generator"])
    torch.set_rng_state(st["torch"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def _config_diff(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    keys = sorted(set(a) | set(b))
    return [k for k in keys if k not in RESUME_FREE and a.get(k) != b.get(k)]


# --------------------------------------------------------------------------- the loop


#: Entries a training checkpoint must hold to be resumed.
CHECKPOINT_KEYS = ("format", "epoch", "model", "optimizer", "scheduler", "rng", "config")


def _read_checkpoint(path: Path) -> dict[str, Any]:
    """Load a run's ``checkpoint.pt`` for ``--resume`` and check its format and entries.

    Raises:
        SimViewError: unreadable or truncated file, another format, missing entries.
    """
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - torch raises many types for a bad file
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SimViewError(
            f"cannot resume: {path} is not a readable checkpoint ({first})"
        ) from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise SimViewError(
            f"cannot resume: {path} has format {got!r}, not {CHECKPOINT_FORMAT!r}; "
            "choose a new --out"
        )
    missing = [k for k in CHECKPOINT_KEYS if k not in state]
    epoch = state.get("epoch")
    if missing or not isinstance(epoch, int) or not isinstance(state.get("config"), dict):
        raise SimViewError(
            f"cannot resume: {path} is incomplete (missing {', '.join(missing) or 'a valid epoch'})"
        )
    return state


def finetune(
    obs_dir: Path | str,
    cfg: FinetuneConfig,
    run_dir: Path | str,
    *,
    resume: bool = False,
    encoder: Encoder | None = None,
    on_epoch_end: Callable[[int], None] | None = None,
    ctx: DistContext | None = None,
) -> Path:
    """Fine-tune an encoder on an observation directory's crops (SimView §III-B).

    Args:
        obs_dir: observation directory (``observations.parquet`` + ``crops/``).
        cfg: run configuration.
        run_dir: output directory (created); see the module docstring for its files.
        resume: continue from ``run_dir/checkpoint.pt`` (its config must equal ``cfg``).
        encoder: a pre-built :class:`~simview.models.Encoder` for ``cfg.encoder`` (tests,
            notebooks); by default ``build_encoder(cfg.encoder, weights=cfg.weights)``.
        on_epoch_end: called with the 1-based epoch after its checkpoint is written.
        ctx: this process's rank in a data-parallel run (:mod:`simview.train.distributed`):
            each rank trains on its shard of every global batch; rank 0 writes the files.

    Returns:
        Path of the exported checkpoint ``run_dir/simview.pt``.

    Raises:
        SimViewError: bad observations (one instance, missing crops), unwritable run
            directory, a checkpoint in the way (without ``resume``) or of another config,
            an unknown freeze point, or a non-finite loss.
    """
    obs_dir, run_dir = Path(obs_dir), Path(run_dir)
    # the observations are read first: a bad input is refused before anything is written
    rows = subsample(read_observations(obs_dir), cfg.max_per_instance, cfg.seed)
    if cfg.context:
        rows = with_context(rows, obs_dir)
    main = ctx is None or ctx.main
    if main:
        prepare_out_dir(run_dir, reuse=True, what="run directory")
    lock = output_lock(run_dir, "run directory").acquire() if main else None
    try:
        ckpt_path, export_path = run_dir / "checkpoint.pt", run_dir / "simview.pt"
        metrics_path = run_dir / "metrics.jsonl"
        state: dict[str, Any] | None = None
        if ckpt_path.exists():
            if not resume:
                raise SimViewError(
                    f"{run_dir} already holds a fine-tuning checkpoint; pass --resume to continue "
                    "it or choose a new --out"
                )
            state = _read_checkpoint(ckpt_path)
            diff = _config_diff(state["config"], cfg.to_dict())
            if diff:
                raise SimViewError(
                    f"cannot resume {ckpt_path}: its config differs in {', '.join(diff)}; "
                    "resume with the same options or choose a new --out"
                )
        elif resume:
            log.warning("nothing to resume in %s; starting a new run", run_dir)

        device = resolve_device(cfg.device)
        amp = resolve_autocast(cfg.precision, device)
        channels_last = cfg.channels_last
        torch.manual_seed(cfg.seed)
        g = torch.Generator().manual_seed(cfg.seed)

        if encoder is None:
            encoder = build_encoder(cfg.encoder, weights=cfg.weights)
        size = int(encoder.preprocess.crop)
        crops = load_crops(rows, size)
        point = _freeze_point(cfg, encoder)
        frozen, trainable = encoder.split(point)
        _check_shared(encoder, (frozen, trainable))
        model = SimViewModel(
            frozen,
            trainable,
            feature_dim=int(encoder.dim),
            arch=str(encoder.arch),
            num_classes=crops.num_classes if get_preset(cfg.preset).classifier else 0,
            extras=encoder.extras,
        ).to(device)
        if channels_last:
            model = model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        params = model.trainable_parameters()
        if not params:
            raise SimViewError(f"--freeze-until {point} leaves nothing to train")
        opt = torch.optim.SGD(
            params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay
        )
        sched = torch.optim.lr_scheduler.LambdaLR(opt, _cosine(cfg.epochs))
        start = 0
        if state is not None:
            try:
                model.load_state_dict(state["model"])
                opt.load_state_dict(state["optimizer"])
                sched.load_state_dict(state["scheduler"])
                _set_rng_state(g, state["rng"])
            except (RuntimeError, ValueError, KeyError, TypeError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise SimViewError(
                    f"cannot resume {ckpt_path}: it does not fit this model ({first}); "
                    "choose a new --out"
                ) from None
            start = int(state["epoch"])
            log.info("resuming %s after epoch %d", run_dir, start)
            kept = []
            if metrics_path.exists():
                for line in metrics_path.read_text().splitlines():
                    if line.strip() and json.loads(line)["epoch"] <= start:
                        kept.append(line + "\n")
            if main:
                atomic_write(metrics_path, "".join(kept))
        elif metrics_path.exists() and main:
            metrics_path.unlink()

        aug_cfg = type(cfg.augment)(**{**cfg.augment.__dict__, "size": size})
        augment = BatchAugment(
            aug_cfg, tuple(encoder.preprocess.mean), tuple(encoder.preprocess.std)
        )
        n_frozen = sum(p.numel() for p in model.frozen.parameters())
        n_train = sum(p.numel() for p in params)
        log.info(
            "fine-tuning %s preset %s (freeze until %s): %d crops, %d instances, %d trained / %d "
            "frozen parameters, %s, amp=%s",
            cfg.encoder,
            cfg.preset,
            point,
            len(crops),
            crops.num_classes,
            n_train,
            n_frozen,
            device,
            amp,
        )

        bank: FeatureBank | None = None
        bank_seconds = 0.0
        if cfg.use_cache and start < cfg.epochs:
            t0 = time.perf_counter()
            bank = build_bank(
                crops.images,
                model.frozen,
                augment,
                size=cfg.bank_size,
                g=torch.Generator().manual_seed(cfg.seed + 1),
                device=device,
                autocast_dtype=amp,
                channels_last=channels_last,
                progress=cfg.progress,
            )
            bank_seconds = time.perf_counter() - t0

        sampler = PairSampler(crops.labels, cfg.batch_size, cfg.pairs)
        task: SimViewTask | DataParallelTask = SimViewTask(model)
        if ctx is not None:  # BatchNorm over the global batch; DDP averages the gradients
            for part in (model.trainable, model.projector, model.predictor):
                sync_batchnorm(part)
            task = DataParallelTask(model, ctx, device)
        epoch_seconds: list[float] = []
        t_run = time.perf_counter()
        for epoch in range(start, cfg.epochs):
            t0 = time.perf_counter()
            terms = _train_epoch(
                epoch,
                cfg,
                model,
                task,
                opt,
                sampler,
                crops,
                augment,
                bank,
                g,
                device,
                amp,
                channels_last,
            )
            seconds = time.perf_counter() - t0
            epoch_seconds.append(seconds)
            lr = opt.param_groups[0]["lr"]
            sched.step()
            row: dict[str, Any] = {
                "epoch": epoch + 1,
                "step": (epoch + 1) * sampler.steps_per_epoch(),
                **terms,
                "lr": lr,
                "seconds": round(seconds, 4),
            }
            if not main:
                continue
            with open(metrics_path, "a") as f:
                f.write(json.dumps(row) + "\n")
            checkpoint = {
                "format": CHECKPOINT_FORMAT,
                "epoch": epoch + 1,
                "model": model.state_dict(),
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "rng": _rng_state(g),
                "config": cfg.to_dict(),
            }
            with atomic_path(ckpt_path) as tmp:
                torch.save(checkpoint, tmp)
            log.info("epoch %d/%d %s", epoch + 1, cfg.epochs, row)
            if on_epoch_end is not None:
                on_epoch_end(epoch + 1)

        if not main:
            assert ctx is not None
            ctx.barrier()  # rank 0 has written the run when every rank returns
            return export_path
        _export(export_path, cfg, encoder, model, crops)
        summary: dict[str, Any] = {
            "obs_dir": str(obs_dir),
            "crops": len(crops),
            "instances": crops.num_classes,
            "freeze_until": point,
            "cached": bank is not None,
            "trained_params": n_train,
            "frozen_params": n_frozen,
            "bank_seconds": round(bank_seconds, 3),
            "bank_bytes": bank.nbytes() if bank is not None else 0,
            "epoch_seconds": [round(s, 4) for s in epoch_seconds],
            "seconds": round(time.perf_counter() - t_run + bank_seconds, 3),
            "device": str(device),
            "autocast": str(amp),
            "channels_last": channels_last,
            "config": cfg.to_dict(),
            "processes": 1 if ctx is None else ctx.world,
        }
        atomic_write(run_dir / "summary.json", json.dumps(summary, indent=2) + "\n")
        if ctx is not None:
            ctx.barrier()
        return export_path
    finally:
        if lock is not None:
            lock.release()


def _train_epoch(
    epoch: int,
    cfg: FinetuneConfig,
    model: SimViewModel,
    task: SimViewTask | DataParallelTask,
    opt: torch.optim.Optimizer,
    sampler: PairSampler,
    crops: CropSet,
    augment: BatchAugment,
    bank: FeatureBank | None,
    g: torch.Generator,
    device: torch.device,
    amp: torch.dtype | None,
    channels_last: bool,
) -> dict[str, float]:
    """One epoch of SGD; returns the mean of each loss term."""
    model.train()
    sums: dict[str, float] = {}
    batches = sampler.epoch(g)
    bar = tqdm(
        batches, desc=f"epoch {epoch + 1}/{cfg.epochs}", leave=False, disable=not cfg.progress
    )
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    for step, (idx, partner) in enumerate(bar):
        labels = crops.labels[idx].to(device)
        if bank is not None:
            v1, v2 = bank.draw(idx, partner, g, torch.float32)
        else:
            v1 = augment(crops.images[idx].to(device), g)
            v2 = augment(crops.images[partner].to(device), g)
        v1, v2 = v1.to(device), v2.to(device)
        if v1.dim() == 4:
            v1, v2 = v1.contiguous(memory_format=fmt), v2.contiguous(memory_format=fmt)
        with torch.autocast(device.type, dtype=amp or torch.float32, enabled=amp is not None):
            terms = task(v1, v2, labels, from_frozen=bank is not None)
        loss = terms["loss"]
        if not torch.isfinite(loss):
            vals = ", ".join(f"{k}={float(v.detach()):.4g}" for k, v in terms.items())
            raise SimViewError(
                f"the loss became {float(loss.detach())} at epoch {epoch + 1} step {step + 1} "
                f"({vals}); lower --lr or check the crops (the last good checkpoint is kept)"
            )
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach())
        bar.set_postfix({k: f"{float(v.detach()):.3f}" for k, v in terms.items()})
    n = max(1, len(batches))
    return {k: round(v / n, 6) for k, v in sums.items()}


def _export(
    path: Path, cfg: FinetuneConfig, encoder: Encoder, model: SimViewModel, crops: CropSet
) -> None:
    """Write the ``simview-finetune/1`` checkpoint (docs/contracts.md)."""

    def cpu(sd: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().contiguous() for k, v in sd.items()}

    export = {
        "format": EXPORT_FORMAT,
        "base": cfg.encoder,
        "base_weights_sha256": encoder.weights_sha256,
        "encoder": cpu(encoder.state_dict()),
        "projector": cpu(model.projector.state_dict()),
        "predictor": cpu(model.predictor.state_dict()),
        "classifier": cpu(model.classifier.state_dict()) if model.classifier is not None else None,
        "instance_ids": list(crops.instance_ids),
        "config": cfg.to_dict(),
        "epoch": cfg.epochs,
    }
    with atomic_path(path) as tmp:
        torch.save(export, tmp)
    log.info("wrote %s", path)
