"""Several floors: free space per floor, exploration and queries on a two-storey scene."""

import json

import numpy as np
import pytest
from observe_helpers import STOREY_FLOORS

from simview.observe.crops import CropConfig
from simview.observe.explore import ExploreConfig, explore
from simview.observe.freespace import (
    FreeSpace,
    compute_floors,
    compute_free_space,
    floor_of,
)
from simview.observe.queries import QueryConfig, make_queries
from simview.observe.table import read_observations, read_queries
from simview.scene.hm3d_io import load_scene, write_scene

SMALL = dict(width=160, height=120, crops=CropConfig(min_area=60, min_side=8))


@pytest.fixture(scope="module")
def floors(two_storey):
    return compute_floors(two_storey)


def test_both_levels_are_found_at_their_heights(floors):
    assert [f.floor for f in floors] == [0, 1]
    assert [f.floor_y for f in floors] == pytest.approx(STOREY_FLOORS, abs=1e-3)
    assert all(f.floors == 2 for f in floors)
    # one grid for all floors
    assert len({(f.origin_x, f.origin_z, f.shape) for f in floors}) == 1


def test_free_cells_of_each_floor(floors):
    ground, upper = floors
    # the upper floor covers only x < 0; the ground floor all of it
    xs = np.array([1.0, 2.5, -0.5, -2.5, -1.5, 1.5])
    zs = np.array([0.0, -1.5, -0.5, -1.5, -1.0, -1.0])
    assert ground.is_free(xs, zs).tolist() == [True, True, True, True, True, False]
    assert upper.is_free(xs, zs).tolist() == [False, False, True, True, False, False]
    # nothing of the upper floor lies over the ground floor's right half, nor in its bed
    x, _ = upper.cell_to_world(*np.nonzero(upper.grid))
    assert x.max() < 0.0
    assert not upper.is_free(-1.6, 1.0)
    assert ground.area_m2 > 2 * upper.area_m2 > 0


def test_main_floor_is_the_largest_and_one_floor_maps_carry_no_floor_keys(two_storey, room, floors):
    main = compute_free_space(two_storey)
    assert main.floor == 0 and main.floor_y == floors[0].floor_y
    assert np.array_equal(main.grid, floors[0].grid)
    (only,) = compute_floors(room)
    assert only.floor == 0 and "floors" not in only.meta
    assert "floor" not in only.to_json()
    assert floors[1].to_json()["floor"] == 1 and floors[0].to_json()["floor"] == 0


def test_save_and_load_every_floor(floors, tmp_path):
    for f in floors:
        f.save(tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["free_space.json", "free_space.npy", "free_space_1.json", "free_space_1.npy"]
    back = FreeSpace.load_floors(tmp_path)
    assert [b.floor for b in back] == [0, 1]
    for a, b in zip(floors, back, strict=True):
        assert np.array_equal(a.grid, b.grid) and a.floor_y == b.floor_y
    assert FreeSpace.load(tmp_path, floor=1).floor_y == floors[1].floor_y
    assert FreeSpace.load(tmp_path / "free_space_1.json").floor == 1
    assert FreeSpace.load(tmp_path).floor == 0


def test_an_instance_belongs_to_the_floor_below_it(two_storey, floors):
    by_cat = {}
    for ins in two_storey.instances.values():
        by_cat.setdefault(ins.category, []).append(ins)
    assert floor_of(floors, by_cat["bed"][0].bounds_min[1]).floor == 1
    assert floor_of(floors, by_cat["couch"][0].bounds_min[1]).floor == 0
    lows = sorted(floor_of(floors, c.bounds_min[1]).floor for c in by_cat["chair"])
    assert lows == [0, 1]
    assert floor_of(floors, -5.0).floor == 0  # below every floor: the lowest


def test_a_two_level_hm3d_layout_scene_keeps_both_floors(two_storey, floors, tmp_path):
    loaded = load_scene(write_scene(two_storey, tmp_path / "scene"))
    again = compute_floors(loaded)
    assert [f.floor_y for f in again] == pytest.approx([f.floor_y for f in floors], abs=1e-4)
    for a, b in zip(floors, again, strict=True):
        assert np.array_equal(a.grid, b.grid)


@pytest.fixture(scope="module")
def explored(two_storey, floors, tmp_path_factory):
    out = tmp_path_factory.mktemp("obs2")
    cfg = ExploreConfig(spacing=0.8, headings=4, workers=1, **SMALL)
    res = explore(two_storey, out, cfg)
    return out, res, cfg


def test_exploration_visits_both_floors(explored, floors):
    out, res, cfg = explored
    t = read_observations(out)
    y = t.array("pos_y")
    heights = sorted({round(float(v), 4) for v in y})
    want = [round(f.floor_y + cfg.camera_height, 4) for f in floors]
    assert heights == pytest.approx(want, abs=1e-3)
    summ = json.loads((out / "summary.json").read_text())
    per = summ["floors"]
    assert [p["floor"] for p in per] == [0, 1]
    assert all(p["points"] > 0 and p["frames"] == 4 * p["points"] for p in per)
    assert sum(p["points"] for p in per) == res.points
    # each floor's points stand in that floor's free space
    for f, h in zip(floors, want, strict=True):
        on = np.abs(y - h) < 1e-3
        assert f.is_free(t.array("pos_x")[on], t.array("pos_z")[on]).all()
    # the upper chair and the bed are seen from upstairs only
    cats = np.array(t.values("category"))
    ups = y > STOREY_FLOORS[1]
    assert "bed" in set(cats[ups]) and "bed" not in set(cats[~ups])
    assert "couch" in set(cats[~ups]) and "couch" not in set(cats[ups])
    for name in ("free_space.png", "free_space_1.png", "free_space_1.npy", "free_space_1.json"):
        assert (out / name).is_file()
    assert [f.floor for f in FreeSpace.load_floors(out)] == [0, 1]


def test_queries_keep_to_the_instances_floor(two_storey, explored, floors, tmp_path):
    obs, _, _ = explored
    qcfg = QueryConfig(
        per_instance=2, size=96, workers=1, crops=CropConfig(min_area=60, min_side=8)
    )
    summ = make_queries(two_storey, tmp_path / "q", qcfg, obs_dir=obs)
    t = read_queries(tmp_path / "q")
    assert [f["floor"] for f in summ["floors"]] == [0, 1]
    assert summ["floors"][1]["queries"] > 0 and summ["floors"][0]["queries"] > 0
    for iid, x, y, z in zip(
        t.array("instance_id").tolist(),
        t.array("pos_x"),
        t.array("pos_y"),
        t.array("pos_z"),
        strict=True,
    ):
        f = floors[floor_of(floors, two_storey.instances[iid].bounds_min[1]).floor]
        lo, hi = qcfg.height_range
        assert lo - 1e-4 <= y - f.floor_y <= hi + 1e-4
        assert f.is_free(x, z)
    assert (tmp_path / "q" / "free_space_1.png").is_file()


def test_a_one_floor_exploration_writes_no_floor_files(room, tmp_path):
    cfg = ExploreConfig(spacing=1.0, headings=2, workers=1, **SMALL)
    explore(room, tmp_path / "o", cfg)
    names = {p.name for p in (tmp_path / "o").iterdir()}
    assert not any(n.startswith("free_space_") for n in names)
    assert "floors" not in json.loads((tmp_path / "o" / "summary.json").read_text())
    assert "floor" not in json.loads((tmp_path / "o" / "free_space.json").read_text())
