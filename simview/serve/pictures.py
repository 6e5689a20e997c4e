"""The images the service sends: stored crops and the map of a home.

Crops are found by obs_id in the memory (never by a path from the request), decoded through
:func:`simview.images.open_rgb` and sent as PNG. The map is the free-space map recorded with
the memory (:meth:`simview.observe.freespace.FreeSpace.to_image`: free cells white, blocked
grey) with every object (not floors, walls, ...) as a blue dot, the highlighted instance as a
red ring and its navigation goal as a green cross.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, ImageDraw

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.observe.freespace import FreeSpace
from simview.scene.types import STRUCTURAL
from simview.serve.homes import Home, NotFound

Vec3 = tuple[float, float, float]

#: Colours on the map (RGB).
INSTANCE_COLOUR = (60, 110, 230)
HIGHLIGHT_COLOUR = (220, 30, 30)
GOAL_COLOUR = (20, 160, 60)


def png_bytes(image: np.ndarray) -> bytes:
    """(H, W, 3) uint8 as PNG bytes."""
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def crop_png(home: Home, obs_id: int) -> bytes:
    """The stored crop of an observation as PNG.

    Raises:
        NotFound: the memory has no such observation, or its crop file is gone.
    """
    snap = home.snapshot
    row = snap.row_of_obs.get(obs_id)
    if row is None:
        raise NotFound(f"home {home.name!r} has no observation {obs_id}")
    try:
        rgb = open_rgb(str(snap.memory.crop[row]), what="crop", exif_transpose=False)
    except SimViewError:
        raise NotFound(f"the crop of observation {obs_id} is not available") from None
    return png_bytes(rgb)


def map_png(home: Home, highlight: int | None = None) -> bytes:
    """The home's free-space map with its instances, one highlighted with its goal.

    Raises:
        NotFound: no free-space map was recorded with the memory, or ``highlight`` is not an
            instance of the map.
    """
    fs = home.free_space
    if fs is None:
        raise NotFound(f"home {home.name!r} has no free-space map")
    instances = home.snapshot.memory.instances
    if highlight is not None and highlight not in instances:
        raise NotFound(f"home {home.name!r} has no instance {highlight}")
    pos = [
        r.centroid
        for r in instances.values()
        if r.centroid is not None and r.category not in STRUCTURAL
    ]
    scale = max(1, min(8, 800 // max(fs.shape)))
    img = draw_map(
        fs,
        pos,
        highlight=None if highlight is None else instances[highlight].centroid,
        goal=None if highlight is None else home.goals(highlight),
        scale=scale,
    )
    return png_bytes(img)


def map_pixel(fs: FreeSpace, x: float, z: float, scale: int) -> tuple[int, int]:
    """(column, row) of a world point (x, z) on a map drawn at ``scale`` pixels per cell."""
    return (
        int((x - fs.origin_x) / fs.cell * scale),
        int((z - fs.origin_z) / fs.cell * scale),
    )


def draw_map(
    fs: FreeSpace,
    positions: list[Vec3],
    *,
    highlight: Vec3 | None,
    goal: Vec3 | None,
    scale: int,
) -> np.ndarray:
    """The map as (H, W, 3) uint8; image rows follow +z, columns +x."""
    xz = np.asarray([(p[0], p[2]) for p in positions], np.float64).reshape(-1, 2)
    base = fs.to_image(None, extra_points=xz, scale=scale)
    im = Image.fromarray(base)
    d = ImageDraw.Draw(im)
    # marks sized to stay visible when the page shows the map at ~500 px or on a phone
    r = max(10, 6 * scale)
    w = max(4, 2 * scale)
    if highlight is not None:
        cx, cy = map_pixel(fs, highlight[0], highlight[2], scale)
        d.ellipse((cx - r, cy - r, cx + r, cy + r), outline=HIGHLIGHT_COLOUR, width=w)
        d.ellipse((cx - w, cy - w, cx + w, cy + w), fill=HIGHLIGHT_COLOUR)
    if goal is not None:
        gx, gy = map_pixel(fs, goal[0], goal[2], scale)
        d.line((gx - r, gy - r, gx + r, gy + r), fill=GOAL_COLOUR, width=w)
        d.line((gx - r, gy + r, gx + r, gy - r), fill=GOAL_COLOUR, width=w)
    return np.asarray(im)
