"""EfficientNet-Lite0's per-block freeze points and its channels-last training path."""

from __future__ import annotations

import torch

from simview.models import build_encoder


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
