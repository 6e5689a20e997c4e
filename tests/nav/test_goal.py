"""simview.nav.goal: visibility, goal regions, success and the navigation goal."""

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_helpers import CHAIR, WALL, box_dist, tiny_home

from simview.nav.goal import (
    GoalConfig,
    cell_centres,
    check_success,
    goal_region,
    instance_samples,
    instance_triangles,
    navigation_goal,
    sees_instance,
    surface_distance_xz,
    visible_from,
)
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_free_space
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
    with caplog.at_level(logging.WARNING, logger="simview.nav.goal"):
        assert navigation_goal(scene, free_space(), iid, max_distance=0.7) is None
    assert "not visible" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="simview.nav.goal"):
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


def _box_tris(box):
    b = MeshBuilder("b")
    m = b.add_material(Material(np.array([1, 2, 3], np.uint8)))
    b.add_box(*box, b.add_instance("chair"), m)
    s = b.build()
    return instance_triangles(s, 1)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.1, 2), st.floats(0.1, 2))
def test_surface_distance_of_a_box_is_the_rectangle_distance(x, z, sx, sz):
    box = ((0.3, 0.5, -0.2), (sx, 1.0, sz))
    d = surface_distance_xz([[x, z]], _box_tris(box))[0]
    assert math.isclose(d, box_dist(x, z, box), abs_tol=1e-6)


def test_surface_distance_of_a_slanted_triangle_matches_dense_sampling():
    rng = np.random.default_rng(0)
    tri = np.array([[[0, 0, 0], [2, 1, 0.5], [0.5, 2, 2]]], float)
    pts = rng.uniform(-2, 4, (50, 2))
    uv = rng.random((20000, 2))
    uv = np.where(uv.sum(1, keepdims=True) > 1, 1 - uv, uv)
    a, b, c = tri[0][:, [0, 2]]
    samp = a + uv[:, :1] * (b - a) + uv[:, 1:] * (c - a)
    ref = np.sqrt(((pts[:, None] - samp[None]) ** 2).sum(-1)).min(1)
    got = surface_distance_xz(pts, tri)
    assert np.all(got <= ref + 1e-9) and np.all(ref - got < 0.03)


@pytest.fixture(scope="module")
def home(tmp_path_factory):
    scene = tiny_home()
    fs = compute_free_space(scene, FreeSpaceConfig())
    return scene, fs, Renderer(scene, shading=False)


def test_goal_region_is_near_visible_and_free(home):
    scene, fs, r = home
    g = GoalConfig()
    reg = goal_region(scene, fs, 2, r, g)
    assert len(reg) > 50
    x, z = fs.cell_to_world(reg[:, 0], reg[:, 1])
    assert fs.grid[reg[:, 0], reg[:, 1]].all()
    assert all(box_dist(a, b, CHAIR) <= 1.0 + 1e-9 for a, b in zip(x, z, strict=True))
    # the wall hides the chair from cells just behind it (x < 4.25, z near 2)
    assert not np.any((x < WALL[0][0] - 0.05) & (np.abs(z - 2.0) < 0.3))
    # every free cell within 1 m in front of the chair (x > 5.45) sees it
    rr, cc = np.nonzero(fs.grid)
    fx, fz = fs.cell_to_world(rr, cc)
    front = np.array([box_dist(a, b, CHAIR) <= 1.0 for a, b in zip(fx, fz, strict=True)]) & (
        fx > 5.5
    )
    got = {(int(a), int(b)) for a, b in reg}
    assert {(int(a), int(b)) for a, b in zip(rr[front], cc[front], strict=True)} <= got


def test_check_success(home):
    scene, fs, r = home
    g = GoalConfig()
    ok, d, vis = check_success(scene, r, 2, (5.9, 2.0), fs.floor_y, g)
    assert ok and vis and math.isclose(d, 0.45, abs_tol=1e-6)
    ok, d, _ = check_success(scene, r, 2, (5.9, 3.6), fs.floor_y, g)
    assert not ok and d > 1.0
    ok, d, vis = check_success(scene, r, 2, (4.1, 2.0), fs.floor_y, g)  # behind the wall
    assert not ok and d < 1.0 and not vis


def test_sees_instance_counts_rays_that_hit_the_instance_first():
    scene, iid = scene_with(wall=True)
    ren = Renderer(scene, shading=False)
    pts = instance_samples(scene, iid, 1000)
    front = np.array([1.5, 1.31, 0.0])  # in front of the box, nothing between
    behind = np.array([-1.5, 1.31, 0.0])  # behind the 3 m wall
    n = visible_rays(scene, ren, front, iid)
    assert 0 < n <= len(pts) and visible_rays(scene, ren, behind, iid) == 0
    eyes = np.stack([front, behind])
    assert sees_instance(scene, ren, iid, eyes, pts, n).tolist() == [True, False]
    assert sees_instance(scene, ren, iid, eyes, pts, n + 1).tolist() == [False, False]


def test_visible_from_is_sees_instance_over_floor_points():
    scene, iid = scene_with(wall=True)
    ren = Renderer(scene, shading=False)
    g = GoalConfig(camera_height=1.31, n_samples=64, min_visible=0.1)
    xz = np.array([[1.5, 0.0], [-1.5, 0.0], [0.0, 2.0], [2.5, -1.0]])
    got = visible_from(scene, ren, iid, xz, 0.0, g, batch=3)
    pts = instance_samples(scene, iid, g.n_samples)
    need = max(1, math.ceil(g.min_visible * len(pts)))
    eyes = np.stack([xz[:, 0], np.full(len(xz), 1.31), xz[:, 1]], axis=1)
    assert got.tolist() == sees_instance(scene, ren, iid, eyes, pts, need).tolist()
    assert got[0] and not got[1]
