import json
import math
import shutil

import numpy as np
import pytest
from nav_helpers import fake_memory, write_home

from simview.cli.main import main
from simview.errors import SimViewError
from simview.memory.store import Memory
from simview.nav import navigate as nav
from simview.nav.astar import distance_field
from simview.nav.episodes import EpisodeConfig, load_episodes, make_episodes
from simview.nav.navigate import NavConfig, navigate_home, plan_to_instances, summary


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    t = tmp_path_factory.mktemp("nav")
    home = write_home(t)
    cfg = EpisodeConfig(per_instance=2, seed=0, min_distance=1.5, max_distance=5.0, image_size=128)
    make_episodes(home, t / "ep", cfg)
    mem = fake_memory(t, "tiny", [1, 2, 3, 4])
    return t, t / "ep", mem


def test_plan_falls_back_and_is_shortest():
    from simview.observe.freespace import FreeSpace

    grid = np.ones((10, 10), bool)
    grid[:8, 5] = False
    fs = FreeSpace(grid, 0.0, 0.0, 0.1, 0.0)
    regions = {7: np.zeros((0, 2), int), 8: np.array([[0, 9], [2, 9]])}
    p = plan_to_instances(fs, (0, 0), [7, 8], lambda i: regions[i], max_fallback=5)
    assert p.instance_id == 8 and p.rank == 1
    d = distance_field(grid, [(0, 0)])
    assert math.isclose(p.length_m, min(d[0, 9], d[2, 9]) * 0.1)
    assert p.cells[-1] == (2, 9)  # the nearer of the two region cells
    assert plan_to_instances(fs, (0, 0), [7], lambda i: regions[i], 5) is None


def _run(world, monkeypatch, answer):
    _, ep_dir, mem_dir = world
    es = load_episodes(ep_dir)
    ranked = [answer(e) for e in es.episodes]
    monkeypatch.setattr(nav, "_rankings", lambda m, c, cfg: (ranked, [0.01] * len(c), {}))
    return es, navigate_home(Memory.load(mem_dir), es, NavConfig())[0]


def test_correct_retrieval_succeeds_with_spl_one(world, monkeypatch):
    es, recs = _run(world, monkeypatch, lambda e: [e.goal_instance_id])
    for ep, r in zip(es.episodes, recs, strict=True):
        assert r["success"] and r["final_visible"] and r["final_distance"] <= 1.0
        # optimal planning to the true region: path = geodesic shortest, SPL = 1
        assert math.isclose(r["path_m"], ep.geodesic_distance, rel_tol=1e-9)
        assert math.isclose(r["spl"], 1.0)
    s = summary(recs)
    assert s["success"] == 1.0 and s["spl"] == pytest.approx(1.0) and s["retrieval_top1"] == 1.0


def test_wrong_retrieval_fails_with_spl_zero(world, monkeypatch):
    other = {2: 3, 3: 2}  # chair <-> tv, 4.4 m apart
    es, recs = _run(world, monkeypatch, lambda e: [other[e.goal_instance_id]])
    for r in recs:
        assert not r["success"] and r["spl"] == 0.0 and r["final_distance"] > 1.0
        assert r["navigated_instance_id"] == other[r["goal_instance_id"]]
    assert summary(recs)["success"] == 0.0


def test_unreachable_first_choice_falls_back(world, monkeypatch):
    # instance 99 has no triangles, so an empty goal region: the next ranked one is used
    es, recs = _run(world, monkeypatch, lambda e: [99, e.goal_instance_id])
    assert all(r["fallback_rank"] == 1 and r["success"] for r in recs)


