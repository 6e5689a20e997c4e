import pytest
import torch
import torchvision.transforms.functional as TF

from simview.train.augment import AugmentConfig, BatchAugment, adjust_hue, resized_crop_boxes

MEAN, STD = (0.5, 0.4, 0.3), (0.2, 0.25, 0.3)


def _crops(b=6, s=24, seed=0):
    return torch.randint(
        0, 256, (b, 3, s, s), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed)
    )


def _norm(x):
    return (x - torch.tensor(MEAN).view(1, 3, 1, 1)) / torch.tensor(STD).view(1, 3, 1, 1)


def _off(**kw):
    base = dict(size=24, scale=(1.0, 1.0), ratio=(1.0, 1.0), jitter_p=0.0, gray_p=0.0, flip_p=0.0)
    base.update(kw)
    return AugmentConfig(**base)


def test_identity_parameters_reproduce_the_normalised_crop():
    x = _crops()
    out = BatchAugment(_off(), MEAN, STD)(x, torch.Generator().manual_seed(1))
    torch.testing.assert_close(out, _norm(x.float() / 255), atol=1e-5, rtol=0)


def test_flip_and_grayscale():
    x = _crops()
    out = BatchAugment(_off(flip_p=1.0), MEAN, STD)(x, torch.Generator().manual_seed(1))
    torch.testing.assert_close(out, _norm(x.float().flip(-1) / 255), atol=1e-5, rtol=0)
    gray = BatchAugment(_off(gray_p=1.0), (0.0,) * 3, (1.0,) * 3)(x, torch.Generator())
    torch.testing.assert_close(gray[:, 0], gray[:, 1])
    torch.testing.assert_close(gray[:, 1], gray[:, 2])
    ref = TF.rgb_to_grayscale(x.float() / 255)[:, 0]
    torch.testing.assert_close(gray[:, 0], ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("shift", [-0.1, 0.0, 0.05, 0.1, 0.37])
def test_hue_matches_torchvision(shift):
    x = torch.rand(3, 3, 10, 10, generator=torch.Generator().manual_seed(2))
    ref = TF.adjust_hue(x, shift)
    ours = adjust_hue(x, torch.full((3,), shift))
    torch.testing.assert_close(ours, ref, atol=2e-5, rtol=0)


def test_boxes_respect_scale_ratio_and_bounds():
    box = resized_crop_boxes(4000, (0.2, 1.0), (3 / 4, 4 / 3), torch.Generator().manual_seed(0))
    cx, cy, w, h = box.unbind(1)
    area = w * h
    assert (area >= 0.2 - 1e-5).all() and (area <= 1 + 1e-5).all()
    full = (w == 1) & (h == 1)
    r = w / h
    assert ((r >= 3 / 4 - 1e-5) & (r <= 4 / 3 + 1e-5) | full).all()
    assert (cx - w / 2 >= -1e-6).all() and (cx + w / 2 <= 1 + 1e-6).all()
    assert (cy - h / 2 >= -1e-6).all() and (cy + h / 2 <= 1 + 1e-6).all()


def test_seeded_and_varied():
    x = _crops()
    aug = BatchAugment(AugmentConfig(size=16), MEAN, STD)
    a = aug(x, torch.Generator().manual_seed(5))
    b = aug(x, torch.Generator().manual_seed(5))
    c = aug(x, torch.Generator().manual_seed(6))
    assert a.shape == (6, 3, 16, 16)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert (a - c).abs().max() > 0.1
    # Values stay inside the normalised [0, 1] range.
    lo = _norm(torch.zeros(1, 3, 1, 1)).view(1, 3, 1, 1)
    hi = _norm(torch.ones(1, 3, 1, 1)).view(1, 3, 1, 1)
    assert (a >= lo - 1e-5).all() and (a <= hi + 1e-5).all()


def test_jitter_brightness_only_scales():
    x = _crops()
    cfg = _off(jitter_p=1.0, contrast=0.0, saturation=0.0, hue=0.0, brightness=0.4)
    out = BatchAugment(cfg, (0.0,) * 3, (1.0,) * 3)(x, torch.Generator().manual_seed(3))
    src = x.float() / 255
    # Each image is src * f clamped, with one f per image in [0.6, 1.4].
    for i in range(x.shape[0]):
        m = (src[i] > 0.05) & (out[i] < 0.999)
        f = out[i][m] / src[i][m]
        assert 0.6 - 1e-4 <= float(f.mean()) <= 1.4 + 1e-4
        torch.testing.assert_close(f, torch.full_like(f, float(f.mean())), atol=1e-4, rtol=0)


@pytest.mark.parametrize(
    "cfg",
    [
        AugmentConfig(size=24),  # SimSiam's defaults: every step, random order
        AugmentConfig(size=24, jitter_p=1.0, gray_p=0.5, flip_p=0.5, hue=0.3),
        AugmentConfig(size=24, jitter_p=0.0, gray_p=0.0),  # resized crop and flip only
        AugmentConfig(size=24, jitter_p=1.0, hue=0.0),  # no hue step
        AugmentConfig(size=16, scale=(0.05, 0.3)),  # small boxes: upsampling
        AugmentConfig(size=40, scale=(1.0, 1.0), ratio=(0.5, 2.0)),  # larger than the source
    ],
)
def test_compiled_views_equal_the_tensor_reference(cfg):
    x = _crops(b=11, s=32, seed=4)
    aug = BatchAugment(cfg, MEAN, STD)
    for seed in range(4):
        prm = aug.draw(len(x), torch.Generator().manual_seed(seed))
        ref = aug.reference(x, prm)
        got = aug._compiled(x, prm)
        assert got.shape == ref.shape and got.dtype == torch.float32
        torch.testing.assert_close(got, ref, atol=1e-4, rtol=0)


def test_compiled_and_reference_draw_the_same_views_and_split_over_threads():
    x = _crops(b=9, s=32, seed=5)
    cfg = AugmentConfig(size=24)
    a = BatchAugment(cfg, MEAN, STD)(x, torch.Generator().manual_seed(7))
    b = BatchAugment(cfg, MEAN, STD, compiled=False)(x, torch.Generator().manual_seed(7))
    torch.testing.assert_close(a, b, atol=1e-4, rtol=0)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        c = BatchAugment(cfg, MEAN, STD)(x, torch.Generator().manual_seed(7))
    finally:
        torch.set_num_threads(threads)
    torch.testing.assert_close(a, c, atol=0, rtol=0)  # each image is one thread's, whole
