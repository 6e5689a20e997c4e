"""One shared test over every registered encoder (architecture, split, weights errors)."""

from __future__ import annotations

import pytest
import torch

from simview.errors import SimViewError
from simview.models import ENCODERS, RANDOM_INIT, Encoder, Preprocess, build_encoder, encoder_names
from simview.models.registry import DEFAULT_ENCODER, Registry
from simview.models.weights import WeightsSpec

EXPECTED = {
    "effnet-lite0": 1280,
    "simsiam-rn50": 2048,
    "simclr-rn50": 2048,
    "dinov2-vitb14": 768,
    "clip-rn50": 1024,
    "clip-vitb16": 512,
}
SIZE = {"clip-rn50": 224, "dinov2-vitb14": 224, "clip-vitb16": 224}
SLOW = {"dinov2-vitb14", "clip-vitb16"}  # ViT-B forwards at 224 px: > 5 s on 2 shared cores

_cache: dict[str, Encoder] = {}


def _random(name: str) -> Encoder:
    if name not in _cache:
        torch.manual_seed(0)
        _cache[name] = build_encoder(name, load=False)
    return _cache[name]


def _params(name):
    return [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in name]


def test_registry_has_the_papers_encoders():
    assert encoder_names() == list(EXPECTED)  # the default first
    assert DEFAULT_ENCODER == "effnet-lite0"
    assert all(n == n.lower() for n in encoder_names())


@pytest.mark.parametrize("name", _params(EXPECTED))
def test_every_encoder(name):
    enc = _random(name)
    assert isinstance(enc, Encoder)
    assert enc.name == name and enc.dim == EXPECTED[name]
    assert isinstance(enc.preprocess, Preprocess) and enc.preprocess.crop == 224
    assert enc.preprocess.resize == 256
    assert enc.weights_sha256 == RANDOM_INIT
    assert isinstance(enc.arch, str) and enc.arch
    assert not enc.training
    assert enc.freeze_points[0] == "none" and enc.default_freeze in enc.freeze_points

    side = SIZE.get(name, 64)  # CNNs with adaptive pooling take small inputs
    x = torch.randn(2, 3, side, side, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        y = enc(x)
        h = x
        for _, stage in enc.stages():
            h = stage(h)
    assert y.shape == (2, enc.dim) and torch.isfinite(y).all()
    assert not torch.allclose(y[0], y[1])  # features depend on the input
    torch.testing.assert_close(h, y, rtol=1e-5, atol=1e-5, msg="stages in order == forward")

    all_ids = {id(p) for p in enc.parameters()}
    run = {"none", enc.default_freeze, enc.freeze_points[-1]}
    for point in enc.freeze_points:
        frozen, trainable = enc.split(point)
        f_ids = {id(p) for p in frozen.parameters()}
        t_ids = {id(p) for p in trainable.parameters()}
        assert not f_ids & t_ids, point  # a partition of the encoder's parameters
        assert f_ids | t_ids == all_ids, point
        if point == "none":
            assert not f_ids
        if point in run:
            with torch.no_grad():
                z = trainable(frozen(x))
            torch.testing.assert_close(z, y, rtol=1e-5, atol=1e-5, msg=f"split at {point}")
    # the default freezes a strict, non-empty part
    frozen, trainable = enc.split(enc.default_freeze)
    assert any(True for _ in frozen.parameters()) and any(True for _ in trainable.parameters())

    with pytest.raises(SimViewError, match="freeze point"):
        enc.split("layer99")


@pytest.mark.parametrize("name", [n for n in EXPECTED if n != "effnet-lite0"])
def test_missing_weights_name_the_file_and_source(name, no_weights_dirs):
    entry = ENCODERS.get(name)
    with pytest.raises(SimViewError) as e:
        build_encoder(name)
    msg = str(e.value)
    assert entry.weights.filename in msg and str(no_weights_dirs) in msg
    assert "http" in msg or "github" in msg or "gs://" in msg
    assert "\n" not in msg


def test_explicit_missing_weights(tmp_path):
    with pytest.raises(SimViewError, match="not found"):
        build_encoder("effnet-lite0", weights=tmp_path / "nope.pth")


def test_unknown_spec():
    with pytest.raises(SimViewError, match="unknown encoder 'resnet9'.*effnet-lite0"):
        build_encoder("resnet9")
    with pytest.raises(SimViewError, match="simview:PATH"):
        build_encoder("simview:")


def test_registry_rejects_bad_keys():
    r = Registry("thing")
    spec = WeightsSpec("f", "x")
    with pytest.raises(ValueError):
        r.register("Upper", arch="A", weights=spec)
    r.register("ok", arch="A", weights=spec)(lambda **kw: None)
    assert r.get("ok").arch == "A" and "ok" in r and len(r) == 1
    with pytest.raises(ValueError):
        r.register("ok", arch="A", weights=spec)
