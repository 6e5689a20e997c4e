import sys
from unittest.mock import patch

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from memory_helpers import make_memory, unit_rows

from simview.errors import SimViewError
from simview.memory.encoding import EncoderSignature
from simview.memory.retrieve import instance_scores, retrieve

# the package re-exports the function `retrieve`, which hides the submodule attribute
retrieve_module = sys.modules["simview.memory.retrieve"]


def brute_force(vectors, inst, q, aggregate="max"):
    """Reference: a Python loop over instances and vectors, in float64."""
    v = vectors.astype(np.float64)
    out = []
    for qq in q.astype(np.float64):
        per: dict[int, list[tuple[float, int]]] = {}
        for row in range(len(v)):
            per.setdefault(int(inst[row]), []).append((float(v[row] @ qq), row))
        scores = {}
        for i, lst in per.items():
            cos = [c for c, _ in lst]
            scores[i] = max(cos) if aggregate == "max" else sum(cos) / len(cos)
        best = {i: max(lst, key=lambda t: (t[0], -t[1]))[1] for i, lst in per.items()}
        out.append((scores, best))
    return out


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 120),
    n_inst=st.integers(1, 15),
    d=st.integers(1, 12),
    b=st.integers(1, 4),
    block=st.integers(1, 50),
    top_k=st.integers(1, 8),
    aggregate=st.sampled_from(["max", "mean"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_equals_brute_force(n, n_inst, d, b, block, top_k, aggregate, seed):
    rng = np.random.default_rng(seed)
    vectors = unit_rows(rng, n, d)
    inst = rng.integers(1, n_inst + 1, size=n) * 7  # sparse, unsorted ids
    q = unit_rows(rng, b, d)
    mem = make_memory(vectors, inst)
    res = instance_scores(mem, q, aggregate=aggregate, best_rows=True, block_rows=block)
    ref = brute_force(vectors, inst, q, aggregate)
    ref_max = brute_force(vectors, inst, q, "max")
    for k in range(b):
        scores, best = ref[k]
        assert sorted(scores) == mem.segment_ids.tolist()
        np.testing.assert_allclose(
            res.scores[k], [scores[int(i)] for i in mem.segment_ids], atol=1e-5
        )
        np.testing.assert_allclose(
            res.max_scores[k], [ref_max[k][0][int(i)] for i in mem.segment_ids], atol=1e-5
        )
        # the best row holds the instance's max cosine (and is that instance's row)
        for j, i in enumerate(mem.segment_ids):
            row = res.best_row[k, j]
            assert mem.instance_id[row] == i
            orig = int(mem.obs_id[row])  # make_memory: obs_id = original row
            assert vectors[orig] @ q[k] == pytest.approx(vectors[best[int(i)]] @ q[k], abs=1e-5)

    # best rows from the scan (all instances) or re-scored (top 3); cosines kept from a
    # one-block scan or recomputed after a scan in small blocks
    small_blocks = {"BLOCK_ROWS": block, "SIM_BUDGET": 1}
    with patch.multiple(retrieve_module, GATHER_INSTANCES=0, **small_blocks):
        full = retrieve(mem, q, top_k=top_k, aggregate=aggregate)
    few = retrieve(mem, q, top_k=top_k, aggregate=aggregate, n_instances=3)
    with patch.multiple(retrieve_module, **small_blocks):
        few_blocked = retrieve(mem, q, top_k=top_k, aggregate=aggregate, n_instances=3)
    for fb, fw in zip(few_blocked, few, strict=True):
        assert [x.instance_id for x in fb.instances] == [x.instance_id for x in fw.instances]
        assert [x.obs_id for x in fb.instances] == [x.obs_id for x in fw.instances]
        assert [h.obs_id for h in fb.observations] == [h.obs_id for h in fw.observations]
    for k, (f, r) in enumerate(zip(full, few, strict=True)):
        scores, best = ref[k]
        ranked = sorted(scores, key=lambda i: (-scores[i], i))
        assert len(f.instances) == len(scores) and len(r.instances) == min(3, len(scores))
        got = [x.score for x in f.instances]
        np.testing.assert_allclose(got, [scores[i] for i in ranked], atol=1e-5)
        assert got == sorted(got, reverse=True)
        assert [x.instance_id for x in r.instances] == [x.instance_id for x in f.instances][:3]
        # eq. 3: J = argmax_i m_i
        assert scores[r.best.instance_id] == pytest.approx(max(scores.values()), abs=1e-5)
        for ranking in (f, r):
            for x in ranking.instances:
                assert inst[x.obs_id] == x.instance_id  # its own observation
                cos = float(vectors[x.obs_id] @ q[k])
                assert cos == pytest.approx(vectors[best[x.instance_id]] @ q[k], abs=1e-5)
            # top-k observations: the k largest cosines, descending, each correctly scored
            all_cos = np.sort(vectors.astype(np.float64) @ q[k].astype(np.float64))[::-1]
            hits = ranking.observations
            np.testing.assert_allclose([h.score for h in hits], all_cos[:top_k], atol=1e-5)
            for h in hits:
                assert h.score == pytest.approx(float(vectors[h.obs_id] @ q[k]), abs=1e-5)
                assert h.instance_id == inst[h.obs_id]


def test_max_vs_mean_hand_made():
    # q = e0. Instance 1: one exact view and one opposite view -> max 1, mean 0.
    # Instance 2: two views at cos 0.6 -> max 0.6, mean 0.6.
    e0, e1 = np.eye(3)[0], np.eye(3)[1]
    v = 0.6 * e0 + 0.8 * e1
    mem = make_memory(np.stack([e0, -e0, v, v]), np.array([1, 1, 2, 2]))
    q = e0[None].astype(np.float32)
    (mx,) = retrieve(mem, q, aggregate="max")
    (mn,) = retrieve(mem, q, aggregate="mean")
    assert [r.instance_id for r in mx.instances] == [1, 2]
    assert [r.score for r in mx.instances] == pytest.approx([1.0, 0.6])
    assert [r.instance_id for r in mn.instances] == [2, 1]
    assert [r.score for r in mn.instances] == pytest.approx([0.6, 0.0], abs=1e-7)
    # the best-matching observation is the max one either way
    assert mn.instances[1].obs_id == 0 and mx.instances[0].obs_id == 0
    assert mx.instances[0].position == (1.0, 0.0, -1.0)
    assert [h.obs_id for h in mx.observations] == [0, 2, 3, 1]
    assert [h.score for h in mx.observations] == pytest.approx([1, 0.6, 0.6, -1])


def test_float16_memory_matches_float32():
    rng = np.random.default_rng(3)
    v = unit_rows(rng, 400, 64)
    inst = rng.integers(1, 40, 400)
    q = unit_rows(rng, 5, 64)
    a = instance_scores(make_memory(v, inst), q)
    b = instance_scores(make_memory(v, inst, dtype="float16"), q, block_rows=50)
    np.testing.assert_allclose(a.scores, b.scores, atol=2e-3)


def test_encoder_mismatch_refused():
    rng = np.random.default_rng(0)
    sig = EncoderSignature("effnet-lite0", "a" * 64, {"resize": 256, "crop": 224}, 8)
    mem = make_memory(unit_rows(rng, 10, 8), np.arange(10) % 3 + 1, signature=sig)
    q = unit_rows(rng, 1, 8)
    assert retrieve(mem, q, encoder=sig)[0].best.score <= 1.0 + 1e-6
    others = {
        "encoder name": EncoderSignature("dinov2-vitb14", sig.weights_sha256, sig.preprocess, 8),
        "weights sha256": EncoderSignature(sig.name, "b" * 64, sig.preprocess, 8),
        "preprocessing": EncoderSignature(
            sig.name, sig.weights_sha256, {"resize": 224, "crop": 224}, 8
        ),
    }
    for what, other in others.items():
        with pytest.raises(SimViewError, match=what):
            retrieve(mem, q, encoder=other)


def test_bad_queries_refused():
    rng = np.random.default_rng(0)
    mem = make_memory(unit_rows(rng, 10, 8), np.arange(10) % 3 + 1)
    with pytest.raises(SimViewError, match=r"\(B, 8\)"):
        retrieve(mem, unit_rows(rng, 2, 7))
    with pytest.raises(SimViewError, match="L2-normalised"):
        retrieve(mem, 2 * unit_rows(rng, 2, 8))
    with pytest.raises(SimViewError, match="aggregate"):
        retrieve(mem, unit_rows(rng, 2, 8), aggregate="median")  # type: ignore[arg-type]
    # a single (d,) vector is one query
    assert len(retrieve(mem, unit_rows(rng, 1, 8)[0])) == 1
