from pathlib import Path

import numpy as np
import pytest
from eval_helpers import array_memory

from simview.eval.config import AriSettings
from simview.eval.metrics import score_rankings
from simview.eval.pool import QueryPool
from simview.eval.scoring import (
    PoolRanking,
    ari_score,
    categories,
    identical_set_scores,
    rank_pool,
    score_subset,
    score_trials,
    short_of_queries,
)
from simview.eval.verification import SubsetRanking

CATS = {1: "chair", 2: "chair", 3: "tv", 4: "bed"}


def _memory(seed=0, per=5, d=16):
    rng = np.random.default_rng(seed)
    iid = np.repeat([1, 2, 3, 4], per)
    return array_memory(rng.normal(size=(len(iid), d)), iid, CATS)


def _pool(instance_id):
    n = len(instance_id)
    return QueryPool(
        query_dir=Path("/q"),
        query_id=np.arange(n),
        instance_id=np.asarray(instance_id, np.int64),
        category=np.asarray([CATS.get(i, "plant") for i in instance_id], object),
        crop=np.asarray([f"/q/{k}.png" for k in range(n)], object),
        cam_xz=np.zeros((n, 2)),
    )


def test_rank_pool_equals_brute_force_max_cosine():
    mem = _memory()
    rng = np.random.default_rng(1)
    q = rng.normal(size=(7, 16)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    rk = rank_pool(mem, q, ranked=3)
    assert rk.ids.shape == (7, 3) and rk.crops.shape == (7, 3)
    sims = q @ np.asarray(mem.vectors).T
    iid = np.asarray(mem.instance_id)
    for k in range(7):
        best = {int(i): sims[k, iid == i].max() for i in np.unique(iid)}
        want = sorted(best, key=lambda i: -best[i])[:3]
        assert rk.ids[k].tolist() == want
        row = np.flatnonzero(iid == want[0])[np.argmax(sims[k, iid == want[0]])]
        assert rk.crops[k, 0] == mem.crop[row]  # the best-matching stored view
    # fewer instances than asked: padded with -1
    assert (rank_pool(mem, q, ranked=6).ids[:, 4:] == -1).all()


def test_trial_t_uses_run_t_mod_runs():
    pool = _pool([1, 1, 2, 2, 3, 3])
    right = PoolRanking(pool.instance_id[:, None].copy(), np.full((6, 1), "", object))
    wrong = PoolRanking(np.full((6, 1), 4, np.int64), np.full((6, 1), "", object))
    draws = [np.arange(6)] * 4
    got = score_trials(pool, draws, [right, wrong], CATS)
    assert [s.map for s in got] == [1.0, 0.0, 1.0, 0.0]
    assert got[0] == score_rankings(pool.instance_id, right.ids, CATS)


def test_identical_set_scores_split_each_draw_by_its_goals():
    # goals 1 and 2 are twins (one set), 3 is not; the ranking gets every twin wrong
    pool = _pool([1, 1, 2, 2, 3, 3])
    ids = np.array([[2, 1], [2, 1], [1, 2], [1, 2], [3, 1], [3, 1]])
    rk = PoolRanking(ids, np.full(ids.shape, "", object))
    right = PoolRanking(pool.instance_id[:, None].copy(), np.full((6, 1), "", object))
    draws = [np.array([0, 2, 4]), np.array([1, 3, 5])]
    got = identical_set_scores(pool, draws, [rk], CATS, {1: 0, 2: 0})
    assert got is not None and got.goals == 2 and len(got.twins) == len(got.others) == 2
    assert got.twins[0] == score_rankings(np.array([1, 2]), ids[[0, 2]], CATS)
    assert [t.errors.same_category for t in got.twins] == [1.0, 1.0]
    assert [t.map for t in got.others] == [1.0, 1.0] and got.others[0].n_queries == 1
    assert got.twins_object == got.others_object == ()  # no object-only ranking given
    # trial t uses run t mod runs, the object-only rankings too
    both = identical_set_scores(pool, draws, [right, rk], CATS, {1: 0, 2: 0}, [rk])
    assert both is not None and [t.map for t in both.twins] == [1.0, 0.0]
    assert [t.map for t in both.twins_object] == [0.0, 0.0] and len(both.others_object) == 2
    # no goal in a set: nothing to score; every goal in one: no others
    assert identical_set_scores(pool, draws, [rk], CATS, {4: 0, 9: 0}) is None
    every = identical_set_scores(pool, draws, [rk], CATS, {1: 0, 2: 0, 3: 1})
    assert every is not None and every.others == () and len(every.twins) == 2


def test_categories_and_short_of_queries():
    mem = _memory()
    pool = _pool([1, 1, 1, 3, 9])
    cats = categories(mem, pool)
    assert cats == {**CATS, 9: "plant"}  # the memory's, then the pool's own
    assert short_of_queries(pool, 2) == {3: 1, 9: 1}
    assert short_of_queries(pool, 1) == {}


def test_ari_is_one_for_separated_instances_and_nan_when_impossible():
    iid = np.repeat([1, 2, 3], 6)
    centres = np.eye(8)[[0, 3, 6]] * 10
    x = centres[iid - 1] + np.random.default_rng(0).normal(scale=0.01, size=(18, 8))
    mem = array_memory(x, iid, {1: "a", 2: "b", 3: "c"})
    halves = {"train": np.arange(0, 18, 2), "test": np.arange(1, 18, 2)}
    s = ari_score(mem, halves, AriSettings(n_init=2), "m", "h")
    assert s.train == pytest.approx(1.0) and s.test == pytest.approx(1.0)
    one = ari_score(mem, {"train": np.array([0]), "test": np.array([1])}, AriSettings(), "m", "h")
    assert np.isnan(one.train) and np.isnan(one.test)
    assert s.to_json() == {"train": s.train, "test": s.test}


def test_score_subset_scores_the_subset_beside_the_baseline():
    pool = _pool([1, 1, 2, 2, 3, 3])
    sub = np.array([0, 2, 4])
    res = SubsetRanking(
        rows=sub,
        ids=np.array([[1, 2], [2, 1], [3, 1]]),
        latency_s=np.array([0.1, 0.2, 0.3]),
        wall_s=np.array([0.5, 0.5, 0.5]),
        pairs=np.array([4, 4, 5]),
        top1_inliers=np.array([10, 20, 30]),
    )
    base = PoolRanking(np.array([[2], [2], [1], [2], [3], [1]]), np.full((6, 1), "", object))
    v = score_subset(res, base, pool, CATS, base_latency_s=0.05)
    assert v.scores.map == 1.0
    assert v.baseline == score_rankings(pool.instance_id[sub], base.ids[sub], CATS)
    assert v.latency_s == pytest.approx(0.05 + 0.2)
    assert v.details["queries"] == 3 and v.details["top1_inliers_median"] == 20.0
    assert v.details["charged_ms_per_query"] == pytest.approx(200.0)
