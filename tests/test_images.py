"""The one image opener: size limits on the header, 16-bit, CMYK, EXIF, truncation, bad files."""

import io
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from simview.errors import SimViewError
from simview.images import MAX_IMAGE_PIXELS, image_size, open_rgb, open_single_channel


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width x height`` RGB pixels and whose data is 4 zero bytes."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + png_chunk(b"IHDR", ihdr)
        + png_chunk(b"IDAT", zlib.compress(bytes(4)))
        + png_chunk(b"IEND", b"")
    )


def error_of(fn, *args, **kw) -> str:
    with pytest.raises(SimViewError) as e:
        fn(*args, **kw)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def noise(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (h, w, 3), dtype=np.uint8)


def test_decompression_bomb_header_is_refused_before_decoding(tmp_path: Path):
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_header_only(30000, 30000))
    assert bomb.stat().st_size == 69
    msg = error_of(open_rgb, bomb, what="query image")
    assert str(bomb) in msg and "query image" in msg and "900.0 MP" in msg and "limit" in msg
    # under Pillow's own bomb limit but over ours: refused on the header, with the size
    big = tmp_path / "big.png"
    big.write_bytes(png_header_only(9000, 8000))
    msg = error_of(open_rgb, big)
    assert "9000x8000" in msg and "72.0 MP" in msg
    assert 9000 * 8000 > MAX_IMAGE_PIXELS
    error_of(image_size, big)
    error_of(open_single_channel, big)
    # a caller's own smaller limit
    Image.fromarray(noise(20, 30)).save(tmp_path / "small.png")
    error_of(open_rgb, tmp_path / "small.png", max_pixels=599)
    assert open_rgb(tmp_path / "small.png", max_pixels=600).shape == (20, 30, 3)


def test_rgb_png_round_trips_exactly(tmp_path: Path):
    a = noise(17, 23)
    Image.fromarray(a).save(tmp_path / "a.png")
    out = open_rgb(tmp_path / "a.png")
    assert out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, a)
    assert image_size(tmp_path / "a.png") == (23, 17)
    np.testing.assert_array_equal(open_rgb((tmp_path / "a.png").read_bytes()), a)


