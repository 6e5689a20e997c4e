from __future__ import annotations

import numpy as np
import pytest
import torch
from models_helpers import real_photos
from PIL import Image

from simview.errors import SimViewError
from simview.models import build_encoder, embed_images, preprocess_image
from simview.models.embed import cpu_has_fast_bf16, resolve_precision


@pytest.fixture(scope="module")
def effnet():
    return build_encoder("effnet-lite0")


@pytest.fixture(scope="module")
def crops(tmp_path_factory):
    """Seven real-photo crops of different sizes and aspect ratios, as PNG files and arrays."""
    d = tmp_path_factory.mktemp("crops")
    rng = np.random.default_rng(0)
    arrays, paths = [], []
    for i, photo in enumerate(real_photos() + real_photos()[:2]):
        h, w = photo.shape[:2]
        s = int(rng.integers(60, min(h, w)))
        y, x = int(rng.integers(0, h - s + 1)), int(rng.integers(0, w - s + 1))
        a = photo[y : y + s, x : x + int(s * rng.uniform(0.6, 1.0))]
        arrays.append(np.ascontiguousarray(a))
        paths.append(d / f"{i:03d}.png")
        Image.fromarray(a).save(paths[-1])
    return arrays, paths


def test_matches_manual_forward(effnet, crops):
    arrays, paths = crops
    f = embed_images(effnet, paths, batch_size=3, precision="fp32", workers=2)
    assert f.shape == (len(paths), 1280) and f.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    x = torch.stack([preprocess_image(a, effnet.preprocess) for a in arrays])
    with torch.no_grad():
        ref = torch.nn.functional.normalize(effnet(x), dim=1).numpy()
    np.testing.assert_allclose(f, ref, atol=1e-5)


def test_invariant_to_batching_workers_and_input_type(effnet, crops):
    arrays, paths = crops
    base = embed_images(effnet, paths, batch_size=64, precision="fp32", workers=0)
    for kw in [dict(batch_size=1, workers=1), dict(batch_size=4, workers=3)]:
        np.testing.assert_allclose(
            embed_images(effnet, paths, precision="fp32", **kw), base, atol=1e-5
        )
    np.testing.assert_allclose(embed_images(effnet, arrays, precision="fp32"), base, atol=1e-5)
    # row i is image i: permuting the input permutes the output
    perm = [3, 0, 6, 1, 5, 2, 4]
    got = embed_images(effnet, [paths[i] for i in perm], batch_size=2, precision="fp32")
    np.testing.assert_allclose(got, base[perm], atol=1e-5)
    # different crops give different features
    sim = base @ base.T
    assert np.all(sim[~np.eye(len(base), dtype=bool)] < 0.999)


def test_restores_train_mode_and_checks_arguments(effnet, crops, tmp_path):
    _, paths = crops
    effnet.train()
    try:
        embed_images(effnet, paths[:1], precision="fp32")
        assert effnet.training
    finally:
        effnet.eval()
    assert embed_images(effnet, [], precision="fp32").shape == (0, 1280)
    bad = tmp_path / "bad.png"
    bad.write_text("not a png")
    with pytest.raises(SimViewError, match="bad.png"):
        embed_images(effnet, [paths[0], bad, paths[1]], batch_size=1, precision="fp32")
    with pytest.raises(SimViewError, match="precision"):
        embed_images(effnet, paths[:1], precision="fp16")
    with pytest.raises(SimViewError, match="batch_size"):
        embed_images(effnet, paths[:1], batch_size=0)
    with pytest.raises(SimViewError, match="sequence"):
        embed_images(effnet, str(paths[0]))  # type: ignore[arg-type]


def test_auto_precision_follows_the_hardware():
    cpu = torch.device("cpu")
    assert resolve_precision("auto", cpu) == ("bf16" if cpu_has_fast_bf16() else "fp32")
    assert resolve_precision("fp32", cpu) == "fp32"
    assert resolve_precision("bf16", cpu) == "bf16"


def test_bf16_features_agree_with_fp32(effnet, crops):
    _, paths = crops
    a = embed_images(effnet, paths[:4], precision="fp32")
    b = embed_images(effnet, paths[:4], precision="bf16")
    cos = np.sum(a * b, axis=1)
    assert np.all(cos > 0.99), cos
