"""Cached mode: precomputed frozen-part outputs for a bank of augmented views per crop.

With the early layers frozen (presets b and d), their output for a given augmented view never
changes during training. The bank stores, for every crop, ``A`` (default 8) augmented views
passed through the frozen part once; a training step then draws two *different* bank entries
of the same crop (``same-crop``) or one entry each of two observations of the same instance
(``cross-view``) and runs only the trained part and the heads. The views are the same
distribution as the naive mode's but there are only ``A`` per crop instead of a fresh pair
every epoch; ``bench/finetune.py`` measures what that costs in mAP.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import torch
from torch import nn
from tqdm import tqdm

from simview.errors import SimViewError
from simview.models import ort
from simview.train.augment import BatchAugment

log = logging.getLogger(__name__)


class FeatureBank:
    """Frozen-part outputs of ``A`` augmented views of each of ``N`` crops.

    Attributes:
        feats: (N, A, *S) float16 (float32 if float16 would overflow) frozen-part outputs.
    """

    def __init__(self, feats: torch.Tensor) -> None:
        self.feats = feats

    @property
    def size(self) -> int:
        """A, views per crop."""
        return int(self.feats.shape[1])

    def nbytes(self) -> int:
        """Memory held by the bank in bytes."""
        return self.feats.numel() * self.feats.element_size()

    def draw(
        self, idx: torch.Tensor, partner: torch.Tensor, g: torch.Generator, dtype: torch.dtype
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Two views per pair: entry ``a1`` of crop ``idx`` and a different entry of ``partner``.

        Args:
            idx: (B,) crop indices.
            partner: (B,) partner crop indices (equal to ``idx`` for same-crop pairs).
            g: random generator.
            dtype: dtype of the returned tensors.

        Returns:
            Two (B, *S) tensors. Entries always differ (``a2 != a1``) when A > 1, so a same-crop
            pair is never one view twice.
        """
        b, a = idx.shape[0], self.size
        a1 = (torch.rand(b, generator=g) * a).long()
        if a > 1:
            a2 = (torch.rand(b, generator=g) * (a - 1)).long()
            a2 = torch.where(a2 >= a1, a2 + 1, a2)
        else:
            a2 = a1
        return self.feats[idx, a1].to(dtype), self.feats[partner, a2].to(dtype)


def build_bank(
    images: torch.Tensor,
    frozen: Callable[[torch.Tensor], torch.Tensor],
    augment: BatchAugment,
    *,
    size: int,
    g: torch.Generator,
    device: torch.device,
    batch_size: int = 64,
    autocast_dtype: torch.dtype | None = None,
    channels_last: bool = False,
    max_bytes: int = 8 << 30,
    progress: bool = False,
) -> FeatureBank:
    """Run ``size`` augmented views of every crop through the frozen part.

    Args:
        images: (N, 3, S, S) uint8 crops (CPU).
        frozen: the frozen part, in eval mode.
        augment: the view sampler (same as the naive mode's).
        size: A, views per crop (>= 1; >= 2 so same-crop pairs differ).
        g: random generator for the views.
        device: where the frozen part runs.
        batch_size: crops per forward pass.
        autocast_dtype: autocast dtype (e.g. ``torch.bfloat16``) or None for float32.
        channels_last: feed channels-last inputs.
        max_bytes: refuse banks larger than this.
        progress: show a progress bar.

    Returns:
        The :class:`FeatureBank` (on CPU).

    Raises:
        SimViewError: for ``size < 1`` or a bank over ``max_bytes``.
    """
    if size < 1:
        raise SimViewError(f"--bank-size must be >= 1, got {size}")
    n = images.shape[0]
    feats: torch.Tensor | None = None
    total = n * size
    bar = tqdm(total=total, desc="bank", unit="view", disable=not progress, leave=False)
    k = 0
    # the frozen part is only run forward: ONNX Runtime when installed (simview.models.ort)
    run = ort.inference(frozen) if isinstance(frozen, nn.Module) else frozen
    with torch.inference_mode():
        for a in range(size):
            for s in range(0, n, batch_size):
                x = augment(images[s : s + batch_size].to(device), g)
                if channels_last:
                    x = x.contiguous(memory_format=torch.channels_last)
                with torch.autocast(
                    device.type,
                    dtype=autocast_dtype or torch.float32,
                    enabled=autocast_dtype is not None,
                ):
                    h = run(x).float()
                if feats is None:
                    need = total * h[0].numel() * 2
                    if need > max_bytes:
                        raise SimViewError(
                            f"the cached bank would need {need / 2**30:.1f} GiB "
                            f"({n} crops x {size} views x {tuple(h.shape[1:])}); lower "
                            "--bank-size or --max-per-instance, or use --no-cached"
                        )
                    feats = torch.empty((n, size, *h.shape[1:]), dtype=torch.float16)
                h16 = h.to(torch.float16).cpu()
                if not torch.isfinite(h16).all():
                    if feats.dtype != torch.float32:
                        log.warning("frozen outputs overflow float16; the bank uses float32")
                        feats = feats.float()
                    h16 = h.cpu()
                feats[s : s + x.shape[0], a] = h16.to(feats.dtype)
                k += x.shape[0]
                bar.update(x.shape[0])
    bar.close()
    assert feats is not None
    log.info(
        "bank: %d crops x %d views, %.1f MiB", n, size, feats.numel() * feats.element_size() / 2**20
    )
    return FeatureBank(feats)
