"""Two-storey procedural homes: a second storey on a floor slab over the first."""

from __future__ import annotations

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.observe.freespace import compute_floors, floor_of
from simview.scene.generate import SLAB, HomeConfig, generate_home
from simview.scene.hm3d_io import load_scene, write_scene
from simview.scene.types import GOAL_CATEGORIES

SMALL = dict(min_rooms=3, max_rooms=3, min_area=40.0, max_area=60.0, texture_size=64)


@pytest.fixture(scope="module")
def home():
    return generate_home(5, HomeConfig(storeys=2, **SMALL))


def test_storeys_are_validated():
    with pytest.raises(SimViewError, match="storeys"):
        HomeConfig(storeys=3)


def test_two_storeys_have_unique_instances_and_rooms_on_both(home):
    ids = sorted(home.instances)
    assert len(ids) == len(set(ids)) and set(np.unique(home.face_instance)) <= set(ids)
    assert len({ins.color for ins in home.instances.values()}) == len(ids)
    up_y = 2.6 + SLAB
    assert home.meta["storeys"] == 2
    assert [f["floor_y"] for f in home.meta["floors"]] == pytest.approx([0.0, up_y])
    rooms = home.meta["rooms"]
    assert {r["storey"] for r in rooms} == {0, 1}
    assert [r["index"] for r in rooms] == list(range(len(rooms)))
    assert all(r["floor_y"] == (up_y if r["storey"] else 0.0) for r in rooms)
    regions = {r["storey"]: set() for r in rooms}
    for ins in home.instances.values():
        if ins.category == "floor":
            storey = 1 if ins.bounds_max[1] > 1.0 else 0
            regions[storey].add(ins.region)
            assert ins.bounds_max[1] == pytest.approx(up_y if storey else 0.0, abs=1e-5)
    assert regions == {s: {r["index"] for r in rooms if r["storey"] == s} for s in (0, 1)}
    # the upper storey has the footprint of the one below and its own ceiling on top
    _, hi = home.bounds
    w0 = max(r["rect"][2] for r in rooms if r["storey"] == 0)
    w1 = max(r["rect"][2] for r in rooms if r["storey"] == 1)
    assert w0 == w1 and hi[1] == pytest.approx(up_y + 2.6 + 0.05, abs=1e-4)


def test_both_floors_are_found_and_hold_goal_objects(home):
    floors = compute_floors(home)
    assert [f.floor_y for f in floors] == pytest.approx([0.0, 2.6 + SLAB], abs=1e-3)
    assert all(f.area_m2 > 15 for f in floors)
    on = {0: set(), 1: set()}
    for ins in home.instances.values():
        if ins.category in GOAL_CATEGORIES:
            on[floor_of(floors, ins.bounds_min[1]).floor].add(ins.category)
    assert on[0] == on[1] == set(GOAL_CATEGORIES)


def test_same_seed_same_two_storey_home_and_it_round_trips(home, tmp_path):
    again = generate_home(5, HomeConfig(storeys=2, **SMALL))
    for a in ("vertices", "faces", "face_instance", "face_material", "uvs"):
        assert np.array_equal(getattr(home, a), getattr(again, a))
    assert home.instances == again.instances
    back = load_scene(write_scene(home, tmp_path / "h"))
    assert sorted(back.instances) == sorted(home.instances)
    one = generate_home(5, HomeConfig(**SMALL))
    n0 = len(one.faces)
    assert np.array_equal(home.faces[:n0], one.faces)  # the ground floor is the one-storey home


def test_cli_generate_two_storeys_and_info_lists_floors(tmp_path, capsys):
    from simview.cli.main import main

    assert main(["scene", "generate", "--seed", "2", "--storeys", "2", "--out", str(tmp_path)]) == 0
    assert main(["scene", "info", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "floors     2" in out and "floor 1  y 2.70 m" in out
    assert main(["scene", "info", str(tmp_path), "--no-floors"]) == 0
    assert "floors" not in capsys.readouterr().out
