"""dinov2-vitb14: torch.hub and timm layouts, the hub's position-embedding resampling."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from models_helpers import X224, G, close

from simview.models import build_encoder
from simview.models.dinov2 import resample_dinov2_pos_embed

# ---------------------------------------------------------------------------------------------
# dinov2-vitb14: torch.hub and timm layouts


def hub_interpolate_pos_encoding(pos_embed: torch.Tensor, w: int, h: int, patch_size: int = 14):
    """DinoVisionTransformer.interpolate_pos_encoding (facebookresearch/dinov2), verbatim math."""
    N = pos_embed.shape[1] - 1
    class_pos_embed = pos_embed[:, 0]
    patch_pos_embed = pos_embed[:, 1:]
    dim = pos_embed.shape[-1]
    w0, h0 = w // patch_size + 0.1, h // patch_size + 0.1
    patch_pos_embed = F.interpolate(
        patch_pos_embed.reshape(1, int(math.sqrt(N)), int(math.sqrt(N)), dim).permute(0, 3, 1, 2),
        scale_factor=(float(w0 / math.sqrt(N)), float(h0 / math.sqrt(N))),
        mode="bicubic",
    )
    assert int(w0) == patch_pos_embed.shape[-2] and int(h0) == patch_pos_embed.shape[-1]
    patch_pos_embed = patch_pos_embed.permute(0, 2, 3, 1).view(1, -1, dim)
    return torch.cat((class_pos_embed.unsqueeze(0), patch_pos_embed), dim=1)


def test_pos_embed_resampling_matches_hub():
    pos = torch.randn(1, 1 + 37 * 37, 16, generator=G)
    close(resample_dinov2_pos_embed(pos, 16), hub_interpolate_pos_encoding(pos, 224, 224), tol=0)
    close(resample_dinov2_pos_embed(pos, 37), pos, tol=0)


@pytest.fixture(scope="module")
def dinov2_source():
    import timm

    torch.manual_seed(3)
    src = timm.create_model("vit_base_patch14_dinov2", pretrained=False, num_classes=0)  # 518 px
    sd = {k: v + 0.01 * torch.randn_like(v) for k, v in src.state_dict().items()}
    return sd


def _dinov2_reference(sd):
    import timm

    ref = timm.create_model("vit_base_patch14_dinov2", img_size=224, num_classes=0)
    sd = dict(sd)
    sd["pos_embed"] = hub_interpolate_pos_encoding(sd["pos_embed"], 224, 224)
    ref.load_state_dict(sd, strict=True)
    return ref.eval()


@pytest.mark.slow
def test_dinov2_hub_and_timm_layouts(dinov2_source, tmp_path):
    assert dinov2_source["pos_embed"].shape == (1, 1370, 768)
    hub = {**dinov2_source, "mask_token": torch.zeros(1, 768)}
    torch.save(hub, tmp_path / "dinov2_vitb14_pretrain.pth")
    torch.save(dinov2_source, tmp_path / "timm.pth")
    # chunked hub layout (block_chunks=4): blocks.C.I with global block index I
    chunked = {}
    for k, v in hub.items():
        if k.startswith("blocks."):
            i = int(k.split(".")[1])
            k = f"blocks.{i // 3}.{i}." + k.split(".", 2)[2]
        chunked[f"backbone.{k}"] = v
    chunked["dino_head.mlp.0.weight"] = torch.zeros(4, 768)  # training heads are dropped
    torch.save({"teacher": chunked}, tmp_path / "chunked.pth")

    ref = _dinov2_reference(dinov2_source)
    with torch.no_grad():
        want = ref(X224)
    assert want.shape == (1, 768)
    for name in ["dinov2_vitb14_pretrain.pth", "timm.pth", "chunked.pth"]:
        enc = build_encoder("dinov2-vitb14", weights=tmp_path / name)
        with torch.no_grad():
            close(enc(X224), want, tol=1e-4)
