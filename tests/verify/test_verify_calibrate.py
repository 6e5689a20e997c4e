import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.errors import SimViewError
from simview.verify.calibrate import (
    Logistic,
    Probe,
    VerifyCalibration,
    choose_threshold,
    combined_order,
    fit_calibration,
    fit_logistic,
    pair_geometry,
)
from simview.verify.selective import diverse_views

META = dict(
    top_n=3, views=2, view_mode="diverse", geometry="auto", keypoints={}, holdout_radius=0.5,
    count=10,
)  # fmt: skip


def test_logistic_fit_recovers_the_direction_of_a_known_model():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((4000, 2))
    p = 1 / (1 + np.exp(-(0.5 + 2.0 * x[:, 0] - 1.0 * x[:, 1])))
    y = rng.random(4000) < p
    m = fit_logistic(x, y, l2=1e-4)
    assert m.weights[0] == pytest.approx(2.0, abs=0.25)
    assert m.weights[1] == pytest.approx(-1.0, abs=0.2)
    assert m.bias == pytest.approx(0.5, abs=0.2)


def test_nonneg_fit_never_gives_a_negative_weight():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((500, 2))
    y = (x[:, 0] - 2 * x[:, 1] + 0.3 * rng.standard_normal(500)) > 0
    m = fit_logistic(x, y, nonneg=True)
    assert min(m.weights) >= 0
    assert m.weights[0] > 0


def test_one_class_gives_zero_weights():
    m = fit_logistic(np.ones((5, 2)), np.ones(5))
    assert m.weights == (0.0, 0.0) and m.bias > 0


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1), st.booleans(), st.booleans()), min_size=1, max_size=30))
def test_threshold_is_the_best_selective_accuracy(rows):
    c = np.asarray([r[0] for r in rows])
    g = np.asarray([r[1] for r in rows])
    v = np.asarray([r[2] for r in rows])
    tau = choose_threshold(c, g, v)
    acc = lambda t: np.where(c < t, v, g).mean()  # noqa: E731
    # brute force over every distinct cut: no threshold does better
    cuts = [0.0] + [np.nextafter(x, np.inf) for x in np.unique(c)]
    assert acc(tau) >= max(acc(t) for t in cuts) - 1e-12
    assert acc(tau) >= acc(0.0)  # never worse than not verifying
    if not (v & ~g).any():
        assert tau == 0.0  # verification that never fixes an answer is switched off


def _probe(true, ids, cos, inl):
    return Probe(0, true, tuple(ids), tuple(cos), tuple(inl), tuple(inl), cos[1])


def test_calibration_verifies_when_inliers_point_to_the_truth():
    rng = np.random.default_rng(2)
    probes = []
    for k in range(40):
        right = k % 3 != 0  # global top-1 wrong for a third
        c1 = 0.9 if right else 0.8
        cos = [c1, c1 - rng.uniform(0.0, 0.1), 0.5]
        ids = [1, 2, 3] if right else [2, 1, 3]
        inl = [40, 2, 1] if right else [3, 40, 0]
        probes.append(_probe(1, ids, cos, inl))
    cal = fit_calibration(probes, **META)
    assert cal.combine.weights[1] > 0
    assert cal.accuracy_selective > cal.accuracy_global
    assert 0 < cal.share_verified <= 1
    back = VerifyCalibration.from_json(cal.to_json())
    assert back == cal


def test_calibration_needs_probes_and_rejects_newer_versions():
    with pytest.raises(SimViewError, match="calibration needs"):
        fit_calibration([], **META)
    doc = fit_calibration([_probe(1, [1, 2], [0.9, 0.5], [0, 0])] * 4, **META).to_json()
    assert doc["threshold"] == 0.0  # inliers carry no information: never verify
    doc["version"] = 99
    with pytest.raises(SimViewError, match="newer"):
        VerifyCalibration.from_json(doc)


def test_combined_order_ranks_by_the_logit_and_keeps_ties_in_global_order():
    m = Logistic((1.0, 1.0, 0.0), 0.0)
    z = [0, 0, 0]
    assert combined_order([0.9, 0.8, 0.7], [0, 0, 0], z, m).tolist() == [0, 1, 2]
    assert combined_order([0.9, 0.8, 0.7], [0, 100, 0], z, m).tolist() == [1, 0, 2]
    assert combined_order([0.5, 0.5], [3, 3], [0, 0], m).tolist() == [0, 1]
    m2 = Logistic((1.0, 0.0, 1.0), 0.0)  # matches alone can promote too
    assert combined_order([0.9, 0.8], [0, 0], [0, 100], m2).tolist() == [1, 0]


def test_centre_inliers_are_a_fourth_piece_of_evidence_and_old_calibrations_ignore_it():
    rng = np.random.default_rng(4)
    probes = []
    for k in range(40):
        # twins in one scene: both candidates match the context crop with many inliers; only
        # the true one's inliers join the two centres
        right = k % 3 != 0
        ids = [1, 2] if right else [2, 1]
        c1 = 0.9 - rng.uniform(0.0, 0.05)
        mid = [30, 2] if right else [2, 30]
        p = Probe(0, 1, tuple(ids), (c1, c1 - 0.02), (60, 60), (70, 70), c1 - 0.02, tuple(mid))
        probes.append(p)
    cal = fit_calibration(probes, **META)
    assert len(cal.combine.weights) == 4 and cal.combine.weights[3] > 0
    assert cal.accuracy_selective > cal.accuracy_global
    without = fit_calibration([replace(p, centre=()) for p in probes], **META)
    assert without.combine.weights[3] == 0.0 and without.threshold == 0.0
    # a calibration written before centre inliers (3 weights, version 1) still reads and ranks
    doc = cal.to_json()
    doc["combine"]["weights"] = doc["combine"]["weights"][:3]
    doc["version"] = 1
    doc.pop("centre")
    old = VerifyCalibration.from_json(doc)
    assert old.centre == 0.0
    assert combined_order([0.9, 0.8], [0, 50], [0, 0], old.combine, [50, 0]).shape == (2,)


def test_planar_categories_get_a_homography():
    assert pair_geometry("tv", "auto") == "homography"
    assert pair_geometry("chair", "auto") == "fundamental"
    assert pair_geometry("tv", "fundamental") == "fundamental"


@settings(max_examples=50, deadline=None)
@given(st.integers(1, 40), st.integers(1, 6), st.integers(0, 2**16))
def test_diverse_views_are_distinct_and_start_with_the_largest(n, k, seed):
    rng = np.random.default_rng(seed)
    b = rng.uniform(-math.pi, math.pi, n)
    e = rng.uniform(10, 100, n)
    idx = diverse_views(b, e, k)
    assert len(idx) == min(n, k) and len(set(idx.tolist())) == len(idx)
    assert idx[0] == int(np.argmax(e))


def test_diverse_views_cover_the_directions():
    # four clusters of bearings, many views each: one view per cluster
    b = np.concatenate([np.full(10, a) + 0.01 * np.arange(10) for a in (0, 1.6, 3.1, -1.6)])
    idx = diverse_views(b, np.full(40, 50.0), 4)
    assert sorted((idx // 10).tolist()) == [0, 1, 2, 3]
