"""The one way every stage opens an image file (or uploaded bytes).

:func:`open_rgb` gives an (H, W, 3) uint8 array from any image a user, a dataset or another
program hands us, and :func:`open_single_channel` a 2-D integer array (16-bit depth or
instance-id PNGs stay 16-bit). Both refuse, with one :class:`~simview.errors.SimViewError` line
that names the file:

- a missing or unreadable file, a file that is not an image, a truncated image;
- a format outside :data:`FORMATS` (Pillow's other decoders, e.g. EPS through Ghostscript, are
  never reached);
- an image whose header claims more than ``max_pixels`` pixels (default
  :data:`MAX_IMAGE_PIXELS`): the size is checked on the header, *before* any pixel is decoded,
  so a 69-byte PNG that claims 30000 x 30000 costs nothing; Pillow's own
  ``DecompressionBombError`` is turned into the same message.

Conversions of :func:`open_rgb`: the EXIF orientation tag is applied (phone photos come out
upright); greyscale, palette, CMYK, YCbCr and alpha images become RGB by Pillow's ``convert("RGB")``
(alpha is dropped, as every stage did before); 16-bit greyscale (Pillow modes ``I;16*`` and
``I`` holding 0..65535) is scaled linearly to 8 bits, ``round(v * 255 / 65535)``, instead of being
clipped to white (what ``convert("RGB")`` does to them).
"""

from __future__ import annotations

import io
import re
import struct
import warnings
from pathlib import Path

import numpy as np
from PIL import (
    BmpImagePlugin,
    GifImagePlugin,
    Image,
    ImageOps,
    JpegImagePlugin,
    PngImagePlugin,
    WebPImagePlugin,
)

from simview.errors import SimViewError

#: Image formats we decode (Pillow format names; ``JPEG`` includes the MPO JPEGs of many phones).
FORMATS = ("PNG", "JPEG", "BMP", "WEBP", "GIF")
#: Their Pillow plugins, imported so that ``Image.open(..., formats=FORMATS)`` knows every name
#: without ``Image.init()`` loading all the others.
_PLUGINS = (
    PngImagePlugin,
    JpegImagePlugin,
    BmpImagePlugin,
    WebPImagePlugin,
    GifImagePlugin,
)
#: Default pixel limit of an opened image: 64 MP (a 48 MP phone photo is 8000 x 6000).
MAX_IMAGE_PIXELS = 64_000_000
#: Modes holding 16-bit samples (0..65535) in one channel.
_SIXTEEN_BIT = ("I;16", "I;16B", "I;16L", "I;16N", "I")
#: Modes :func:`open_single_channel` accepts.
_SINGLE_CHANNEL = ("L", "P", *_SIXTEEN_BIT)

#: What a broken or hostile file can make Pillow raise while reading a header or decoding.
_DECODE_ERRORS = (OSError, ValueError, SyntaxError, EOFError, struct.error, IndexError)


def _name(source: str | Path | bytes, name: str | None) -> str:
    if name is not None:
        return name
    return "uploaded bytes" if isinstance(source, bytes | bytearray) else str(source)


