"""Identical sets of a home (eval.twins) and pool ranking with context features (eval.scoring)."""

from __future__ import annotations

import numpy as np
import pytest
from scene_parts import add_floor_and_walls

from simview.eval.twins import identical_sets, instance_models
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material


def _home():
    b = MeshBuilder("twins")
    wood = b.add_material(Material(np.array([120, 80, 40], np.uint8), name="sh3d:chair4|wood"))
    seat = b.add_material(Material(np.array([200, 40, 40], np.uint8), name="sh3d:chair4|seat"))
    oak = b.add_material(Material(np.array([90, 60, 30], np.uint8), name="sh3d:chair7|oak"))
    grey = b.add_material(Material(np.array([128, 128, 128], np.uint8), name="grey"))
    floor = b.add_instance("floor", region=0)
    b.add_box((0, -0.05, 0), (8, 0.1, 8), floor, grey)
    ids = []
    for x in (-2.0, -1.0, 0.0):  # three chairs of one model (two materials each)
        c = b.add_instance("chair", region=0)
        b.add_box((x, 0.45, 0), (0.5, 0.9, 0.5), c, wood)
        b.add_box((x, 0.95, 0), (0.5, 0.1, 0.5), c, seat)
        ids.append(c)
    other = b.add_instance("chair", region=0)  # another model
    b.add_box((1.0, 0.45, 0), (0.5, 0.9, 0.5), other, oak)
    table = b.add_instance("table", region=0)  # procedural: never a twin
    b.add_box((2.0, 0.4, 0), (1.0, 0.8, 1.0), table, grey)
    return b.build(), ids, other, table


def test_identical_sets_group_one_model() -> None:
    scene, ids, other, table = _home()
    models = instance_models(scene)
    assert models[ids[0]] == frozenset({"chair4"}) and models[other] == frozenset({"chair7"})
    assert models[table] == frozenset()
    sets = identical_sets(scene)
    assert set(sets) == set(ids)
    assert len({sets[i] for i in ids}) == 1