def test_sixteen_bit_png_is_scaled_not_white(tmp_path: Path):
    ramp = np.linspace(0, 65535, 64 * 16).astype(np.uint16).reshape(16, 64)
    Image.fromarray(ramp).save(tmp_path / "d16.png")
    with Image.open(tmp_path / "d16.png") as im:
        assert im.mode.startswith("I")  # what Pillow hands everyone else
        assert (np.asarray(im.convert("RGB")) == 255).mean() > 0.9  # the all-white bug
    out = open_rgb(tmp_path / "d16.png")
    assert out.shape == (16, 64, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(out[..., 0], np.round(ramp * (255 / 65535)).astype(np.uint8))
    assert (out[..., 0] == out[..., 1]).all() and (out[..., 1] == out[..., 2]).all()
    assert out.min() == 0 and out.max() == 255
    # and the depth opener keeps the 16 bits
    np.testing.assert_array_equal(open_single_channel(tmp_path / "d16.png"), ramp)


def test_cmyk_palette_grey_alpha_become_rgb(tmp_path: Path):
    Image.new("CMYK", (8, 6), (0, 255, 255, 0)).save(tmp_path / "cmyk.jpg", quality=95)
    red = open_rgb(tmp_path / "cmyk.jpg")
    assert red.shape == (6, 8, 3) and red[..., 0].min() > 200 and red[..., 1:].max() < 60
    Image.fromarray(noise(9, 7)).convert("P").save(tmp_path / "p.png")
    assert open_rgb(tmp_path / "p.png").shape == (9, 7, 3)
    grey = np.arange(42, dtype=np.uint8).reshape(6, 7)
    Image.fromarray(grey).save(tmp_path / "l.png")
    np.testing.assert_array_equal(open_rgb(tmp_path / "l.png"), np.repeat(grey[..., None], 3, 2))
    rgba = np.dstack([noise(5, 4), np.full((5, 4), 7, np.uint8)])
    Image.fromarray(rgba).save(tmp_path / "a.png")
    np.testing.assert_array_equal(open_rgb(tmp_path / "a.png"), rgba[..., :3])


def test_exif_orientation_is_honoured(tmp_path: Path):
    # a 40 x 20 (landscape) JPEG tagged "rotate 90° clockwise to view" (orientation 6)
    a = np.zeros((20, 40, 3), np.uint8)
    a[:, :20] = (255, 0, 0)  # left half red, right half blue as stored
    a[:, 20:] = (0, 0, 255)
    exif = Image.Exif()
    exif[0x0112] = 6
    Image.fromarray(a).save(tmp_path / "phone.jpg", exif=exif.tobytes(), quality=95)
    out = open_rgb(tmp_path / "phone.jpg")
    assert out.shape == (40, 20, 3)  # upright: portrait
    assert out[5, 10, 0] > 200 and out[5, 10, 2] < 60  # stored left (red) is now on top
    assert out[35, 10, 2] > 200 and out[35, 10, 0] < 60
    stored = open_rgb(tmp_path / "phone.jpg", exif_transpose=False)
    assert stored.shape == (20, 40, 3)


def test_truncated_missing_and_non_images(tmp_path: Path):
    Image.fromarray(noise(64, 64)).save(tmp_path / "full.png")
    data = (tmp_path / "full.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    msg = error_of(open_rgb, tmp_path / "cut.png", what="crop")
    assert "cut.png" in msg and "truncated" in msg
    assert "not found" in error_of(open_rgb, tmp_path / "nope.png")
    assert "directory" in error_of(open_rgb, tmp_path)
    (tmp_path / "text.png").write_text("hello")
    assert "not a readable image" in error_of(open_rgb, tmp_path / "text.png")
    (tmp_path / "empty.png").write_bytes(b"")
    error_of(open_rgb, tmp_path / "empty.png")
    # formats outside the list are never decoded (here TIFF, which Pillow itself can read)
    Image.fromarray(noise(4, 4)).save(tmp_path / "t.tiff")
    assert "not a readable image" in error_of(open_rgb, tmp_path / "t.tiff")
    assert "uploaded bytes" in error_of(open_rgb, b"GIF89a broken")
    assert "q.jpg" in error_of(open_rgb, b"\xff\xd8\xff", name="q.jpg")


def test_single_channel_refuses_colour(tmp_path: Path):
    Image.fromarray(noise(4, 4)).save(tmp_path / "rgb.png")
    msg = error_of(open_single_channel, tmp_path / "rgb.png", what="depth image")
    assert "single-channel" in msg and "depth image" in msg and "rgb.png" in msg


def test_single_channel_keeps_values(tmp_path: Path):
    ids = np.array([[0, 1, 300], [65535, 7, 0]], np.uint16)
    Image.fromarray(ids).save(tmp_path / "m.png")
    out = open_single_channel(tmp_path / "m.png")
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, ids)
    Image.fromarray(ids.astype(np.uint8)).save(tmp_path / "m8.png")
    np.testing.assert_array_equal(open_single_channel(tmp_path / "m8.png"), ids.astype(np.uint8))


@pytest.fixture(scope="module")
def valid_png() -> bytes:
    buf = io.BytesIO()
    Image.fromarray(noise(12, 10)).save(buf, "PNG")
    return buf.getvalue()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mangled_bytes_open_or_raise_simview_error(valid_png: bytes, data):
    """Cut, flipped or random bytes: an RGB array or SimViewError, never another exception."""
    kind = data.draw(st.sampled_from(["cut", "flip", "random"]))
    raw = bytearray(valid_png)
    if kind == "cut":
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    elif kind == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(raw) - 1))
            raw[i] = data.draw(st.integers(0, 255))
    else:
        raw = bytearray(data.draw(st.binary(max_size=200)))
    for fn in (open_rgb, open_single_channel, image_size):
        try:
            out = fn(bytes(raw))
        except SimViewError as e:
            assert "\n" not in str(e)
            continue
        if fn is open_rgb:
            assert out.ndim == 3 and out.shape[2] == 3 and out.dtype == np.uint8
