"""Tests of the frame-to-image helpers (simview/render/images.py)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from simview.render import Camera, Pose, Renderer
from simview.render.images import bad_pixel_share, depth_mm, instance_colors, save_png
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene


def _box_room() -> Scene:
    """A wide wall slab (one instance) with a 1 m box (another) in front of it."""
    b = MeshBuilder("room")
    m = b.add_material(Material(np.array([128, 128, 128], np.uint8)))
    b.add_box((0.0, 0.0, -3.0), (40.0, 40.0, 0.2), b.add_instance("wall"), m)
    b.add_box((0.0, 0.5, 0.0), (1.0, 1.0, 1.0), b.add_instance("table"), m)
    return b.build()


def test_depth_mm_rounds_saturates_and_zeroes_misses() -> None:
    d = np.array([[0.0015, 1.2344], [np.inf, 70.0]], np.float32)
    out = depth_mm(d)
    assert out.dtype == np.uint16
    np.testing.assert_array_equal(out, [[2, 1234], [0, 65535]])


def test_instance_colors_uses_the_semantic_colours() -> None:
    scene = _box_room()
    ids = sorted(scene.instances)
    inst = np.array([[0, ids[0]], [ids[1], 999]], np.int32)
    rgb = instance_colors(scene, inst)
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    for (r, c), iid in (((0, 1), ids[0]), ((1, 0), ids[1])):
        hexcol = scene.instances[iid].color
        assert bytes(rgb[r, c]).hex().upper() == hexcol.upper()
    assert not rgb[0, 0].any() and not rgb[1, 1].any()  # background and unknown ids black


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_save_png_round_trips_and_leaves_no_temp_file(tmp_path, dtype) -> None:
    if dtype == np.uint16:
        img = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    else:
        img = np.arange(36, dtype=np.uint8).reshape(3, 4, 3)
    path = tmp_path / "sub" / "x.png"
    save_png(path, img)
    with Image.open(path) as im:
        np.testing.assert_array_equal(np.asarray(im), img)
    assert [p.name for p in path.parent.iterdir()] == ["x.png"]


def test_bad_pixel_share_inside_and_outside_geometry() -> None:
    scene = _box_room()
    cam = Camera(32, 24, 79.0)
    free = Pose.from_yaw_pitch((0.0, 0.5, 3.0), 0.0, 0.0)
    frame = Renderer(scene).render(cam, free)
    assert bad_pixel_share(scene, cam, free, frame, 0.05) == 0.0
    inside = Pose.from_yaw_pitch((0.0, 0.5, 0.0), 0.0, 0.0)  # in the box: its back faces
    frame = Renderer(scene).render(cam, inside)
    assert bad_pixel_share(scene, cam, inside, frame, 0.05) == 1.0
    away = Pose.from_yaw_pitch((0.0, 0.5, 3.0), 180.0, 0.0)  # facing away: no hits
    frame = Renderer(scene).render(cam, away)
    assert bad_pixel_share(scene, cam, away, frame, 0.05) == 1.0
