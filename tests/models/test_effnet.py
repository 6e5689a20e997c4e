"""effnet-lite0: the real shipped weights, the timm layout, per-block freeze points."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from models_helpers import X64, close, real_photos
from torch import nn

from simview.models import ENCODERS, build_encoder, preprocess_image, sha256_file
from simview.models.weights import find_weights, read_checkpoint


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
    close(_logits(effnet, x), ref, tol=2e-4)


def test_effnet_timm_layout_loads_too(effnet, tmp_path):
    sd = {f"{k[4:]}": v for k, v in effnet.state_dict().items()}  # strip "net."
    for k, v in effnet.extras["classifier"].items():
        sd[f"classifier.{k}"] = v
    torch.save(sd, tmp_path / "timm.pth")
    again = build_encoder("effnet-lite0", weights=tmp_path / "timm.pth")
    with torch.no_grad():
        close(again(X64), effnet(X64), tol=0)
    assert again.weights_sha256 == sha256_file(tmp_path / "timm.pth") != effnet.weights_sha256


# ---------------------------------------------------------------------------------------------
# freeze points and the channels-last training path


def _enc():
    torch.manual_seed(0)
    return build_encoder("effnet-lite0", load=False)


def test_freeze_points_are_blocks_with_stage_names_at_stage_ends():
    enc = _enc()
    pts = enc.freeze_points
    # stage names keep their meaning (whole stage frozen); inner blocks get blocksI.J
    assert pts[:4] == ("none", "stem", "blocks0", "blocks1.0")
    for i, stage in enumerate(enc.net.blocks):
        assert f"blocks{i}" in pts
        inner = [f"blocks{i}.{j}" for j in range(len(stage) - 1)]
        assert all(p in pts for p in inner)
        assert f"blocks{i}.{len(stage) - 1}" not in pts  # the stage's last block is blocksI
    assert pts.index("blocks4") < pts.index("blocks5.0") < pts.index("blocks5.2")
    assert pts.index("blocks5.2") < pts.index("blocks5") < pts.index("blocks6")
    assert enc.default_freeze in pts


def test_split_inside_a_stage_trains_exactly_the_later_blocks():
    enc = _enc()
    frozen, trainable = enc.split("blocks5.2")
    n = enc.net
    want = {
        id(p) for m in (n.blocks[5][3], n.blocks[6], n.conv_head, n.bn2) for p in m.parameters()
    }
    assert {id(p) for p in trainable.parameters()} == want
    assert id(n.blocks[5][2].conv_pw.weight) in {id(p) for p in frozen.parameters()}
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(trainable(frozen(x)), enc(x), rtol=1e-5, atol=1e-5)
    # "blocks4" still freezes exactly stem + stages 0..4
    frozen4, _ = enc.split("blocks4")
    n_params = sum(p.numel() for m in (n.conv_stem, n.bn1, *n.blocks[:5]) for p in m.parameters())
    assert sum(p.numel() for p in frozen4.parameters()) == n_params


def test_channels_last_head_backward_gets_channels_last_gradient_and_same_values():
    enc = _enc().train()
    _, trainable = enc.split("blocks5")
    head = trainable[-1]
    seen = []
    head.bn2.register_full_backward_hook(lambda m, gi, go: seen.append(go[0]))
    h = torch.randn(4, 192, 7, 7)

    grads = {}
    for fmt in (torch.contiguous_format, torch.channels_last):
        trainable.zero_grad()
        trainable.to(memory_format=fmt)
        x = h.clone(memory_format=fmt).requires_grad_(True)
        trainable(x).square().sum().backward()
        grads[fmt] = (x.grad.clone(), head.conv_head.weight.grad.clone())
    assert seen[-1].is_contiguous(memory_format=torch.channels_last)
    for a, b in zip(grads[torch.contiguous_format], grads[torch.channels_last], strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
