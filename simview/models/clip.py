"""OpenAI CLIP image towers (open_clip): RN50 and ViT-B/16, with QuickGELU as trained.

| key | network | official weights file | features |
|---|---|---|---|
| ``clip-rn50`` | open_clip ModifiedResNet | ``RN50.pt`` | 1024 |
| ``clip-vitb16`` | open_clip VisionTransformer | ``ViT-B-16.pt`` | 512 |

open_clip is the optional ``clip`` extra (``pip install 'simview[clip]'``). It is imported in
one place, :func:`_clip_tower`, when a CLIP network is built, so this module (and
``simview.models``) imports without it; the entries stay registered and building one without
open_clip raises a :class:`~simview.errors.SimViewError` naming the extra.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from simview.errors import SimViewError
from simview.models.base import RANDOM_INIT, Encoder
from simview.models.preprocess import CLIP_MEAN, CLIP_STD, Preprocess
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

RN50_ARCH = "CLIP-ModifiedResNet50"
VITB16_ARCH = "CLIP-ViT-B/16"


def _clip_tower(model: str) -> nn.Module:
    """The open_clip image tower of ``model``: the one import site of the ``clip`` extra."""
    try:  # optional and slow to import: only when a CLIP network is built
        import open_clip
        from open_clip.model import _build_vision_tower
    except ImportError:
        raise SimViewError(
            "CLIP encoders need open_clip: pip install 'simview[clip]' (open_clip_torch)"
        ) from None
    cfg = open_clip.get_model_config(model)
    return _build_vision_tower(cfg["embed_dim"], cfg["vision_cfg"], quick_gelu=True)


def _load_clip_visual(net: nn.Module, path: Path, what: str) -> None:
    sd = unwrap_state_dict(read_checkpoint(path), path)
    sd = strip_prefixes(sd, ("module.",))
    visual = split_prefix(sd, "visual.")
    if not visual and "conv1.weight" in sd:
        visual = dict(sd)  # a bare image-tower state dict
    load_exact(net, visual, what=what, path=path)


class ClipResNetEncoder(Encoder):
    """open_clip ModifiedResNet (OpenAI CLIP RN50): attention-pooled image embedding.

    Freeze points: ``none``, ``conv1`` (the three-conv stem + avg-pool), ``layer1`` …
    ``layer4``. Default ``layer3``.
    """

    def stages(self) -> list[tuple[str, nn.Module]]:
        """See :meth:`Encoder.stages`."""
        n: Any = self.net
        stem = nn.Sequential(
            n.conv1, n.bn1, n.act1, n.conv2, n.bn2, n.act2, n.conv3, n.bn3, n.act3, n.avgpool
        )
        return [
            ("conv1", stem),
            ("layer1", n.layer1),
            ("layer2", n.layer2),
            ("layer3", n.layer3),
            ("layer4", n.layer4),
            ("attnpool", n.attnpool),
        ]


class _ClipViTEmbed(nn.Module):
    def __init__(self, net: Any) -> None:
        super().__init__()
        self.conv1 = net.conv1
        self.class_embedding = net.class_embedding
        self.positional_embedding = net.positional_embedding
        self.patch_dropout = net.patch_dropout
        self.ln_pre = net.ln_pre

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(x)
        x = x.reshape(x.shape[0], x.shape[1], -1).permute(0, 2, 1)
        cls = self.class_embedding.to(x.dtype).view(1, 1, -1).expand(x.shape[0], -1, -1)
        x = torch.cat([cls, x], dim=1) + self.positional_embedding.to(x.dtype)
        return self.ln_pre(self.patch_dropout(x))


class _ClipViTHead(nn.Module):
    def __init__(self, net: Any) -> None:
        super().__init__()
        if net.attn_pool is not None or net.final_ln_after_pool or net.pool_type != "tok":
            raise ValueError("expected an OpenAI-style CLIP ViT (class-token pooling)")
        self.ln_post = net.ln_post
        self.proj = net.proj

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.ln_post(x)[:, 0] @ self.proj


class ClipViTEncoder(Encoder):
    """open_clip VisionTransformer (OpenAI CLIP ViT-B/16): projected class-token embedding.

    Freeze points: ``none``, ``patch_embed`` (conv1 + class/position embedding + ln_pre),
    ``block1`` … ``block12``. Default ``block9``.
    """

    def stages(self) -> list[tuple[str, nn.Module]]:
        """See :meth:`Encoder.stages`."""
        n: Any = self.net
        out: list[tuple[str, nn.Module]] = [("patch_embed", _ClipViTEmbed(n))]
        out += [(f"block{i + 1}", b) for i, b in enumerate(n.transformer.resblocks)]
        out.append(("head", _ClipViTHead(n)))
        return out


CLIP_RN50_WEIGHTS = WeightsSpec(
    "RN50.pt",
    "https://openaipublic.azureedge.net/clip/models/"
    "afeb0e10f9e5a86da6080e35cf09123aca3b358a0c3e3b6c78a7b63bc04b6762/RN50.pt "
    "(openai/CLIP; an open_clip state dict of RN50/openai also loads)",
)
CLIP_VITB16_WEIGHTS = WeightsSpec(
    "ViT-B-16.pt",
    "https://openaipublic.azureedge.net/clip/models/"
    "5806e77cd80f8b59890b7e101eabd078d9fb84e6937f9e85e4ecb61988df416f/ViT-B-16.pt "
    "(openai/CLIP; an open_clip state dict of ViT-B-16/openai also loads)",
)


@ENCODERS.register("clip-rn50", arch=RN50_ARCH, weights=CLIP_RN50_WEIGHTS)
def clip_rn50(*, weights: Path | None = None, load: bool = True) -> Encoder:
    """OpenAI CLIP RN50 image tower (open_clip), 1024-d image embedding.

    Accepts OpenAI's TorchScript archive or an open_clip/OpenAI state dict (``visual.*`` keys;
    text-tower keys are dropped).
    """
    path = resolve_weights("clip-rn50", CLIP_RN50_WEIGHTS, weights) if load else None
    net = _clip_tower("RN50")
    sha = RANDOM_INIT
    if path is not None:
        _load_clip_visual(net, path, "a CLIP RN50 checkpoint (visual.* keys)")
        sha = sha256_file(path)
    return ClipResNetEncoder(
        net,
        name="clip-rn50",
        arch=RN50_ARCH,
        dim=1024,
        preprocess=Preprocess(256, 224, CLIP_MEAN, CLIP_STD),
        weights_sha256=sha,
        default_freeze="layer3",
    )


@ENCODERS.register("clip-vitb16", arch=VITB16_ARCH, weights=CLIP_VITB16_WEIGHTS)
def clip_vitb16(*, weights: Path | None = None, load: bool = True) -> Encoder:
    """OpenAI CLIP ViT-B/16 image tower (open_clip), 512-d image embedding.

    Accepts OpenAI's TorchScript archive or an open_clip/OpenAI state dict (``visual.*`` keys).
    """
    path = resolve_weights("clip-vitb16", CLIP_VITB16_WEIGHTS, weights) if load else None
    net = _clip_tower("ViT-B-16")
    sha = RANDOM_INIT
    if path is not None:
        _load_clip_visual(net, path, "a CLIP ViT-B/16 checkpoint (visual.* keys)")
        sha = sha256_file(path)
    return ClipViTEncoder(
        net,
        name="clip-vitb16",
        arch=VITB16_ARCH,
        dim=512,
        preprocess=Preprocess(256, 224, CLIP_MEAN, CLIP_STD),
        weights_sha256=sha,
        default_freeze="block9",
    )
