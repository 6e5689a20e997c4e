"""ONNX Runtime inference (simview.models.ort): the same outputs as PyTorch, or PyTorch itself."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from simview.models import ort

pytestmark = pytest.mark.skipif(not ort.available(), reason="onnxruntime not installed")


def _net() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Conv2d(3, 8, 3, padding=1),
        nn.BatchNorm2d(8),
        nn.ReLU6(),
        nn.Conv2d(8, 8, 3, padding=1, groups=8),
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
    ).eval()


def test_onnx_runtime_gives_the_modules_outputs():
    net = _net()
    x = torch.randn(5, 3, 16, 16)
    run = ort.inference(net)
    assert ort.session_for(net, x) is not None
    with torch.inference_mode():
        want = net(x)
        got = run(x)
        other = run(torch.randn(3, 3, 16, 16))  # another batch size: its own session
    assert got.shape == want.shape and other.shape == (3, 8)
    np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-5)
    channels_last = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        np.testing.assert_allclose(run(channels_last).numpy(), want.numpy(), atol=1e-5)


def test_each_batch_size_has_its_own_session_and_few_are_kept():
    net = _net()
    run = ort.inference(net)
    with torch.inference_mode():
        first = ort.session_for(net, torch.randn(4, 3, 16, 16))
        assert ort.session_for(net, torch.randn(4, 3, 16, 16)) is first  # reused
        assert ort.session_for(net, torch.randn(2, 3, 16, 16)) is not first
        for b in range(1, ort.SESSIONS_PER_MODULE + 4):
            x = torch.randn(b, 3, 16, 16)
            np.testing.assert_allclose(run(x).numpy(), net(x).numpy(), atol=1e-5)
        assert len(ort._sessions[net]["sessions"]) == ort.SESSIONS_PER_MODULE
        assert len(ort._sessions[net]["models"]) == 1  # exported once for every batch size
        assert run(torch.randn(0, 3, 16, 16)).shape == (0, 8)  # an empty batch: PyTorch


def test_an_in_place_change_of_the_weights_is_seen():
    net = _net()
    x = torch.randn(2, 3, 16, 16)
    run = ort.inference(net)
    with torch.inference_mode():
        before = run(x)
    with torch.no_grad():
        net[0].weight.mul_(2.0)  # what an optimiser step does
    with torch.inference_mode():
        after, want = run(x), net(x)
    assert not np.allclose(after.numpy(), before.numpy())
    np.testing.assert_allclose(after.numpy(), want.numpy(), atol=1e-5)


def test_pytorch_runs_what_onnx_runtime_should_not(monkeypatch):
    net = _net()
    x = torch.randn(2, 3, 16, 16)
    training = _net().train()
    assert ort.session_for(training, x) is None  # batch statistics: PyTorch
    assert ort.session_for(net, x.double()) is None  # not fp32
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert ort.session_for(net, x) is None
    monkeypatch.setenv(ort.ENV, "0")
    assert not ort.available() and ort.session_for(_net(), x) is None


def test_exporting_a_split_keeps_each_layers_mode():
    """A new container (Encoder.split) is in training mode while its layers are in eval mode."""
    net = _net()
    part = nn.Sequential(*list(net)[:3])  # training=True, its layers eval
    assert part.training and not any(m.training for m in part)
    x = torch.randn(2, 3, 16, 16)
    assert ort.session_for(part, x) is not None
    assert part.training and not any(m.training for m in part)  # flags restored one by one
    with torch.inference_mode():
        np.testing.assert_allclose(
            ort.inference(part)(x).numpy(), part(x).numpy(), atol=1e-5
        )  # eval-mode BatchNorm on both sides


def test_an_encoder_embeds_the_same_with_and_without_onnx_runtime(monkeypatch, tmp_path):
    from simview.memory import encoding
    from simview.models import embed_images

    enc = encoding.build_encoder("effnet-lite0")
    rng = np.random.default_rng(0)
    crops = [rng.integers(0, 255, (40 + 9 * k, 50, 3), dtype=np.uint8) for k in range(6)]
    fast = embed_images(enc, crops, batch_size=4, precision="fp32")
    assert ort._sessions.get(enc)  # ONNX Runtime ran it, not a silent fallback
    monkeypatch.setenv(ort.ENV, "0")
    slow = embed_images(enc, crops, batch_size=4, precision="fp32")
    assert np.abs(fast - slow).max() < 1e-4
    assert (np.sum(fast * slow, axis=1) > 0.99999).all()


def test_a_session_with_the_batch_fixed_gives_the_free_axis_outputs_and_only_that_batch():
    net = _net()
    model = ort.export_onnx(net, (3, 16, 16))
    free = ort.make_session(model, None, 1)
    fixed = ort.make_session(model, 4, 1)
    x = torch.randn(4, 3, 16, 16).numpy()
    np.testing.assert_array_equal(fixed.run(None, {"x": x})[0], free.run(None, {"x": x})[0])
    assert free.run(None, {"x": x[:3]})[0].shape == (3, 8)  # the free axis takes any batch
    with pytest.raises(Exception, match="(?i)dimension|shape"):
        fixed.run(None, {"x": x[:3]})  # the fixed one only its own
