"""Synthetic rooms for the mapping tests: boxes on a floor, recorded as posed RGB-D frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simview.observe.explore import ExploreConfig
from simview.observe.record import record_frames
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene

SIDES = ("+x", "-x", "+y", "-y", "+z", "-z")
ROOM = (4.0, 2.6, 4.0)  # x, y, z extent in metres; floor at y = 0, centred on x = z = 0


def room(
    boxes: list[
        tuple[tuple[float, float, float], tuple[float, float, float], tuple[int, int, int]]
    ],
) -> Scene:
    """A room with floor, four walls and ceiling, and coloured boxes ((centre, size, rgb))."""
    b = MeshBuilder("room")
    grey = b.add_material(Material(np.array([200, 200, 195], np.uint8), name="wall"))
    wood = b.add_material(Material(np.array([120, 90, 60], np.uint8), name="floor"))
    white = b.add_material(Material(np.array([240, 240, 240], np.uint8), name="ceiling"))
    c = (0.0, ROOM[1] / 2, 0.0)
    for side, cat, mat in (
        ("-y", "floor", wood), ("+y", "ceiling", white), ("+x", "wall", grey),
        ("-x", "wall", grey), ("+z", "wall", grey), ("-z", "wall", grey),
    ):  # fmt: skip
        iid = b.add_instance(cat)
        b.add_box(c, ROOM, iid, mat, skip=tuple(s for s in SIDES if s != side))
    for centre, size, rgb in boxes:
        m = b.add_material(Material(np.array(rgb, np.uint8), name="box"))
        b.add_box(centre, size, b.add_instance("chair"), m, skip=("-y",))
    return b.build()


def record(scene: Scene, out: Path, spacing: float = 1.0, headings: int = 8) -> Path:
    """Posed RGB-D frames of ``scene`` (explore's points, headings and two pitches)."""
    cfg = ExploreConfig(
        spacing=spacing, headings=headings, pitches=(-35.0, 10.0), width=160, height=120,
        hfov=90.0, lighting="directional", photo_variation=False, workers=1,
    )  # fmt: skip
    record_frames(scene, out, cfg)
    return out
