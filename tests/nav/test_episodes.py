import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_helpers import CHAIR, WALL, box_dist, tiny_home, write_home

from simview.errors import SimViewError
from simview.nav.astar import distance_field
from simview.nav.episodes import (
    EpisodeConfig,
    GoalConfig,
    check_success,
    goal_region,
    instance_triangles,
    load_episodes,
    make_episodes,
    surface_distance_xz,
)


def _box_tris(box):
    from simview.scene.builder import MeshBuilder
    from simview.scene.types import Material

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
    from simview.observe.freespace import FreeSpaceConfig, compute_free_space
    from simview.render import Renderer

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


@pytest.fixture(scope="module")
def episodes_dir(tmp_path_factory):
    t = tmp_path_factory.mktemp("ep")
    home_dir = write_home(t)
    cfg = EpisodeConfig(per_instance=3, seed=1, min_distance=1.5, max_distance=4.0, image_size=128)
    make_episodes(home_dir, t / "ep", cfg)
    return home_dir, t / "ep", cfg


def test_episodes_respect_their_distances(episodes_dir):
    _, ep_dir, cfg = episodes_dir
    es = load_episodes(ep_dir)
    assert len(es.episodes) == 6  # chair and tv, 3 each
    fs = es.free_space
    for ep in es.episodes:
        assert cfg.min_distance <= ep.geodesic_distance <= cfg.max_distance
        x, _, z = ep.start_position
        r, c = fs.world_to_cell(x, z)
        reg = es.regions[ep.goal_instance_id]
        d = distance_field(fs.grid, [tuple(map(int, p)) for p in reg])[int(r), int(c)]
        assert math.isclose(d * fs.cell, ep.geodesic_distance, rel_tol=1e-9)
        assert 0 <= ep.start_yaw_deg < 360
        assert ep.goal_category in ("chair", "tv")
        from PIL import Image

        assert Image.open(ep.goal_image).size == (128, 128)


def test_same_seed_same_episodes(episodes_dir, tmp_path):
    home_dir, ep_dir, cfg = episodes_dir
    make_episodes(home_dir, tmp_path / "again", cfg)
    a = json.loads((ep_dir / "episodes.json").read_text())["episodes"]
    b = json.loads((tmp_path / "again" / "episodes.json").read_text())["episodes"]
    assert a == b


def test_start_not_in_free_space_is_one_clear_error(episodes_dir, tmp_path):
    import shutil

    _, ep_dir, _ = episodes_dir
    bad = tmp_path / "bad"
    shutil.copytree(ep_dir, bad)
    doc = json.loads((bad / "episodes.json").read_text())
    doc["episodes"][0]["start_position"] = [5.2, 0.0, 2.0]  # inside the chair
    (bad / "episodes.json").write_text(json.dumps(doc))
    with pytest.raises(SimViewError, match="not in the free space"):
        load_episodes(bad)


def test_bad_home_is_an_error(tmp_path):
    with pytest.raises(SimViewError, match="neither"):
        make_episodes(tmp_path, tmp_path / "out")