def test_cli_goal_instance_missing_from_map(world, tmp_path, capsys):
    t, ep_dir, mem_dir = world
    bad = tmp_path / "ep"
    shutil.copytree(ep_dir, bad)
    doc = json.loads((bad / "episodes.json").read_text())
    doc["episodes"][0]["goal_instance_id"] = 77
    (bad / "episodes.json").write_text(json.dumps(doc))
    rc = main(["navigate", str(mem_dir), "--episodes", str(bad), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "missing from the map" in err[0]


def test_cli_verify_needs_crop_paths(world, tmp_path, capsys):
    _, ep_dir, _ = world
    mem = fake_memory(tmp_path, "tiny", [1, 2, 3, 4], crops=False)
    rc = main(["navigate", str(mem), "--episodes", str(ep_dir), "--out", str(tmp_path / "r"),
               "--verify"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "no crop paths" in err[-1]
    assert not (tmp_path / "r" / "results.json").exists()


def test_cli_start_not_free(world, tmp_path, capsys):
    _, ep_dir, mem_dir = world
    bad = tmp_path / "ep"
    shutil.copytree(ep_dir, bad)
    doc = json.loads((bad / "episodes.json").read_text())
    doc["episodes"][1]["start_position"] = [0.8, 0.0, 2.0]  # inside the tv
    (bad / "episodes.json").write_text(json.dumps(doc))
    rc = main(["navigate", str(mem_dir), "--episodes", str(bad), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not in the free space" in err[0]


def test_run_writes_results_and_figures(world, tmp_path, monkeypatch):
    from simview.nav.figures import navigation_section

    _, ep_dir, mem_dir = world
    es = load_episodes(ep_dir)
    ans = iter([[e.goal_instance_id] if k % 2 else [5 - e.goal_instance_id]
                for k, e in enumerate(es.episodes)])  # fmt: skip
    ranked = list(ans)
    monkeypatch.setattr(nav, "_rankings", lambda m, c, cfg: (ranked, [0.02] * len(c), {}))
    doc = nav.run_navigation([mem_dir], [ep_dir], tmp_path / "run")
    lines = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == len(es.episodes)
    assert doc["overall"]["success"] == pytest.approx(0.5)
    assert doc["homes"]["tiny"]["episodes"] == len(es.episodes)
    sec = navigation_section([tmp_path / "run"], tmp_path / "fig", n_success=1, n_failure=1)
    assert [r[2] for r in sec.rows] == ["tiny", "all"]
    assert len(sec.figures) == 2 and all(
        p.is_file() and p.stat().st_size > 1000 for p, _ in sec.figures
    )
    with pytest.raises(SimViewError, match="already holds"):
        nav.run_navigation([mem_dir], [ep_dir], tmp_path / "run")


def test_cli_episodes(tmp_path, capsys):
    home = write_home(tmp_path)
    out = tmp_path / "ep"
    args = ["episodes", str(home), "--out", str(out), "--per-instance", "1", "--image-size", "128"]
    assert main([*args, "--max-distance", "5"]) == 0
    assert "2 episodes for 2 of 2 goal instances" in capsys.readouterr().out
    assert main([*args, "--max-distance", "5"]) == 2  # not empty
    assert "not empty" in capsys.readouterr().err
    assert main([*args, "--min-distance", "4", "--max-distance", "3"]) == 2


def _relabelled(scene, shift):
    import dataclasses

    fi = np.where(scene.face_instance > 0, scene.face_instance + shift, 0).astype(np.int32)
    inst = {i + shift: dataclasses.replace(x, id=i + shift) for i, x in scene.instances.items()}
    return dataclasses.replace(scene, face_instance=fi, instances=inst)


def test_built_map_regions_come_from_the_built_map_and_success_from_the_truth(world, monkeypatch):
    from simview.nav.navigate import BuiltMap
    from simview.scene.hm3d_io import load_scene

    _, ep_dir, mem_dir = world
    es = load_episodes(ep_dir)
    built = _relabelled(load_scene(es.doc["scene_dir"]), 100)
    bm = BuiltMap(built, {i + 100: i for i in range(1, 5)})
    other = {2: 3, 3: 2}
    for answer, ok in ((lambda e: [e.goal_instance_id + 100], True),
                       (lambda e: [other[e.goal_instance_id] + 100], False)):  # fmt: skip
        ranked = [answer(e) for e in es.episodes]
        monkeypatch.setattr(nav, "_rankings", lambda m, c, cfg, r=ranked: (r, [0.01] * len(c), {}))
        recs = navigate_home(Memory.load(mem_dir), es, NavConfig(), built_map=bm)[0]
        assert all(r["success"] == ok and r["retrieved_correct"] == ok for r in recs)
        assert all(r["navigated_instance_id"] > 100 for r in recs)
