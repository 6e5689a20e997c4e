"""Episodes, goals and navigation keep to the goal instance's floor in a two-storey home."""

import json

import numpy as np
import pytest
from nav_helpers import STOREYS, fake_memory, two_storey_home, write_home

from simview.memory.store import Memory
from simview.nav import navigate as nav
from simview.nav.episodes import EpisodeConfig, load_episodes, make_episodes
from simview.nav.goal import GoalContext, navigation_goal
from simview.nav.navigate import NavConfig, navigate_home
from simview.observe.freespace import compute_floors, instance_floor
from simview.render.raycast import Renderer
from simview.scene.hm3d_io import write_scene

FLOOR_OF = {2: 0, 4: 1, 5: 1}  # goal instance → its floor


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    t = tmp_path_factory.mktemp("nav2")
    home = write_scene(two_storey_home(), t / "home")
    cfg = EpisodeConfig(per_instance=2, seed=0, min_distance=1.0, max_distance=6.0, image_size=96)
    make_episodes(home, t / "ep", cfg)
    return t, load_episodes(t / "ep"), fake_memory(t, "two-storey", [1, 2, 3, 4, 5])


def test_episodes_start_on_the_goal_instances_floor(world):
    t, es, _ = world
    assert [f.floor_y for f in es.floors] == pytest.approx(STOREYS, abs=1e-3)
    assert {e.goal_instance_id for e in es.episodes} == set(FLOOR_OF)
    for e in es.episodes:
        fs = es.floor_map(e)
        assert e.floor == FLOOR_OF[e.goal_instance_id] == fs.floor
        x, y, z = e.start_position
        assert y == pytest.approx(fs.floor_y) and fs.is_free(x, z)
        reg = es.regions[e.goal_instance_id]
        assert len(reg) and fs.grid[reg[:, 0], reg[:, 1]].all()
    doc = json.loads((t / "ep" / "episodes.json").read_text())
    assert [f["floor"] for f in doc["floors"]] == [0, 1]
    for name in ("free_space_1.npy", "free_space_1.json", "free_space_1.png"):
        assert (t / "ep" / name).is_file()


def test_navigation_goal_and_goal_context_pick_the_instances_floor(world):
    scene = two_storey_home()
    floors = compute_floors(scene)
    assert [instance_floor(scene, floors, i).floor for i in (2, 4, 5)] == [0, 1, 1]
    r = Renderer(scene, shading=False)
    for iid, k in FLOOR_OF.items():
        g = navigation_goal(scene, floors, iid, r)
        assert g is not None and g[1] == pytest.approx(STOREYS[k], abs=1e-3)
        assert floors[k].is_free(g[0], g[2])
    ctx = GoalContext(scene, floors[0], r, tuple(floors))
    assert ctx.goal(4)[1] == pytest.approx(STOREYS[1], abs=1e-3)


def _run(world, monkeypatch, answer):
    _, es, mem = world
    ranked = [answer(e) for e in es.episodes]
    monkeypatch.setattr(nav, "_rankings", lambda m, c, cfg: (ranked, [0.01] * len(c), {}))
    return navigate_home(Memory.load(mem), es, NavConfig())[0]


def test_correct_retrieval_succeeds_on_each_floor(world, monkeypatch, tmp_path):
    from simview.nav.figures import episode_map

    recs = _run(world, monkeypatch, lambda e: [e.goal_instance_id])
    assert all(r["success"] for r in recs)
    for r in recs:
        assert r["floor"] == FLOOR_OF[r["goal_instance_id"]]
        assert r["final_position"][1] == pytest.approx(STOREYS[r["floor"]], abs=1e-3)
    up = next(r for r in recs if r["floor"] == 1)
    assert episode_map(up, world[0] / "ep", tmp_path / "up.png").stat().st_size > 0
    s = nav.summary(recs)
    assert set(s["floors"]) == {"0", "1"} and s["floors"]["1"]["success"] == 1.0


def test_an_instance_on_another_floor_is_unreachable(world, monkeypatch):
    # the ground-floor chair for the upstairs goals and vice versa; then the true goal
    other = {2: 5, 4: 2, 5: 2}
    recs = _run(world, monkeypatch, lambda e: [other[e.goal_instance_id]])
    assert not any(r["success"] for r in recs)
    assert all(r["navigated_instance_id"] == -1 and r["path_m"] == 0 for r in recs)
    recs = _run(world, monkeypatch, lambda e: [other[e.goal_instance_id], e.goal_instance_id])
    assert all(r["success"] and r["fallback_rank"] == 1 for r in recs)


def test_one_floor_episodes_carry_no_floor_keys(tmp_path):
    cfg = EpisodeConfig(per_instance=1, seed=0, min_distance=1.5, max_distance=5.0, image_size=96)
    doc = make_episodes(write_home(tmp_path), tmp_path / "ep", cfg)
    assert "floors" not in doc and all("floor" not in e for e in doc["episodes"])
    assert not list((tmp_path / "ep").glob("free_space_*"))
    assert np.all([e.floor == 0 for e in load_episodes(tmp_path / "ep").episodes])
