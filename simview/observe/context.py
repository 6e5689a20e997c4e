"""Context crops: the surroundings of an object, to tell identical objects apart.

A tight square crop of one of four identical dining chairs is the same picture as a crop of
its twin; only the surroundings (the wall behind, the window beside, the table edge) say which
one it is. Besides the square crop of SimView §III-A-2 every observation can keep a *context
crop*: the square crop box (:func:`simview.observe.crops.square_box`) grown about its centre to
``factor`` times its side, cut with the same rule (pixels outside the frame are black), and,
when its side exceeds ``max_side``, shrunk to it (the encoder resizes every crop to its input
size anyway; the cap keeps the PNGs small).

Geometry (``s`` = side of the square crop box, ``f`` = ``factor``): the context box is
square with side ``S = round(f * s)``, its centre is the square box's centre (when ``S - s`` is
odd the extra pixel goes to the right / bottom, as in :func:`~simview.observe.crops.square_box`),
so it always contains the square crop box; it may extend past the frame on any side.

:data:`DEFAULT_FACTOR` (2.0: the context box's side is twice the object's longer side) is the
factor ``simview explore --context`` uses; it was picked on the demo homes (docs/context.md).

:func:`surroundings` blacks out the square crop's box inside a context crop, so what is left is
only what surrounds the object (an experiment of docs/context.md: the object is what twins
share, so it is left out).
"""

from __future__ import annotations

import numpy as np
from PIL import Image

from simview.observe.crops import Box, crop_square, square_box

__all__ = [
    "DEFAULT_FACTOR",
    "MAX_SIDE",
    "context_box",
    "context_crop",
    "surroundings",
]

#: Default growth of the square crop's side for the context crop.
DEFAULT_FACTOR = 2.0
#: Longest side in pixels a stored context crop keeps (larger ones are shrunk, area filter).
MAX_SIDE = 320


def context_box(bbox: Box, factor: float = DEFAULT_FACTOR) -> Box:
    """The context box of a tight box: its square box grown ``factor`` times about its centre.

    Args:
        bbox: tight box (x0, y0, x1, y1), x1/y1 exclusive, x1 > x0, y1 > y0.
        factor: growth of the square box's side, >= 1.

    Returns:
        Square (x0, y0, x1, y1) containing ``square_box(bbox)``; it may leave the frame.

    Raises:
        ValueError: an empty box or a factor below 1 (or not finite).
    """
    if not np.isfinite(factor) or factor < 1.0:
        raise ValueError(f"context factor must be a finite number >= 1, got {factor}")
    x0, y0, x1, _ = square_box(bbox)
    s = x1 - x0
    side = max(s, int(round(factor * s)))
    g = side - s
    nx0, ny0 = x0 - g // 2, y0 - g // 2
    return (nx0, ny0, nx0 + side, ny0 + side)


def context_crop(
    rgb: np.ndarray, bbox: Box, factor: float = DEFAULT_FACTOR, max_side: int | None = MAX_SIDE
) -> np.ndarray:
    """Cut the context crop of a tight box out of a frame (black outside the frame).

    Args:
        rgb: (H, W, 3) uint8 frame.
        bbox: tight box (x0, y0, x1, y1) of the object in that frame.
        factor: see :func:`context_box`.
        max_side: shrink the crop (area filter) to this side when it is larger; None keeps it.

    Returns:
        (S, S, 3) uint8 square crop, S = min(context box side, ``max_side``).
    """
    out = crop_square(rgb, context_box(bbox, factor))
    if max_side is not None and out.shape[0] > max_side:
        im = Image.fromarray(out).resize((max_side, max_side), Image.Resampling.BOX)
        out = np.asarray(im, dtype=np.uint8)
    return out


def surroundings(ctx: np.ndarray, bbox: Box, factor: float = DEFAULT_FACTOR) -> np.ndarray:
    """A context crop with the object's square crop box blacked out: the surroundings only.

    Args:
        ctx: (S', S', 3) uint8 context crop of ``bbox`` at ``factor``, as
            :func:`context_crop` cut it (shrunk or not).
        bbox: the tight box the context crop was cut around (frame pixels).
        factor: the factor it was cut with.

    Returns:
        A copy of ``ctx`` with the square crop box (scaled to the crop's side, rounded
        outwards) set to black.

    Raises:
        ValueError: ``ctx`` is not a square RGB crop.
    """
    if ctx.ndim != 3 or ctx.shape[0] != ctx.shape[1] or ctx.shape[2] != 3:
        raise ValueError(f"a context crop is a square RGB image, got shape {ctx.shape}")
    cx0, cy0, cx1, _ = context_box(bbox, factor)
    sx0, sy0, sx1, sy1 = square_box(bbox)
    k = ctx.shape[0] / (cx1 - cx0)
    a0 = max(0, int(np.floor((sx0 - cx0) * k)))
    b0 = max(0, int(np.floor((sy0 - cy0) * k)))
    a1 = min(ctx.shape[1], int(np.ceil((sx1 - cx0) * k)))
    b1 = min(ctx.shape[0], int(np.ceil((sy1 - cy0) * k)))
    out = ctx.copy()
    out[b0:b1, a0:a1] = 0
    return out
