import logging

import numpy as np
import pytest

from simview.memory.goal import cell_centres, instance_samples, navigation_goal
from simview.observe.freespace import FreeSpace
from simview.render import Renderer
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material

CELL = 0.1


def scene_with(wall: bool):
    """A 0.4 m box (id 2) at the origin; optionally a 3 m wall at x = -0.5 (id 3)."""
    b = MeshBuilder("goal-test")
    m = b.add_material(Material(np.array([120, 120, 120], np.uint8)))
    floor = b.add_instance("floor")
    b.add_box((0, -0.05, 0), (8, 0.1, 8), floor, m)
    obj = b.add_instance("chair")
    b.add_box((0, 0.25, 0), (0.4, 0.4, 0.4), obj, m)
    if wall:
        w = b.add_instance("wall")
        b.add_box((-0.5, 1.5, 0), (0.1, 3.0, 8), w, m)
    return b.build(), obj


def free_space():
    """Free where x < -0.8 or x > 1.0 (cells of 0.1 m over [-4, 4]²)."""
    fs0 = FreeSpace(np.zeros((80, 80), bool), -4.0, -4.0, CELL, 0.0)
    xs, _ = cell_centres(fs0)
    grid = np.zeros((80, 80), bool)
    grid[:, (xs < -0.8) | (xs > 1.0)] = True
    return FreeSpace(grid, -4.0, -4.0, CELL, 0.0)


def visible_rays(scene, ren, eye, iid):
    pts = instance_samples(scene, iid, 1000)
    d = pts - eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = ren.cast(np.repeat(eye[None], len(d), 0), d)
    return int((scene.face_instance[hits.face[hits.face >= 0]] == iid).sum())


def footprint_distance(scene, iid, x, z):
    ins = scene.instances[iid]
    dx = max(ins.bounds_min[0] - x, 0.0, x - ins.bounds_max[0])
    dz = max(ins.bounds_min[2] - z, 0.0, z - ins.bounds_max[2])
    return float(np.hypot(dx, dz))


def test_cell_centres_match_free_space():
    fs = free_space()
    xs, zs = cell_centres(fs)
    r, c = fs.world_to_cell(xs[[0, 5, 79]], zs[[3, 40, 79]])
    assert r.tolist() == [3, 40, 79] and c.tolist() == [0, 5, 79]


@pytest.mark.parametrize("wall", [False, True])
def test_goal_is_nearest_visible_free_cell(wall):
    scene, iid = scene_with(wall)
    fs = free_space()
    ren = Renderer(scene, shading=False)
    goal = navigation_goal(scene, fs, iid, ren, camera_height=1.31)
    assert goal is not None
    x, y, z = goal
    assert y == fs.floor_y and fs.is_free(x, z)
    eye = np.array([x, 1.31, z])
    assert visible_rays(scene, ren, eye, iid) > 0
    d_goal = footprint_distance(scene, iid, x, z)
    # the nearest free column is behind the wall when there is one, else it is the goal's
    if wall:
        assert x > 1.0 and d_goal == pytest.approx(0.85, abs=1e-6)
    else:
        assert x < -0.8 and d_goal == pytest.approx(0.65, abs=1e-6)
    # brute force: no strictly closer free cell sees any of the instance's triangles
    xs, zs = cell_centres(fs)
    for r, c in zip(*np.nonzero(fs.grid), strict=True):
        if footprint_distance(scene, iid, xs[c], zs[r]) < d_goal - 1e-9:
            assert visible_rays(scene, ren, np.array([xs[c], 1.31, zs[r]]), iid) == 0


def test_no_goal_within_range_warns(caplog):
    scene, iid = scene_with(wall=True)
    with caplog.at_level(logging.WARNING, logger="simview.memory.goal"):
        assert navigation_goal(scene, free_space(), iid, max_distance=0.7) is None
    assert "not visible" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="simview.memory.goal"):
        assert navigation_goal(scene, free_space(), iid, max_distance=0.5) is None
    assert "no free cell" in caplog.text
    assert navigation_goal(scene, free_space(), 99) is None


def test_instance_samples_are_on_the_instance():
    scene, iid = scene_with(wall=False)
    pts = instance_samples(scene, iid, 5, seed=1)
    assert pts.shape == (5, 3)
    ins = scene.instances[iid]
    assert np.all(pts >= np.asarray(ins.bounds_min) - 1e-6)
    assert np.all(pts <= np.asarray(ins.bounds_max) + 1e-6)
    np.testing.assert_array_equal(pts, instance_samples(scene, iid, 5, seed=1))
    assert len(instance_samples(scene, iid, 1000)) == 12  # a box: all 12 triangles
