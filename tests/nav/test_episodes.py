import json
import math

import pytest
from nav_helpers import write_home

from simview.errors import SimViewError
from simview.nav.astar import distance_field
from simview.nav.episodes import EpisodeConfig, load_episodes, make_episodes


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
