from __future__ import annotations

import numpy as np
import pytest
import torch
import torchvision.transforms as T
from PIL import Image

from simview.errors import SimViewError
from simview.models.preprocess import (
    CLIP_MEAN,
    CLIP_STD,
    IMAGENET_MEAN,
    IMAGENET_STD,
    Preprocess,
    load_image,
    normalize,
    prepare,
    preprocess_image,
)


def _photo(h: int, w: int, seed: int = 0) -> np.ndarray:
    import skimage.data as d

    rng = np.random.default_rng(seed)
    base = np.asarray(Image.fromarray(d.astronaut()).resize((w, h), Image.Resampling.BILINEAR))
    noise = rng.integers(-20, 21, size=base.shape)
    return np.clip(base.astype(int) + noise, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    "hw",
    [(300, 451), (451, 300), (224, 224), (97, 131), (1000, 257), (256, 256), (255, 999), (64, 64)],
)
@pytest.mark.parametrize("stats", [(IMAGENET_MEAN, IMAGENET_STD), (CLIP_MEAN, CLIP_STD)])
def test_matches_torchvision(hw, stats):
    img = _photo(*hw, seed=hw[0])
    pp = Preprocess(256, 224, *stats)
    ref = T.Compose([T.Resize(256), T.CenterCrop(224), T.ToTensor(), T.Normalize(*stats)])(
        Image.fromarray(img)
    )
    ours = preprocess_image(img, pp)
    assert ours.shape == (3, 224, 224) and ours.dtype == torch.float32
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-6)


@pytest.mark.parametrize("resize,crop", [(256, 224), (224, 224), (300, 128)])
def test_geometry_matches_torchvision(resize, crop):
    img = _photo(333, 517)
    ref = np.asarray(T.Compose([T.Resize(resize), T.CenterCrop(crop)])(Image.fromarray(img)))
    ours = prepare(img, Preprocess(resize, crop))
    np.testing.assert_array_equal(ours, ref)


def test_file_and_array_agree(tmp_path):
    img = _photo(120, 200)
    p = tmp_path / "x.png"
    Image.fromarray(img).save(p)
    np.testing.assert_array_equal(prepare(p, Preprocess()), prepare(img, Preprocess()))
    np.testing.assert_array_equal(prepare(str(p), Preprocess()), prepare(img, Preprocess()))


def test_grey_and_rgba_become_rgb(tmp_path):
    grey = _photo(50, 60)[..., 0]
    assert load_image(grey).mode == "RGB"
    np.testing.assert_array_equal(np.asarray(load_image(grey))[..., 2], grey)
    rgba = np.dstack([_photo(50, 60), np.full((50, 60), 7, np.uint8)])
    np.testing.assert_array_equal(np.asarray(load_image(rgba)), rgba[..., :3])
    Image.fromarray(grey).save(tmp_path / "g.png")
    assert load_image(tmp_path / "g.png").mode == "RGB"


def test_normalize_is_channels_last_and_exact():
    pp = Preprocess(256, 224, (0.5, 0.25, 0.0), (0.5, 0.25, 1.0))
    b = torch.tensor([[[[0, 255, 51]]]], dtype=torch.uint8)  # (1, 1, 1, 3)
    x = normalize(b, pp)
    assert x.shape == (1, 3, 1, 1)
    assert x.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(x.flatten(), torch.tensor([-1.0, 3.0, 0.2]))


def test_bad_inputs(tmp_path):
    with pytest.raises(SimViewError, match="not found"):
        load_image(tmp_path / "missing.png")
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    with pytest.raises(SimViewError, match="not a readable image"):
        load_image(bad)
    with pytest.raises(SimViewError, match="uint8"):
        load_image(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(SimViewError, match="shape"):
        load_image(np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(SimViewError):
        Preprocess(200, 224)


def test_dict_round_trip():
    pp = Preprocess(256, 224, CLIP_MEAN, CLIP_STD)
    d = pp.to_dict()
    assert d == {"resize": 256, "crop": 224, "mean": list(CLIP_MEAN), "std": list(CLIP_STD)}
    assert Preprocess.from_dict(d) == pp


def test_images_are_opened_by_the_one_opener(tmp_path):
    # a PNG header claiming 30000 x 30000 is refused before any pixel is decoded
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    bomb = tmp_path / "bomb.png"
    ihdr = struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0)
    head = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
    bomb.write_bytes(head + chunk(b"IDAT", zlib.compress(bytes(4))) + chunk(b"IEND", b""))
    with pytest.raises(SimViewError, match="limit|too large|pixels"):
        load_image(bomb)
    # a 16-bit grey PNG is scaled, not clipped to white
    from PIL import Image

    sixteen = tmp_path / "sixteen.png"
    Image.fromarray(np.full((8, 8), 32768, np.uint16)).save(sixteen)
    assert np.asarray(load_image(sixteen)).max() == 128