def test_rank_pool_with_context_uses_both() -> None:
    import sys
    from dataclasses import replace
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "memory"))
    from memory_helpers import make_memory, unit_rows

    from simview.eval.scoring import rank_pool
    from simview.memory.store import Memory

    rng = np.random.default_rng(0)
    # two twins: equal object features, different contexts; views far apart on the floor
    obj = np.repeat(unit_rows(rng, 1, 8), 6, axis=0)
    inst = np.array([3, 3, 3, 6, 6, 6])  # one category (make_memory: cat{id % 3})
    ctx = unit_rows(rng, 2, 8)[inst // 3 - 1] + 0.1 * rng.standard_normal((6, 8))
    ctx = (ctx / np.linalg.norm(ctx, axis=1, keepdims=True)).astype(np.float32)
    m = make_memory(obj, inst)
    mem = Memory(
        replace(m.header, context_factor=2.0), m.vectors, m.obs_id, m.instance_id, m.crop,
        m.source, m.source_obs_id, m.instances, context=ctx,
    )  # fmt: skip
    import simview.memory.context as mctx

    xz = np.c_[np.arange(6) * 3.0, np.zeros(6)]
    orig = mctx._camera_xz
    mctx._camera_xz = lambda memory: xz  # the memory has no observation tables on disk
    try:
        plain = rank_pool(mem, obj[[0, 3]], 2)
        both = rank_pool(mem, obj[[0, 3]], 2, ctx[[0, 3]])
    finally:
        mctx._camera_xz = orig
    assert plain.ids[:, 0].tolist() == [3, 3]  # a tie: the smaller id
    assert both.ids[:, 0].tolist() == [3, 6]
    assert both.crops[1, 0] == mem.crop[3]


def _twin_room():
    """A walled room with two chairs of one library model (a set), a couch, a plant, a tv."""
    b = MeshBuilder("twinroom")
    grey = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    wood = b.add_material(Material(np.array([150, 90, 40], np.uint8), name="sh3d:chair4|wood"))
    blue = b.add_material(Material(np.array([40, 60, 200], np.uint8), name="sh3d:sofa2|cloth"))
    green = b.add_material(Material(np.array([40, 160, 60], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    floor, wall = b.add_instance("floor", 0), b.add_instance("wall", 0)
    add_floor_and_walls(b, floor, wall, grey)
    b.add_box((1.5, 0.45, -1.0), (0.5, 0.9, 0.5), b.add_instance("chair", 0), wood)
    b.add_box((-1.5, 0.45, -1.0), (0.5, 0.9, 0.5), b.add_instance("chair", 0), wood)
    b.add_box((-1.8, 0.4, 1.2), (1.8, 0.8, 0.8), b.add_instance("couch", 0), blue)
    b.add_cylinder((2.2, 0.5, 1.3), 0.25, 1.0, b.add_instance("plant", 0), green)
    b.add_box((-0.5, 1.3, -1.95), (1.0, 0.6, 0.08), b.add_instance("tv", 0), red)
    return b.build()


@pytest.mark.slow
def test_an_evaluation_with_context_scores_the_twins_object_only_and_with_context(tmp_path):
    from simview.eval.config import EvalConfig
    from simview.eval.report import fmt_mean_std
    from simview.eval.run import evaluate
    from simview.eval.stages import identical_sets as stages_identical_sets
    from simview.scene.hm3d_io import write_scene

    scene = _twin_room()
    twins = identical_sets(scene)
    assert len(twins) == 2  # the two chairs (the couch has no twin)
    scene_dir = write_scene(scene, tmp_path / "homes" / "twinroom")
    cfg = EvalConfig().replace(
        encoders=("effnet-lite0",),
        trials=2,
        queries={"per_trial": 2, "pool": 3},
        explore={"spacing": 1.2, "headings": 4, "size": (160, 120), "context": 2.0},
        finetune={"preset": None},
        ari={"presets": (), "pretrained": False},
        figure_queries=1,
    )
    res = evaluate([scene_dir], tmp_path / "out", cfg).results
    m = res["methods"][0]
    same = m["identical_sets"]
    assert same["goals"] == {"twinroom": 2}
    # the memory holds context features: object only and object + context are both scored
    assert list(same["average"]) == ["twins", "others", "twins_object", "others_object"]
    tw = same["per_home"]["twinroom"]["twins"]
    assert tw["n_queries"] == 4 and len(tw["map"]["values"]) == 2  # 2 twins x K = 2, 2 trials
    md = (tmp_path / "out" / "tables.md").read_text()
    table = next(t for t in md.split("### ") if t.startswith("Table II on identical objects"))
    rows = [line for line in table.splitlines() if line.startswith("| effnet-lite0")]
    assert [r.split("|")[1].strip() for r in rows] == [
        "effnet-lite0 (pretrained) — object only",
        "effnet-lite0 (pretrained) — object + context",
    ]
    cells = [c.strip() for c in rows[1].strip("|").split("|")]
    assert cells[2] == fmt_mean_std(same["average"]["twins"]["same_category"])
    # the object-only rows are the ranking without context features, the others with them
    from simview.eval.aggregate import trial_stat
    from simview.eval.cache import StageCache, Timings
    from simview.eval.homes import resolve_homes
    from simview.eval.pool import read_pool, trial_draws
    from simview.eval.scoring import categories, identical_set_scores, rank_pool
    from simview.eval.stages import read_query_context, read_query_features
    from simview.memory.store import Memory

    home = resolve_homes([scene_dir])[0]
    cache = StageCache(tmp_path / "out" / "work", Timings())
    pool = read_pool(tmp_path / "out" / "work" / "twinroom" / "queries")
    mem = Memory.load(tmp_path / "out" / "work" / "twinroom" / "memory" / "effnet-lite0")
    qf = read_query_features(home, cache, "effnet-lite0", pool)
    qc = read_query_context(home, cache, "effnet-lite0", pool)
    assert mem.context is not None and qc is not None
    cats, draws = categories(mem, pool), trial_draws(pool, cfg)
    plain = identical_set_scores(pool, draws, [rank_pool(mem, qf, cfg.ranked)], cats, twins)
    both = identical_set_scores(pool, draws, [rank_pool(mem, qf, cfg.ranked, qc)], cats, twins)
    assert plain is not None and both is not None
    per = same["per_home"]["twinroom"]
    assert per["twins_object"] == _json(trial_stat(plain.twins))
    assert per["others_object"] == _json(trial_stat(plain.others))
    assert per["twins"] == _json(trial_stat(both.twins))
    # and the stage that found the sets is reused on the next call
    assert stages_identical_sets(home, cache) == twins
    assert cache.timings.rows[-1]["stage"] == "identical-sets" and cache.timings.rows[-1]["cached"]


def _json(d):
    import json

    return json.loads(json.dumps(d))
