"""Each loader on checkpoints built here in the official key layouts; real effnet weights."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
import torchvision
from models_helpers import randomize_, real_photos
from torch import nn

from simview.errors import SimViewError
from simview.models import (
    ENCODERS,
    build_encoder,
    build_simsiam_predictor,
    build_simsiam_projector,
    preprocess_image,
    sha256_file,
)
from simview.models.encoders import resample_dinov2_pos_embed
from simview.models.weights import find_weights, read_checkpoint

G = torch.Generator().manual_seed(0)
X64 = torch.randn(2, 3, 64, 64, generator=G)
X224 = torch.randn(1, 3, 224, 224, generator=G)


def _close(a, b, tol=1e-5):
    torch.testing.assert_close(a, b, rtol=tol, atol=tol)


# ---------------------------------------------------------------------------------------------
# effnet-lite0: the real shipped weights


def _same_pad(x, k, s):
    ih, iw = x.shape[-2:]
    ph = max((math.ceil(ih / s) - 1) * s + k - ih, 0)
    pw = max((math.ceil(iw / s) - 1) * s + k - iw, 0)
    return F.pad(x, [pw // 2, pw - pw // 2, ph // 2, ph - ph // 2])


def lukemelas_lite0_reference(sd: dict, x: torch.Tensor) -> torch.Tensor:
    """EfficientNet-Lite0 logits computed straight from the lukemelas-layout state dict.

    An independent re-implementation of the original model: TF 'SAME' padding, BN eps 1e-3,
    ReLU6, no squeeze-excitation, identity skip when stride 1 and in == out. Block strides from
    the lite0 block args r1_k3_s11_e1_i32_o16, r2_k3_s22_e6_i16_o24, r2_k5_s22_e6_i24_o40,
    r3_k3_s22_e6_i40_o80, r3_k5_s11_e6_i80_o112, r4_k5_s22_e6_i112_o192, r1_k3_s11_e6_i192_o320.
    """

    def conv(h, w, s=1, groups=1):
        return F.conv2d(_same_pad(h, w.shape[-1], s), w, stride=s, groups=groups)

    def bn(h, p):
        return F.batch_norm(
            h, sd[f"{p}.running_mean"], sd[f"{p}.running_var"], sd[f"{p}.weight"],
            sd[f"{p}.bias"], False, 0.0, 1e-3,
        )  # fmt: skip

    strides = []
    for repeats, stride in [(1, 1), (2, 2), (2, 2), (3, 2), (3, 1), (4, 2), (1, 1)]:
        strides += [stride] + [1] * (repeats - 1)
    h = F.relu6(bn(conv(x, sd["_conv_stem.weight"], 2), "_bn0"))
    for i, s in enumerate(strides):
        p = f"_blocks.{i}"
        inp = h
        if f"{p}._expand_conv.weight" in sd:
            h = F.relu6(bn(conv(h, sd[f"{p}._expand_conv.weight"]), f"{p}._bn0"))
        dw = sd[f"{p}._depthwise_conv.weight"]
        h = F.relu6(bn(conv(h, dw, s, groups=dw.shape[0]), f"{p}._bn1"))
        h = bn(conv(h, sd[f"{p}._project_conv.weight"]), f"{p}._bn2")
        if s == 1 and inp.shape[1] == h.shape[1]:
            h = h + inp
    h = F.relu6(bn(conv(h, sd["_conv_head.weight"]), "_bn1"))
    return F.linear(h.mean((2, 3)), sd["_fc.weight"], sd["_fc.bias"])


@pytest.fixture(scope="module")
def effnet():
    return build_encoder("effnet-lite0")


def _logits(enc, x):
    head = nn.Linear(1280, 1000)
    head.load_state_dict(enc.extras["classifier"])
    with torch.no_grad():
        return head(enc(x))


def test_effnet_weights_are_the_shipped_file(effnet):
    path = find_weights(ENCODERS.get("effnet-lite0").weights)
    assert path is not None and path.name == "efficientnet-lite0-57934424.pth"
    assert effnet.weights_sha256 == sha256_file(path)
    assert len(effnet.weights_sha256) == 64


def test_effnet_classifies_the_cat(effnet):
    x = torch.stack([preprocess_image(im, effnet.preprocess) for im in real_photos()[:2]])
    logits = _logits(effnet, x)
    top5 = logits.topk(5, dim=1).indices
    assert 281 <= int(top5[0, 0]) <= 285, top5[0]  # chelsea: a cat (tabby/tiger/Persian/...)
    assert set(top5[0].tolist()) & set(range(281, 286)) == set(top5[0, :3].tolist())
    assert int(top5[1, 0]) == 967  # coffee: espresso
    assert float(logits[0].softmax(0)[281:286].sum()) > 0.8


def test_effnet_logits_equal_the_reference_model(effnet):
    path = find_weights(ENCODERS.get("effnet-lite0").weights)
    sd = {k: v.float() for k, v in read_checkpoint(path).items()}
    x = torch.stack([preprocess_image(im, effnet.preprocess) for im in real_photos()[:2]])
    with torch.no_grad():
        ref = lukemelas_lite0_reference(sd, x)
    _close(_logits(effnet, x), ref, tol=2e-4)


def test_effnet_timm_layout_loads_too(effnet, tmp_path):
    sd = {f"{k[4:]}": v for k, v in effnet.state_dict().items()}  # strip "net."
    for k, v in effnet.extras["classifier"].items():
        sd[f"classifier.{k}"] = v
    torch.save(sd, tmp_path / "timm.pth")
    again = build_encoder("effnet-lite0", weights=tmp_path / "timm.pth")
    with torch.no_grad():
        _close(again(X64), effnet(X64), tol=0)
    assert again.weights_sha256 == sha256_file(tmp_path / "timm.pth") != effnet.weights_sha256


# ---------------------------------------------------------------------------------------------
# simsiam-rn50: the facebookresearch/simsiam builder's layout


class OfficialSimSiam(nn.Module):
    """simsiam/builder.py: SimSiam(models.resnet50, dim=2048, pred_dim=512)."""

    def __init__(self, dim=2048, pred_dim=512):
        super().__init__()
        self.encoder = torchvision.models.resnet50(num_classes=dim, zero_init_residual=True)
        prev_dim = self.encoder.fc.weight.shape[1]
        self.encoder.fc = nn.Sequential(
            nn.Linear(prev_dim, prev_dim, bias=False),
            nn.BatchNorm1d(prev_dim),
            nn.ReLU(inplace=True),
            nn.Linear(prev_dim, prev_dim, bias=False),
            nn.BatchNorm1d(prev_dim),
            nn.ReLU(inplace=True),
            self.encoder.fc,
            nn.BatchNorm1d(dim, affine=False),
        )
        self.encoder.fc[6].bias.requires_grad = False
        self.predictor = nn.Sequential(
            nn.Linear(dim, pred_dim, bias=False),
            nn.BatchNorm1d(pred_dim),
            nn.ReLU(inplace=True),
            nn.Linear(pred_dim, dim),
        )


@pytest.fixture(scope="module")
def simsiam_ckpt(tmp_path_factory):
    torch.manual_seed(1)
    model = randomize_(OfficialSimSiam(), seed=1)
    sd = {f"module.{k}": v for k, v in model.state_dict().items()}  # DistributedDataParallel
    path = tmp_path_factory.mktemp("simsiam") / "checkpoint_0099.pth.tar"
    opt = torch.optim.SGD(model.parameters(), lr=0.05).state_dict()
    torch.save({"epoch": 100, "arch": "resnet50", "state_dict": sd, "optimizer": opt}, path)
    return model, path


def test_simsiam_official_layout(simsiam_ckpt):
    model, path = simsiam_ckpt
    enc = build_encoder("simsiam-rn50", weights=path)
    assert enc.weights_sha256 == sha256_file(path)
    proj_ref, model.encoder.fc = model.encoder.fc, nn.Identity()
    try:
        with torch.no_grad():
            feats = enc(X64)
            _close(feats, model.encoder(X64))  # features before the projector
            proj = build_simsiam_projector().eval()
            proj.load_state_dict(enc.extras["projector"], strict=True)
            pred = build_simsiam_predictor().eval()
            pred.load_state_dict(enc.extras["predictor"], strict=True)
            z = proj(feats)
            _close(z, proj_ref(feats))
            _close(pred(z), model.predictor(z))
    finally:
        model.encoder.fc = proj_ref
    # extras are copies, not views of the file's tensors
    assert set(enc.extras) == {"projector", "predictor"}
    assert set(enc.extras["projector"]) == set(proj_ref.state_dict())


def test_simsiam_rejects_other_layouts(tmp_path, simsiam_ckpt):
    model, _ = simsiam_ckpt
    torch.save({"state_dict": model.encoder.state_dict()}, tmp_path / "plain.pth")
    with pytest.raises(SimViewError, match="not a SimSiam checkpoint"):
        build_encoder("simsiam-rn50", weights=tmp_path / "plain.pth")
    sd = {f"module.{k}": v for k, v in model.state_dict().items()}
    del sd["module.encoder.layer4.2.bn3.running_var"]
    torch.save({"state_dict": sd}, tmp_path / "cut.pth")
    with pytest.raises(SimViewError, match=r"1 missing keys \(e.g. layer4.2.bn3.running_var"):
        build_encoder("simsiam-rn50", weights=tmp_path / "cut.pth")


# ---------------------------------------------------------------------------------------------
# simclr-rn50: torchvision layout under common wrappers


@pytest.fixture(scope="module")
def resnet50_random():
    torch.manual_seed(2)
    return randomize_(torchvision.models.resnet50(), seed=2)


@pytest.mark.parametrize(
    "wrap",
    [
        lambda sd: sd,  # bare torchvision state dict incl. fc
        lambda sd: {"state_dict": sd},  # tonylins/simclr-converter
        lambda sd: {"state_dict": {f"module.{k}": v for k, v in sd.items()}},
        lambda sd: {
            **{f"encoder.{k}": v for k, v in sd.items()},
            "projector.0.weight": torch.zeros(8, 2048),
        },
        lambda sd: {"model": {f"module.backbone.{k}": v for k, v in sd.items() if "fc" not in k}},
    ],
    ids=["bare", "state_dict", "module", "encoder+head", "backbone-nofc"],
)
def test_simclr_layouts(wrap, resnet50_random, tmp_path):
    path = tmp_path / "resnet50-1x.pth"
    torch.save(wrap(resnet50_random.state_dict()), path)
    enc = build_encoder("simclr-rn50", weights=path)
    ref = torchvision.models.resnet50()
    ref.load_state_dict(resnet50_random.state_dict())
    ref.fc = nn.Identity()
    with torch.no_grad():
        _close(enc(X64), ref.eval()(X64))
    assert enc.preprocess.mean == (0.0, 0.0, 0.0) and enc.preprocess.std == (1.0, 1.0, 1.0)


def test_simclr_rejects_non_resnet(tmp_path):
    torch.save({"state_dict": {"foo.weight": torch.zeros(2)}}, tmp_path / "x.pth")
    with pytest.raises(SimViewError, match="not a torchvision ResNet50"):
        build_encoder("simclr-rn50", weights=tmp_path / "x.pth")
    torch.save(torchvision.models.resnet18().state_dict(), tmp_path / "r18.pth")
    with pytest.raises(SimViewError, match="missing keys|shape mismatch"):
        build_encoder("simclr-rn50", weights=tmp_path / "r18.pth")
    (tmp_path / "junk.pth").write_bytes(b"\x00garbage")
    with pytest.raises(SimViewError, match="cannot read weights file"):
        build_encoder("simclr-rn50", weights=tmp_path / "junk.pth")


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
    _close(resample_dinov2_pos_embed(pos, 16), hub_interpolate_pos_encoding(pos, 224, 224), tol=0)
    _close(resample_dinov2_pos_embed(pos, 37), pos, tol=0)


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
            _close(enc(X224), want, tol=1e-4)


# ---------------------------------------------------------------------------------------------
# clip-rn50 / clip-vitb16: OpenAI TorchScript archive and open_clip state dict


def _clip_source(model: str, seed: int):
    import open_clip
    from open_clip.model import _build_vision_tower

    torch.manual_seed(seed)
    cfg = open_clip.get_model_config(model)
    tower = _build_vision_tower(cfg["embed_dim"], cfg["vision_cfg"], quick_gelu=True)
    randomize_(tower, seed=seed)
    with torch.no_grad():
        for p in tower.parameters():
            p.copy_(p.half().float())  # OpenAI ships fp16 weights: make them exactly representable
        for b in tower.buffers():
            if b.is_floating_point():
                b.copy_(b.half().float())
    return tower.eval()


class _Wrap(nn.Module):
    def __init__(self, visual):
        super().__init__()
        self.visual = visual

    def forward(self, x):
        return self.visual(x)


def _check_clip(name: str, model: str, tmp_path: Path, seed: int):
    tower = _clip_source(model, seed)
    with torch.no_grad():
        want = tower(X224)
    # open_clip / OpenAI state dict of the full CLIP model, fp16, with text-tower keys
    sd = {f"visual.{k}": v.half() for k, v in tower.state_dict().items()}
    sd.update(
        {
            "token_embedding.weight": torch.zeros(4, 8).half(),
            "logit_scale": torch.tensor(4.6),
            "input_resolution": torch.tensor(224),
        }
    )
    torch.save(sd, tmp_path / "sd.pt")
    torch.save(
        {"epoch": 32, "state_dict": {f"module.{k}": v for k, v in sd.items()}}, tmp_path / "t.pt"
    )
    traced = torch.jit.trace(_Wrap(tower), X224, check_trace=False)
    traced.save(str(tmp_path / "jit.pt"))
    for f in ["sd.pt", "t.pt", "jit.pt"]:
        enc = build_encoder(name, weights=tmp_path / f)
        with torch.no_grad():
            _close(enc(X224), want, tol=1e-4)
    assert enc.preprocess.mean[0] == pytest.approx(0.48145466)


def test_clip_rn50_layouts(tmp_path):
    _check_clip("clip-rn50", "RN50", tmp_path, seed=4)


@pytest.mark.slow
def test_clip_vitb16_layouts(tmp_path):
    _check_clip("clip-vitb16", "ViT-B-16", tmp_path, seed=5)


def test_clip_rejects_text_only(tmp_path):
    torch.save({"token_embedding.weight": torch.zeros(4, 8)}, tmp_path / "x.pt")
    with pytest.raises(SimViewError, match="missing keys"):
        build_encoder("clip-rn50", weights=tmp_path / "x.pt")


def test_sha256_cache_follows_the_file(tmp_path):
    import hashlib

    p = tmp_path / "w.bin"
    p.write_bytes(b"abc")
    assert sha256_file(p) == hashlib.sha256(b"abc").hexdigest()
    p.write_bytes(b"abcd")  # new size (and mtime) → recomputed
    assert sha256_file(p) == hashlib.sha256(b"abcd").hexdigest()
