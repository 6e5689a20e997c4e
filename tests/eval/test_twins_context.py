"""Identical sets of a home (eval.twins) and pool ranking with context features (eval.scoring)."""

from __future__ import annotations

import numpy as np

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
