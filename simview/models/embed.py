"""Batched embedding of image files or arrays (SimView §III-A-3, registration).

Decoding and the geometric preprocessing (PIL, which releases the GIL) run in a thread pool a
few batches ahead of the model, so PNG decoding overlaps with the forward pass. The model runs
under ``torch.inference_mode`` in channels_last layout, optionally under bf16 autocast; in fp32
on the CPU through ONNX Runtime when it is installed (:mod:`simview.models.ort`).
"""

from __future__ import annotations

import logging
import os
import threading
from collections import deque
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import nullcontext

import numpy as np
import torch
from tqdm import tqdm

from simview.errors import SimViewError
from simview.models import ort
from simview.models.base import Encoder
from simview.models.preprocess import ImageLike, normalize, prepare

log = logging.getLogger(__name__)

PRECISIONS = ("auto", "fp32", "bf16")

#: Niceness added to decoding threads (Linux: per thread), so that they fill the gaps of the
#: model's intra-op threads instead of preempting them.
DECODE_NICE = 10


def _decode_thread_init() -> None:
    if DECODE_NICE and hasattr(os, "setpriority") and hasattr(threading, "get_native_id"):
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), DECODE_NICE)
        except OSError:  # not permitted here: decode at normal priority
            pass


def cpu_has_fast_bf16() -> bool:
    """Whether this CPU runs bf16 matmuls/convolutions natively (AMX tiles or AVX512-BF16).

    Without them oneDNN emulates bf16 and it is slower than fp32 (measured on an AVX2 EPYC:
    see ``bench/embed.py --precision bf16``).
    """
    cpu = getattr(torch, "cpu", None)
    checks = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    for name in checks:
        fn = getattr(cpu, name, None)
        try:
            if fn is not None and fn():
                return True
        except Exception:  # noqa: BLE001 - private helpers; absence means "no"
            continue
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """Turn ``auto``/``fp32``/``bf16`` into the precision actually used (``fp32`` or ``bf16``).

    ``auto`` is bf16 on CUDA devices that support it and on CPUs with native bf16
    (:func:`cpu_has_fast_bf16`), else fp32.

    Raises:
        SimViewError: unknown precision.
    """
    if precision not in PRECISIONS:
        raise SimViewError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if device.type == "cpu" and cpu_has_fast_bf16() else "fp32"


def _as_list(images: Sequence[ImageLike] | np.ndarray) -> list[ImageLike]:
    if isinstance(images, np.ndarray):
        if images.ndim == 3:
            raise SimViewError("embed_images takes a sequence of images; got one (H, W, 3) array")
        return list(images)
    if isinstance(images, (str, bytes)):
        raise SimViewError("embed_images takes a sequence of images; got one path string")
    return list(images)


def _batches(
    items: list[ImageLike], enc: Encoder, batch_size: int, pool: ThreadPoolExecutor | None
) -> Iterator[np.ndarray]:
    """Yield (B, crop, crop, 3) uint8 batches in order, decoding up to two batches ahead."""
    pp = enc.preprocess
    starts = list(range(0, len(items), batch_size))
    if pool is None:
        for s in starts:
            yield np.stack([prepare(im, pp) for im in items[s : s + batch_size]])
        return
    pending: deque[list[Future[np.ndarray]]] = deque()
    ahead = 2
    nxt = 0

    def submit() -> None:
        nonlocal nxt
        s = starts[nxt]
        pending.append([pool.submit(prepare, im, pp) for im in items[s : s + batch_size]])
        nxt += 1

    while nxt < len(starts) and len(pending) <= ahead:
        submit()
    while pending:
        futs = pending.popleft()
        if nxt < len(starts):
            submit()
        yield np.stack([f.result() for f in futs])


def embed_images(
    encoder: Encoder,
    images: Sequence[ImageLike] | np.ndarray,
    *,
    batch_size: int = 64,
    precision: str = "auto",
    workers: int = 2,
    progress: bool = False,
) -> np.ndarray:
    """Embed images with ``encoder`` (SimView §III-A-3: every crop becomes a feature vector).

    Each image is resized (shorter side to ``encoder.preprocess.resize``, bilinear, antialiased),
    centre-cropped and normalised with the encoder's mean/std, then encoded in batches.
    The encoder is put in eval mode for the call (its train/eval mode is restored after) and its
    parameters are converted to channels_last in place (numerically neutral).

    Args:
        encoder: an :class:`~simview.models.base.Encoder`; its parameters' device is used.
        images: paths (PNG/JPEG/...), (H, W, 3) uint8 arrays or PIL images.
        batch_size: images per forward pass.
        precision: ``auto`` (bf16 only where the hardware runs it natively), ``fp32`` or ``bf16``.
        workers: decoding threads (0 decodes in the calling thread).
        progress: show a tqdm progress bar on stderr.

    Returns:
        (N, encoder.dim) float32 array, rows L2-normalised.

    Raises:
        SimViewError: an unreadable image, a bad argument.
    """
    if batch_size < 1:
        raise SimViewError(f"batch_size must be >= 1, got {batch_size}")
    if workers < 0:
        raise SimViewError(f"workers must be >= 0, got {workers}")
    items = _as_list(images)
    out = np.empty((len(items), encoder.dim), dtype=np.float32)
    if not items:
        return out
    try:
        device = next(encoder.parameters()).device
    except StopIteration:
        device = torch.device("cpu")
    prec = resolve_precision(precision, device)
    log.debug("embedding %d images on %s in %s", len(items), device, prec)
    autocast = (
        torch.autocast(device_type=device.type, dtype=torch.bfloat16)
        if prec == "bf16"
        else nullcontext()
    )
    was_training = encoder.training
    encoder.eval()
    encoder.to(memory_format=torch.channels_last)
    # fp32 on the CPU: ONNX Runtime when installed (about 3x PyTorch here; simview.models.ort)
    forward = ort.inference(encoder) if prec == "fp32" else encoder
    pool = (
        ThreadPoolExecutor(workers, "simview-decode", initializer=_decode_thread_init)
        if workers
        else None
    )
    bar = None
    if progress:
        bar = tqdm(total=len(items), unit="img", desc=f"embed {encoder.name}")
    try:
        row = 0
        buf: torch.Tensor | None = None  # reused normalisation buffer
        with torch.inference_mode():
            for batch in _batches(items, encoder, batch_size, pool):
                u8 = torch.from_numpy(batch)
                if buf is None or buf.shape[0] < len(batch):
                    buf = torch.empty(u8.shape, dtype=torch.float32).permute(0, 3, 1, 2)
                x = normalize(u8, encoder.preprocess, out=buf[: len(batch)])
                x = x.to(device, non_blocking=True)
                with autocast:
                    f = forward(x)
                f = f.float()
                f = f / f.norm(dim=1, keepdim=True).clamp_min(1e-12)
                out[row : row + len(batch)] = f.cpu().numpy()
                row += len(batch)
                if bar is not None:
                    bar.update(len(batch))
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if bar is not None:
            bar.close()
        encoder.train(was_training)
    return out
