"""Instance masks → bounding boxes → square black-padded crops (SimView §III-A-2).

Pixel boxes are ``(x0, y0, x1, y1)`` with x1/y1 exclusive; x is the column, y the row.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from simview.scene.types import STRUCTURAL

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class CropConfig:
    """Which instance masks become crops.

    Attributes:
        skip_categories: categories never cropped; ``"unknown"`` covers id 0 and ids missing
            from the map.
        min_area: smallest mask area in pixels.
        min_side: smallest side (the shorter one) of the tight box in pixels.
    """

    skip_categories: tuple[str, ...] = (*STRUCTURAL, "unknown")
    min_area: int = 400
    min_side: int = 24


@dataclass(frozen=True)
class Detection:
    """One instance visible in a frame.

    Attributes:
        instance_id: instance id (> 0).
        category: its category.
        bbox: tight box of the mask (x0, y0, x1, y1), x1/y1 exclusive.
        mask_area: mask pixels.
        truncated: the box touches the frame border.
    """

    instance_id: int
    category: str
    bbox: Box
    mask_area: int
    truncated: bool

    @property
    def square(self) -> Box:
        """The square crop box (see :func:`square_box`)."""
        return square_box(self.bbox)


def square_box(bbox: Box) -> Box:
    """Grow the shorter side of a box to the longer one, keeping it centred.

    When the growth is odd the extra pixel goes to the right / bottom side.

    Args:
        bbox: (x0, y0, x1, y1) with x1 > x0, y1 > y0.

    Returns:
        (x0, y0, x1, y1) square box containing ``bbox``; it may extend outside the frame.
    """
    x0, y0, x1, y1 = (int(v) for v in bbox)
    w, h = x1 - x0, y1 - y0
    if w <= 0 or h <= 0:
        raise ValueError(f"empty box {bbox}")
    side = max(w, h)
    gx, gy = side - w, side - h
    nx0, ny0 = x0 - gx // 2, y0 - gy // 2
    return (nx0, ny0, nx0 + side, ny0 + side)


def crop_square(rgb: np.ndarray, box: Box) -> np.ndarray:
    """Cut a box out of an image; pixels outside the image are black.

    Args:
        rgb: (H, W, 3) uint8 frame.
        box: (x0, y0, x1, y1), may extend past the frame.

    Returns:
        (y1 - y0, x1 - x0, 3) uint8 crop.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be (H, W, 3), got {rgb.shape}")
    h, w = rgb.shape[:2]
    x0, y0, x1, y1 = box
    out = np.zeros((y1 - y0, x1 - x0, 3), rgb.dtype)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = rgb[sy0:sy1, sx0:sx1]
    return out


def mask_boxes(instance: np.ndarray, min_area: int = 1) -> dict[int, tuple[Box, int]]:
    """Tight box and pixel count of every id > 0 with at least ``min_area`` pixels.

    Args:
        instance: (H, W) int instance-id image (0 = background).
        min_area: ids with fewer pixels are left out.

    Returns:
        id → (box (x0, y0, x1, y1), area), ids ascending.
    """
    from scipy import ndimage

    flat = instance.ravel()
    if flat.size == 0:
        return {}
    if flat.min() < 0:
        raise ValueError("instance ids must be >= 0")
    counts = np.bincount(flat)
    counts[0] = 0
    ids = np.nonzero(counts >= max(1, min_area))[0]
    if len(ids) == 0:
        return {}
    lut = np.zeros(len(counts), np.int32)
    lut[ids] = np.arange(1, len(ids) + 1, dtype=np.int32)
    slices = ndimage.find_objects(lut[instance])
    out: dict[int, tuple[Box, int]] = {}
    for iid, sl in zip(ids, slices, strict=True):
        assert sl is not None
        ys, xs = sl
        out[int(iid)] = (
            (int(xs.start), int(ys.start), int(xs.stop), int(ys.stop)),
            int(counts[iid]),
        )
    return out


def detect(
    instance: np.ndarray,
    categories: Mapping[int, str],
    cfg: CropConfig,
    only: int | None = None,
) -> list[Detection]:
    """Instances of a frame that pass the crop filters.

    Args:
        instance: (H, W) int instance-id image.
        categories: instance id → category (ids not in it are ``"unknown"``).
        cfg: filters.
        only: keep only this instance id.

    Returns:
        Detections sorted by instance id.
    """
    h, w = instance.shape
    skip = set(cfg.skip_categories)
    out = []
    for iid, (box, area) in mask_boxes(instance, cfg.min_area).items():
        if only is not None and iid != only:
            continue
        cat = categories.get(iid, "unknown")
        if cat in skip:
            continue
        x0, y0, x1, y1 = box
        if min(x1 - x0, y1 - y0) < cfg.min_side:
            continue
        trunc = x0 == 0 or y0 == 0 or x1 == w or y1 == h
        out.append(Detection(iid, cat, box, area, bool(trunc)))
    return out
