import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from verify_helpers import FakeMatcher, make_memory

from simview.errors import SimViewError
from simview.memory.retrieve import retrieve
from simview.verify.rerank import (
    VerifyConfig,
    combined_score,
    evenly_spaced,
    keypoint_rankings,
    ranked_ids,
    rerank,
    verify_rankings,
)


def _query(memory, row):
    return np.asarray(memory.vectors[row], np.float32)[None]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1, 1), min_size=1, max_size=12),
    st.lists(st.integers(0, 300), min_size=0, max_size=12),
    st.floats(0, 5),
    st.integers(1, 200),
    st.sampled_from(["combined", "inliers"]),
)
def test_rerank_is_the_documented_formula(cos, inl, lam, cap, mode):
    c = sorted(cos, reverse=True)
    n = min(len(inl), len(c))
    k = inl[:n]
    cfg = VerifyConfig(top_n=max(n, 1), lam=lam, cap=cap, mode=mode)
    order, scores = rerank(c, k, cfg)
    # brute-force reference: sort the verified block by the formula, ties by global rank
    if mode == "combined":
        key = [c[j] + lam * min(k[j], cap) / cap for j in range(n)]
    else:
        key = [float(k[j]) for j in range(n)]
    ref = sorted(range(n), key=lambda j: (-key[j], j)) + list(range(n, len(c)))
    assert order.tolist() == ref
    assert sorted(order.tolist()) == list(range(len(c)))  # a permutation: nothing lost
    assert np.allclose(scores[:n], [key[j] for j in ref[:n]])
    assert np.allclose(scores[n:], c[n:])


def test_lambda_zero_keeps_the_global_order():
    order, _ = rerank([0.9, 0.8, 0.7, 0.1], [0, 100, 50], VerifyConfig(lam=0.0))
    assert order.tolist() == [0, 1, 2, 3]


def test_combined_score_saturates_at_cap():
    assert combined_score(0.5, 10, 1.0, 50) == pytest.approx(0.7)
    assert combined_score(0.5, 500, 1.0, 50) == pytest.approx(1.5)
    assert combined_score(0.5, -1, 1.0, 50) == 0.5


def test_rerank_rejects_unsorted():
    with pytest.raises(ValueError):
        rerank([0.1, 0.9], [1], VerifyConfig())


def test_verify_rankings_picks_best_crops_by_cosine_and_reranks(tmp_path):
    mem = make_memory(tmp_path, {1: 4, 2: 4, 3: 4, 4: 4}, seed=3)
    q = _query(mem, 5)  # row 5 belongs to instance 2: it ranks first by cosine
    rk = retrieve(mem, q, top_k=1)
    glob = [r.instance_id for r in rk[0].instances]
    assert glob[0] == 2
    # give the instance ranked last among the verified the most inliers
    cfg = VerifyConfig(top_n=3, per_instance=2, lam=1.0, cap=50)
    target = glob[2]
    rows = np.flatnonzero(mem.instance_id == target)
    inl = {int(r): 40 for r in rows}
    m = FakeMatcher(inl, mem)
    out = verify_rankings(mem, ["query.png"], q, rk, cfg, m)[0]
    # M = 2 crops per verified instance, N = 3 instances
    assert len(m.calls) == 6
    # the crops matched are each instance's 2 highest-cosine rows
    for iid in glob[:3]:
        rws = np.flatnonzero(mem.instance_id == iid)
        sims = mem.vectors[rws] @ q[0]
        want = {str(mem.crop[r]) for r in rws[np.argsort(-sims)[:2]]}
        got = {c for _, c in m.calls if c in {str(mem.crop[r]) for r in rws}}
        assert got == want
    cos = [r.score for r in rk[0].instances]
    ref_order, _ = rerank(cos, [40 if i == target else 0 for i in glob[:3]], cfg)
    assert out.ids() == [glob[j] for j in ref_order]
    assert out.best.instance_id == (target if cos[2] + 0.8 > cos[0] else glob[0])
    assert [r.inliers for r in out.instances][3:] == [-1]
    assert out.pairs == 6 and out.seconds >= 0


def test_verify_needs_crop_paths(tmp_path):
    mem = make_memory(tmp_path, {1: 2, 2: 2}, crops=False)
    q = _query(mem, 0)
    rk = retrieve(mem, q, top_k=1)
    with pytest.raises(SimViewError, match="no crop paths"):
        verify_rankings(mem, ["q.png"], q, rk, VerifyConfig(), FakeMatcher({}, mem))


def test_keypoint_baseline_ranks_by_inliers_then_id(tmp_path):
    mem = make_memory(tmp_path, {1: 5, 2: 1, 3: 7, 4: 3})
    # instance 3: its evenly spaced views get 7 and 9 inliers; instance 1 ties with 4 at 9
    inl = {}
    for iid, k in ((1, 9), (3, 9), (4, 2)):
        for r in np.flatnonzero(mem.instance_id == iid):
            inl[int(r)] = k
    m = FakeMatcher(inl, mem)
    out = keypoint_rankings(mem, ["q.png"], per_instance=3, matcher=m)[0]
    assert out.ids() == [1, 3, 4, 2]
    assert all(math.isnan(r.cosine) for r in out.instances)
    assert len(m.calls) == 3 + 1 + 3 + 3  # min(3, views) per instance
    assert ranked_ids([out], 6).tolist() == [[1, 3, 4, 2, -1, -1]]


def test_evenly_spaced():
    assert evenly_spaced(2, 3).tolist() == [0, 1]
    assert evenly_spaced(10, 3).tolist() == [0, 4, 9]  # round half to even
    assert len(evenly_spaced(100, 5)) == 5
