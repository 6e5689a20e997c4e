import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from observe_helpers import make_room

from simview.errors import SimViewError
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_free_space
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material


@pytest.fixture(scope="module")
def fs(room):
    return compute_free_space(room)


def test_floor_level_and_room_interior(fs):
    assert abs(fs.floor_y) < 1e-3  # floor box top at y = 0 (the ceiling's top is not the floor)
    pts = fs.free_cells_world()
    r = 0.18
    # walls' inner faces at |x| = 3, |z| = 2: every free cell centre keeps the robot radius
    assert np.abs(pts[:, 0]).max() <= 3.0 - r + 1e-9
    assert np.abs(pts[:, 1]).max() <= 2.0 - r + 1e-9
    # and the free region reaches the walls to within two cells (the rule is conservative)
    assert np.abs(pts[:, 0]).max() >= 3.0 - r - 2 * fs.cell - 1e-9
    assert np.abs(pts[:, 1]).max() >= 2.0 - r - 2 * fs.cell - 1e-9


def test_obstacles_dilated_by_the_robot_radius(fs, room):
    pts = fs.free_cells_world()
    # chair box: x in [1.25, 1.75], z in [-1.25, -0.75]; no free centre within 0.18 m of it
    dx = np.maximum(np.maximum(1.25 - pts[:, 0], pts[:, 0] - 1.75), 0)
    dz = np.maximum(np.maximum(-1.25 - pts[:, 1], pts[:, 1] + 0.75), 0)
    assert np.hypot(dx, dz).min() > 0.18
    # plant cylinder radius 0.25 at (2.2, 1.3)
    assert np.hypot(pts[:, 0] - 2.2, pts[:, 1] - 1.3).min() > 0.25 + 0.18 - 0.01
    # a point 0.3 m from the chair is free
    assert fs.is_free(1.5, -0.75 + 0.30)
    assert not fs.is_free(1.5, -1.0)


def test_low_and_high_geometry_do_not_block():
    b = MeshBuilder("r")
    m = b.add_material(Material(np.array([100, 100, 100], np.uint8)))
    fl = b.add_instance("floor")
    b.add_box((0, -0.05, 0), (4, 0.1, 4), fl, m)
    rug = b.add_instance("rug")
    b.add_box((0, 0.015, 0), (1, 0.03, 1), rug, m)  # 3 cm: below the step
    lamp = b.add_instance("lamp")
    b.add_box((1.0, 1.8, 1.0), (0.3, 0.2, 0.3), lamp, m)  # above the robot's height
    table = b.add_instance("table")
    b.add_box((-1.0, 0.75, -1.0), (0.6, 0.04, 0.6), table, m)  # table top in the band
    fs = compute_free_space(b.build())
    assert fs.is_free(0.0, 0.0) and fs.is_free(1.0, 1.0)
    assert not fs.is_free(-1.0, -1.0)


def test_largest_region_is_kept():
    b = MeshBuilder("two")
    m = b.add_material(Material(np.array([100, 100, 100], np.uint8)))
    fl = b.add_instance("floor")
    b.add_box((0, -0.05, 0), (5, 0.1, 2), fl, m)
    w = b.add_instance("wall")
    b.add_box((1.0, 1.0, 0), (0.1, 2.0, 2), w, m)  # splits x in [-2.5, 1] and [1, 2.5]
    fs = compute_free_space(b.build())
    assert fs.meta["regions"] == 2
    assert fs.is_free(-1.0, 0.0) and not fs.is_free(2.0, 0.0)


def test_no_free_space_is_one_clear_error():
    b = MeshBuilder("box")
    m = b.add_material(Material(np.array([100, 100, 100], np.uint8)))
    i = b.add_instance("chair")
    b.add_box((0, 0.5, 0), (0.3, 1.0, 0.3), i, m)  # a lone box: its top has no robot room? it does,
    # but the robot (radius 0.18) does not fit on a 0.3 m top.
    with pytest.raises(SimViewError, match="no free space"):
        compute_free_space(b.build())
    with pytest.raises(SimViewError):
        FreeSpaceConfig(cell=0)


@given(st.floats(-2.9, 2.9), st.floats(-1.9, 1.9))
@settings(max_examples=100, deadline=None)
def test_cell_round_trip_and_nearest_free(fs, x, z):
    r, c = fs.world_to_cell(x, z)
    cx, cz = fs.cell_to_world(r, c)
    assert abs(cx - x) <= fs.cell / 2 + 1e-9 and abs(cz - z) <= fs.cell / 2 + 1e-9
    nx, nz = fs.nearest_free(x, z)
    assert fs.is_free(nx, nz)
    # brute force over all free cells, distances measured between cell centres
    pts = fs.free_cells_world()
    best = np.hypot(pts[:, 0] - cx, pts[:, 1] - cz).min()
    assert np.hypot(nx - cx, nz - cz) <= best + 1e-9


def test_save_load_round_trip(fs, tmp_path):
    fs.save(tmp_path)
    back = FreeSpace.load(tmp_path)
    assert np.array_equal(back.grid, fs.grid)
    assert (back.origin_x, back.origin_z, back.cell, back.floor_y) == (
        fs.origin_x,
        fs.origin_z,
        fs.cell,
        fs.floor_y,
    )
    with pytest.raises(SimViewError):
        FreeSpace.load(tmp_path / "nope")


def test_room_without_ceiling_has_the_same_floor():
    fs = compute_free_space(make_room(ceiling=False))
    assert abs(fs.floor_y) < 1e-3 and fs.is_free(0.0, 0.0)