def _open(source: str | Path | bytes, what: str, label: str, max_pixels: int) -> Image.Image:
    """Open ``source`` lazily (header only) and check its format and pixel count."""
    if isinstance(source, bytes | bytearray):
        fp: io.BytesIO | Path = io.BytesIO(bytes(source))
    else:
        fp = Path(source).expanduser()
        if not fp.is_file():
            kind = "is a directory, not a file" if fp.is_dir() else "not found"
            raise SimViewError(f"{label}: {what} {kind}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            im = Image.open(fp, formats=FORMATS)
    except Image.DecompressionBombError as e:
        m = re.search(r"\((\d+) pixels\)", str(e))
        claims = _mp(int(m[1])) if m else "more pixels"
        raise SimViewError(
            f"{label}: {what} claims {claims}, over the limit of {_mp(max_pixels)}"
        ) from None
    except PermissionError:
        raise SimViewError(f"{label}: {what} cannot be read (permission denied)") from None
    except _DECODE_ERRORS:
        raise SimViewError(
            f"{label}: {what} is not a readable image ({', '.join(FORMATS)})"
        ) from None
    w, h = im.size
    if w < 1 or h < 1 or w * h > max_pixels:
        im.close()
        raise SimViewError(
            f"{label}: {what} is {w}x{h} = {_mp(w * h)}, over the limit of {_mp(max_pixels)}"
            if w * h > max_pixels
            else f"{label}: {what} has no pixels ({w}x{h})"
        )
    return im


def _decode(im: Image.Image, what: str, label: str) -> None:
    try:
        im.load()
    except _DECODE_ERRORS as e:
        im.close()
        raise SimViewError(f"{label}: {what} is truncated or corrupt ({e})") from None


def _mp(pixels: int) -> str:
    return f"{pixels / 1e6:.1f} MP"


def image_size(
    source: str | Path | bytes,
    *,
    what: str = "image",
    name: str | None = None,
    max_pixels: int = MAX_IMAGE_PIXELS,
) -> tuple[int, int]:
    """``(width, height)`` of an image from its header, nothing decoded.

    The size is as stored, before any EXIF rotation (what :func:`open_single_channel` returns).

    Raises:
        SimViewError: as :func:`open_rgb`, except for truncation (nothing is decoded).
    """
    label = _name(source, name)
    with _open(source, what, label, max_pixels) as im:
        return im.size


def open_rgb(
    source: str | Path | bytes,
    *,
    what: str = "image",
    name: str | None = None,
    max_pixels: int = MAX_IMAGE_PIXELS,
    exif_transpose: bool = True,
) -> np.ndarray:
    """Decode an image file or uploaded bytes to RGB.

    Args:
        source: a path, or the bytes of an image file.
        what: what the image is, for messages (``"query image"``, ``"crop"``).
        name: how to name the source in messages; default: the path, or ``"uploaded bytes"``.
        max_pixels: largest ``width * height`` accepted, checked on the header before decoding.
        exif_transpose: apply the EXIF orientation tag (phone photos).

    Returns:
        (H, W, 3) uint8 array, C-contiguous (H, W after the EXIF rotation).

    Raises:
        SimViewError: a missing, unreadable, truncated, too large or non-image file, or one in
            a format outside :data:`FORMATS`; one line naming it.
    """
    label = _name(source, name)
    with _open(source, what, label, max_pixels) as im:
        _decode(im, what, label)
        try:
            img = ImageOps.exif_transpose(im) if exif_transpose else im
        except _DECODE_ERRORS:
            img = im  # a broken EXIF block: keep the pixels as stored
        if img.mode in _SIXTEEN_BIT:
            arr = np.asarray(img)
            if arr.size and (int(arr.min()) < 0 or int(arr.max()) > 65535):
                raise SimViewError(f"{label}: {what} has 32-bit samples; save it as 8 or 16 bit")
            grey = np.round(arr.astype(np.float64) * (255.0 / 65535.0)).astype(np.uint8)
            return np.ascontiguousarray(np.repeat(grey[..., None], 3, axis=2))
        try:
            rgb = img.convert("RGB")
        except _DECODE_ERRORS as e:
            raise SimViewError(f"{label}: {what} cannot be converted to RGB ({e})") from None
        return np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8))


def open_single_channel(
    source: str | Path | bytes,
    *,
    what: str = "image",
    name: str | None = None,
    max_pixels: int = MAX_IMAGE_PIXELS,
) -> np.ndarray:
    """Decode a single-channel image (16-bit depth or instance-id PNG) without conversion.

    No EXIF rotation and no scaling: the samples are returned as stored.

    Args:
        source: a path, or the bytes of an image file.
        what: what the image is, for messages (``"depth"``, ``"mask"``).
        name: how to name the source in messages; default: the path, or ``"uploaded bytes"``.
        max_pixels: largest ``width * height`` accepted, checked on the header before decoding.

    Returns:
        (H, W) uint16 array (8-bit and palette images give their values 0..255).

    Raises:
        SimViewError: as :func:`open_rgb`, and for an image with several channels or samples
            outside 0..65535.
    """
    label = _name(source, name)
    with _open(source, what, label, max_pixels) as im:
        if im.mode not in _SINGLE_CHANNEL:
            raise SimViewError(
                f"{label}: {what} must be single-channel (16-bit PNG), got mode {im.mode}"
            )
        _decode(im, what, label)
        arr = np.asarray(im)
    if arr.ndim != 2:
        raise SimViewError(f"{label}: {what} must be single-channel (16-bit PNG)")
    if arr.size and (int(arr.min()) < 0 or int(arr.max()) > 65535):
        raise SimViewError(f"{label}: {what} has samples outside 0..65535")
    return arr.astype(np.uint16)


__all__ = ["FORMATS", "MAX_IMAGE_PIXELS", "image_size", "open_rgb", "open_single_channel"]
