"""DINOv2 ViT-B/14 (timm ``vit_base_patch14_dinov2``) at a fixed 224 px.

| key | network | official weights file | features |
|---|---|---|---|
| ``dinov2-vitb14`` | timm ``vit_base_patch14_dinov2`` @224 | ``dinov2_vitb14_pretrain.pth`` | 768 |

DINOv2's position embedding (37 x 37 patches at 518 px) is resampled once at load time to the
16 x 16 grid of a 224 px crop, with the hub's own formula (bicubic,
``scale_factor=(16 + 0.1) / 37``, no antialias), so the model runs at a fixed 224 px.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from simview.errors import SimViewError
from simview.models.base import RANDOM_INIT, Encoder
from simview.models.preprocess import IMAGENET_MEAN, IMAGENET_STD, Preprocess
from simview.models.registry import ENCODERS
from simview.models.weights import (
    WeightsSpec,
    load_exact,
    read_checkpoint,
    resolve_weights,
    sha256_file,
    split_prefix,
    strip_prefixes,
    unwrap_state_dict,
)

ARCH = "ViT-B/14"


class _TimmViTEmbed(nn.Module):
    """patch_embed → [CLS] → + pos_embed → norm_pre (timm VisionTransformer, fixed size)."""

    def __init__(self, net: Any) -> None:
        super().__init__()
        if net.dynamic_img_size or net.reg_token is not None or net.no_embed_class:
            raise ValueError("only fixed-size ViTs with one class token are supported")
        self.patch_embed = net.patch_embed
        self.cls_token = net.cls_token
        self.pos_embed = net.pos_embed
        self.pos_drop = net.pos_drop
        self.patch_drop = net.patch_drop
        self.norm_pre = net.norm_pre

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed(x)
        x = torch.cat([self.cls_token.expand(x.shape[0], -1, -1), x], dim=1)
        x = self.pos_drop(x + self.pos_embed)
        return self.norm_pre(self.patch_drop(x))


class _TimmViTHead(nn.Module):
    """Final norm → CLS token (timm ``global_pool="token"``)."""

    def __init__(self, net: Any) -> None:
        super().__init__()
        if net.global_pool != "token" or not isinstance(net.fc_norm, nn.Identity):
            raise ValueError("expected a ViT with CLS-token pooling")
        self.norm = net.norm

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x)[:, 0]


class TimmViTEncoder(Encoder):
    """timm VisionTransformer, CLS-token features after the final norm.

    Freeze points: ``none``, ``patch_embed`` (patch embedding + CLS + position embedding),
    ``block1`` … ``block12`` (``blockN`` freezes the embedding and the first N blocks).
    Default ``block9``: the last three blocks and the final norm trained.
    """

    def stages(self) -> list[tuple[str, nn.Module]]:
        """See :meth:`Encoder.stages`."""
        n: Any = self.net
        out: list[tuple[str, nn.Module]] = [("patch_embed", _TimmViTEmbed(n))]
        out += [(f"block{i + 1}", b) for i, b in enumerate(n.blocks)]
        out.append(("head", _TimmViTHead(n)))
        return out


DINOV2_WEIGHTS = WeightsSpec(
    "dinov2_vitb14_pretrain.pth",
    "https://dl.fbaipublicfiles.com/dinov2/dinov2_vitb14/dinov2_vitb14_pretrain.pth "
    "(facebookresearch/dinov2; the timm file vit_base_patch14_dinov2.lvd142m also loads)",
)


def resample_dinov2_pos_embed(pos: torch.Tensor, grid: int) -> torch.Tensor:
    """Resample a DINOv2 position embedding the way the torch.hub model does at run time.

    ``DinoVisionTransformer.interpolate_pos_encoding``: bicubic, no antialias,
    ``scale_factor = (grid + 0.1) / M`` for an M x M source grid.

    Args:
        pos: (1, 1 + M*M, D) embedding (class token first).
        grid: target grid side (image size // patch size).

    Returns:
        (1, 1 + grid*grid, D) float32 embedding.
    """
    n = pos.shape[1] - 1
    m = int(round(n**0.5))
    if m * m != n:
        raise SimViewError(f"position embedding of {n} patches is not a square grid")
    if m == grid:
        return pos.float()
    cls, patch = pos[:, :1].float(), pos[:, 1:].float()
    d = pos.shape[-1]
    scale = (grid + 0.1) / m
    patch = F.interpolate(
        patch.reshape(1, m, m, d).permute(0, 3, 1, 2),
        scale_factor=(scale, scale),
        mode="bicubic",
        antialias=False,
    )
    assert patch.shape[-2:] == (grid, grid), patch.shape
    return torch.cat([cls, patch.permute(0, 2, 3, 1).reshape(1, grid * grid, d)], dim=1)


_CHUNKED = re.compile(r"^blocks\.\d+\.(\d+)\.(.+)$")


@ENCODERS.register("dinov2-vitb14", arch=ARCH, weights=DINOV2_WEIGHTS)
def dinov2_vitb14(*, weights: Path | None = None, load: bool = True) -> Encoder:
    """DINOv2 ViT-B/14 (Oquab et al. 2023), 768-d CLS feature at 224 px.

    Accepts the torch.hub layout (``cls_token``, ``pos_embed``, ``patch_embed.proj.*``,
    ``blocks.N.*`` with ``ls1/ls2.gamma``, ``norm.*``, ``mask_token``; also chunked
    ``blocks.C.N.*``, and a training checkpoint's ``{"teacher": {"backbone.*", "dino_head.*"}}``
    whose heads are dropped) and the timm layout (the same
    without ``mask_token``). ``mask_token`` (training-only) is dropped; the position embedding
    is resampled to 16 x 16 (:func:`resample_dinov2_pos_embed`).
    """
    path = resolve_weights("dinov2-vitb14", DINOV2_WEIGHTS, weights) if load else None
    import timm  # slow to import (~1.5 s): only when a network is built

    net: Any = timm.create_model(
        "vit_base_patch14_dinov2", pretrained=False, img_size=224, num_classes=0
    )
    sha = RANDOM_INIT
    if path is not None:
        sd = unwrap_state_dict(read_checkpoint(path), path, keys=("state_dict", "model", "teacher"))
        sd = strip_prefixes(sd, ("module.",))
        if any(k.startswith("backbone.") for k in sd):  # DINOv2 training checkpoint: drop heads
            sd = split_prefix(sd, "backbone.")
        sd = {k: v for k, v in sd.items() if k != "mask_token"}
        sd = {
            (f"blocks.{m[1]}.{m[2]}" if (m := _CHUNKED.match(k)) else k): v for k, v in sd.items()
        }
        if "pos_embed" in sd:
            sd["pos_embed"] = resample_dinov2_pos_embed(
                sd["pos_embed"], net.patch_embed.grid_size[0]
            )
        load_exact(
            net, sd, what="a DINOv2 ViT-B/14 state dict (torch.hub or timm layout)", path=path
        )
        sha = sha256_file(path)
    return TimmViTEncoder(
        net,
        name="dinov2-vitb14",
        arch=ARCH,
        dim=768,
        preprocess=Preprocess(256, 224, IMAGENET_MEAN, IMAGENET_STD),
        weights_sha256=sha,
        default_freeze="block9",
    )
