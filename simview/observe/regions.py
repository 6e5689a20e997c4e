"""Candidate regions of a whole photo: where the photographed object may be (no mask needed).

A person hands the robot a whole photo, not a crop cut with a ground-truth mask. Without a mask
the query is embedded as a small, fixed set of square regions and each instance is scored by its
best region (:mod:`simview.memory.photo`). :func:`candidate_regions` is that set, for an image of
width W and height H, with s = min(W, H):

- the whole image (as given, not squared: the encoder's preprocessing resizes it);
- centred squares of side ``scale · s`` for each ``centred`` scale (default 0.75, 0.5, 0.35);
- offset squares of side ``scale · s`` for each ``offset`` scale (default 0.5, 0.35), centred at
  (W/2 ± ``shift`` · W, H/2 ± ``shift`` · H) for the four diagonal shifts and the four axis
  shifts (default ``shift`` 0.22), each moved inside the image.

With the defaults that is 1 + 3 + 2 · 8 = 20 regions (:data:`DEFAULT_REGIONS`), few enough to
embed in one batch. Regions are boxes (x0, y0, x1, y1) in pixels, x1 / y1 exclusive, inside the
image; duplicates (a tiny image) are removed, order kept.

Caller boxes (``simview query --crop given --box x0,y0,x1,y1``) are checked by
:func:`check_box` and squared like observation crops (:func:`simview.observe.crops.square_box`,
black outside the image). No torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simview.errors import SimViewError
from simview.observe.crops import crop_square, square_box

Box = tuple[int, int, int, int]

#: How a query photo is cut: ``full`` (the whole image, one region), ``given`` (the caller's
#: box), ``auto`` (the candidate regions of :func:`candidate_regions`).
CROP_MODES = ("full", "given", "auto")


@dataclass(frozen=True)
class RegionConfig:
    """The candidate-region set (see the module docstring).

    Attributes:
        centred: side / min(W, H) of the centred squares.
        offset: side / min(W, H) of the offset squares.
        shift: offset of their centres from the image centre, as a fraction of W and H.
    """

    centred: tuple[float, ...] = (0.75, 0.5, 0.35)
    offset: tuple[float, ...] = (0.5, 0.35)
    shift: float = 0.22

    def __post_init__(self) -> None:
        """Reject scales outside (0, 1] and shifts outside [0, 0.5)."""
        for s in (*self.centred, *self.offset):
            if not 0 < s <= 1:
                raise SimViewError(f"region scales must be in (0, 1], got {s}")
        if not 0 <= self.shift < 0.5:
            raise SimViewError(f"region shift must be in [0, 0.5), got {self.shift}")


#: Number of regions of the default set on an image of at least a few pixels.
DEFAULT_REGIONS = 20

_SHIFTS = ((-1, -1), (1, -1), (-1, 1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1))


def _square(cx: float, cy: float, side: int, w: int, h: int) -> Box:
    """A square of ``side`` pixels centred near (cx, cy), moved inside the W × H image."""
    side = max(1, min(side, w, h))
    x0 = int(round(cx - side / 2))
    y0 = int(round(cy - side / 2))
    x0 = min(max(x0, 0), w - side)
    y0 = min(max(y0, 0), h - side)
    return (x0, y0, x0 + side, y0 + side)


def candidate_regions(width: int, height: int, cfg: RegionConfig | None = None) -> list[Box]:
    """The candidate regions of a ``width`` × ``height`` photo, whole image first.

    Args:
        width: image width in pixels (≥ 1).
        height: image height in pixels (≥ 1).
        cfg: the region set (default :class:`RegionConfig`).

    Returns:
        Boxes (x0, y0, x1, y1) inside the image, without duplicates.
    """
    cfg = cfg or RegionConfig()
    w, h = int(width), int(height)
    if w < 1 or h < 1:
        raise SimViewError(f"an image of {w}x{h} pixels has no regions")
    s = min(w, h)
    out: list[Box] = [(0, 0, w, h)]
    for scale in cfg.centred:
        out.append(_square(w / 2, h / 2, int(round(scale * s)), w, h))
    for scale in cfg.offset:
        for dx, dy in _SHIFTS:
            cx = w / 2 + dx * cfg.shift * w
            cy = h / 2 + dy * cfg.shift * h
            out.append(_square(cx, cy, int(round(scale * s)), w, h))
    seen: set[Box] = set()
    unique = []
    for b in out:
        if b not in seen:
            seen.add(b)
            unique.append(b)
    return unique


def parse_box(text: str) -> Box:
    """``"x0,y0,x1,y1"`` (integers, pixels) as a box.

    Raises:
        SimViewError: not four comma-separated integers.
    """
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 4:
        raise SimViewError(f"--box must be x0,y0,x1,y1 in pixels (four integers), got {text!r}")
    return (vals[0], vals[1], vals[2], vals[3])


def check_box(box: Box, width: int, height: int, where: str) -> Box:
    """A caller's box, checked against the image: non-empty and overlapping it.

    Parts outside the image are clipped away (a box partly outside is common when a person
    drags it past the border); a box wholly outside, or empty, is refused.

    Args:
        box: (x0, y0, x1, y1) in pixels of the upright image, x1 / y1 exclusive.
        width: image width.
        height: image height.
        where: names the image in the message.

    Raises:
        SimViewError: an empty box or one that does not overlap the image.
    """
    x0, y0, x1, y1 = (int(v) for v in box)
    if x1 <= x0 or y1 <= y0:
        raise SimViewError(
            f"{where}: box {box} is empty; give x0,y0,x1,y1 with x1 > x0 and y1 > y0"
        )
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if cx1 <= cx0 or cy1 <= cy0:
        raise SimViewError(
            f"{where}: box {box} lies outside the {width}x{height} image; "
            "give pixel coordinates of the upright photo"
        )
    return (cx0, cy0, cx1, cy1)


def cut_regions(rgb: np.ndarray, boxes: list[Box], *, square: bool = False) -> list[np.ndarray]:
    """The pixels of each box of an (H, W, 3) image (with ``square``: squared, black outside)."""
    out = []
    for b in boxes:
        if square:
            out.append(crop_square(rgb, square_box(b)))
        else:
            x0, y0, x1, y1 = b
            out.append(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
    return out


__all__ = [
    "CROP_MODES",
    "DEFAULT_REGIONS",
    "Box",
    "RegionConfig",
    "candidate_regions",
    "check_box",
    "cut_regions",
    "parse_box",
]
