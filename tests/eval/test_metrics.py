import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import adjusted_rand_score

from simview.eval.metrics import (
    adjusted_rand_index,
    average_precision_per_instance,
    contingency_table,
    error_shares,
    mean_average_precision,
    mean_std,
    sample_queries,
    score_rankings,
    top_k_accuracy,
)

CATS = {1: "chair", 2: "chair", 3: "tv", 4: "plant"}

# Hand-computed case. Instance 1 (chair): 4 queries, top-1 = 1, 1, 2, 3  → AP 2/4.
# Instance 2 (chair): 2 queries, top-1 = 2, 2 → AP 1.
# Instance 3 (tv): 2 queries, top-1 = 1, 3 → AP 1/2.
TRUE = np.array([1, 1, 1, 1, 2, 2, 3, 3])
RANKED = np.array(
    [
        [1, 2, 3, 4],
        [1, 3, 2, 4],
        [2, 1, 3, 4],
        [3, 2, 4, 1],  # true instance at rank 4
        [2, 1, 3, 4],
        [2, 3, 1, 4],
        [1, 3, 2, 4],  # tv answered by a chair: other category
        [3, 4, 1, 2],
    ]
)


def test_ap_and_map_hand_computed():
    ap = average_precision_per_instance(TRUE, RANKED)
    assert ap == {1: 0.5, 2: 1.0, 3: 0.5}
    # mAP is the mean over instances (2/3), not over queries (5/8).
    assert mean_average_precision(TRUE, RANKED) == pytest.approx(2 / 3)
    assert top_k_accuracy(TRUE, RANKED, 1) == pytest.approx(5 / 8)


def test_top_k_hand_computed():
    # ranks of the true instance per query: 1,1,2,4,1,1,2,1
    assert top_k_accuracy(TRUE, RANKED, 2) == pytest.approx(7 / 8)
    assert top_k_accuracy(TRUE, RANKED, 3) == pytest.approx(7 / 8)
    assert top_k_accuracy(TRUE, RANKED, 4) == 1.0
    assert top_k_accuracy(TRUE, RANKED, 5) == 1.0  # R < k uses every column
    with pytest.raises(ValueError):
        top_k_accuracy(TRUE, RANKED, 0)


def test_error_shares_hand_computed():
    e = error_shares(TRUE, RANKED, CATS)
    # wrong answers: q2 (chair 1 → chair 2: same), q3 (chair 1 → tv 3: other),
    # q6 (tv → chair: other)
    assert e.correct == pytest.approx(5 / 8)
    assert e.same_category == pytest.approx(1 / 8)
    assert e.other_category == pytest.approx(2 / 8)


def test_error_shares_missing_answer_and_unknown_category():
    true = np.array([1, 3])
    ranked = np.array([[-1, -1], [3, -1]])
    e = error_shares(true, ranked, CATS)
    assert (e.correct, e.same_category, e.other_category) == (0.5, 0.0, 0.5)
    with pytest.raises(KeyError):
        error_shares(np.array([1]), np.array([[9]]), CATS)


def test_score_rankings_bundles_the_same_numbers():
    s = score_rankings(TRUE, RANKED, CATS, ks=(1, 3))
    assert s.map == pytest.approx(2 / 3)
    assert s.top_k == {1: pytest.approx(5 / 8), 3: pytest.approx(7 / 8)}
    assert s.ap == {1: 0.5, 2: 1.0, 3: 0.5}
    assert s.n_queries == 8 and s.n_instances == 3
    assert s.errors == error_shares(TRUE, RANKED, CATS)


def test_bad_shapes():
    with pytest.raises(ValueError):
        mean_average_precision(np.array([1, 2]), np.array([[1]]))
    with pytest.raises(ValueError):
        mean_average_precision(np.array([], int), np.zeros((0, 3), int))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(1, 5), st.permutations([1, 2, 3, 4, 5])), min_size=1, max_size=40
    )
)
def test_map_and_shares_against_loops(rows):
    true = np.array([t for t, _ in rows])
    ranked = np.array([list(p) for _, p in rows])
    cats = {1: "a", 2: "a", 3: "b", 4: "b", 5: "c"}
    per = {}
    for t, p in rows:
        per.setdefault(t, []).append(1.0 if p[0] == t else 0.0)
    ref = sum(sum(v) / len(v) for v in per.values()) / len(per)
    assert mean_average_precision(true, ranked) == pytest.approx(ref)
    # invariant: shuffling the queries changes nothing
    perm = np.random.default_rng(0).permutation(len(true))
    assert mean_average_precision(true[perm], ranked[perm]) == pytest.approx(ref)
    e = error_shares(true, ranked, cats)
    assert e.correct + e.same_category + e.other_category == pytest.approx(1.0)
    same = sum(1 for t, p in rows if p[0] != t and cats[p[0]] == cats[t]) / len(rows)
    assert e.same_category == pytest.approx(same)
    for k in (1, 3, 5):
        ref_k = sum(1 for t, p in rows if t in p[:k]) / len(rows)
        assert top_k_accuracy(true, ranked, k) == pytest.approx(ref_k)
    assert top_k_accuracy(true, ranked, 5) == 1.0


def test_sample_queries_k_per_instance_and_seeded():
    pool = np.repeat(np.array([4, 7, 9]), [30, 5, 12])
    a = sample_queries(pool, 10, seed=3)
    b = sample_queries(pool, 10, seed=3)
    c = sample_queries(pool, 10, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    ids, counts = np.unique(pool[a], return_counts=True)
    assert ids.tolist() == [4, 7, 9] and counts.tolist() == [10, 5, 10]
    assert len(np.unique(a)) == len(a)  # without replacement


def test_mean_std():
    assert mean_std([0.5]) == (0.5, 0.0)
    m, s = mean_std([0.2, 0.4, 0.6])
    assert m == pytest.approx(0.4) and s == pytest.approx(0.2)
    assert all(math.isnan(v) for v in mean_std([]))


def test_contingency_table():
    t = contingency_table(np.array([5, 5, 7, 7, 7]), np.array([0, 1, 1, 1, 2]))
    np.testing.assert_array_equal(t, [[1, 1, 0], [0, 2, 1]])


def test_ari_hand_computed_and_trivial_cases():
    # identical partitions up to relabelling
    assert adjusted_rand_index(np.array([1, 1, 2, 2]), np.array([9, 9, 3, 3])) == 1.0
    # table [[2,0],[1,1]]: Σ C(nij,2)=1, Σ C(a,2)=2, Σ C(b,2)=3, C(4,2)=6 → E=1, max=2.5 → 0
    assert adjusted_rand_index(np.array([1, 1, 2, 2]), np.array([0, 0, 0, 1])) == pytest.approx(0.0)
    assert adjusted_rand_index(np.zeros(5, int), np.zeros(5, int)) == 1.0
    assert adjusted_rand_index(np.arange(5), np.arange(5)) == 1.0


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 5)), min_size=1, max_size=60))
def test_ari_agrees_with_sklearn(pairs):
    a = np.array([p[0] for p in pairs])
    b = np.array([p[1] for p in pairs])
    assert adjusted_rand_index(a, b) == pytest.approx(adjusted_rand_score(a, b), abs=1e-9)


def test_metric_code_does_not_import_torch():
    import subprocess
    import sys

    code = (
        "import sys, simview.eval, simview.eval.metrics, simview.eval.ari, simview.eval.report, "
        "simview.eval.figures, simview.eval.aggregate, simview.eval.config, simview.eval.homes, "
        "simview.eval.plan, simview.eval.pool, simview.eval.scoring, simview.eval.results, "
        "simview.eval.report_figures; "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
