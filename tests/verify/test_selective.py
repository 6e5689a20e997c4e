from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from verify_helpers import make_memory

from simview.memory.retrieve import retrieve
from simview.verify.calibrate import Logistic, VerifyCalibration
from simview.verify.keypoints import Features, KeypointConfig, PairResult
from simview.verify.selective import (
    SelectiveVerifier,
    StoredViews,
    candidate_slots,
    centre_inliers,
    in_centre,
)


class TagMatcher:
    """Features tagged by the instance of a crop; inliers = ``hits`` for the favoured instance."""

    def __init__(self, memory, favour, hits=100):
        self.cfg = KeypointConfig()
        self.memory = memory
        self.favour = favour
        self.hits = hits
        self.extracted = 0
        self.matched = 0

    def features(self, image):
        self.extracted += 1
        return Features(np.zeros((20, 2), np.float32), np.zeros((20, 4), np.float32), (8, 8))

    def match(self, f0, f1, geometry=None):
        self.matched += 1
        return PairResult(self.hits, self.hits if f1.image_size == (9, 9) else 0)

    def match_many(self, f0, fs, geometries):
        return [self.match(f0, f, g) for f, g in zip(fs, geometries, strict=True)]


def _views(memory, favour):
    rows, feats = {}, {}
    for i, s in zip(memory.segment_ids.tolist(), memory.segment_starts.tolist(), strict=True):
        rows[i] = np.asarray([s], np.int64)
        size = (9, 9) if i == favour else (8, 8)
        feats[s] = Features(np.zeros((20, 2), np.float32), np.zeros((20, 4), np.float32), size)
    return StoredViews(rows, feats)


CONF = Logistic((10.0, 30.0), -8.0)


def _cal(threshold):
    return VerifyCalibration(
        confidence=CONF, combine=Logistic((1.0, 1.0, 0.0), 0.0), threshold=threshold, top_n=3,
        views=1, view_mode="diverse", geometry="auto", keypoints={}, holdout_radius=0.5,
        count=0, probes=10, accuracy_global=0.5, accuracy_selective=0.6, share_verified=0.5,
    )  # fmt: skip


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**16), st.floats(0.0, 1.0))
def test_a_confident_answer_is_never_changed_nor_matched(tmp_path_factory, seed, tau):
    tmp = tmp_path_factory.mktemp("m")
    mem = make_memory(tmp, {1: 3, 2: 3, 3: 3, 4: 3}, seed=seed % 50)
    q = np.random.default_rng(seed).standard_normal((1, mem.vectors.shape[1])).astype(np.float32)
    q /= np.linalg.norm(q)
    rk = retrieve(mem, q, top_k=1)[0]
    favour = int(rk.instances[-1].instance_id)  # matching would promote the last instance
    m = TagMatcher(mem, favour)
    ver = SelectiveVerifier(mem, _cal(tau), _views(mem, favour), m)
    a = ver.answer(np.zeros((8, 8, 3), np.uint8), q[0], rk)
    conf = ver.cal.confidence_of(rk.instances[0].score, rk.instances[1].score)
    assert a.confidence == pytest.approx(conf)
    if conf >= tau:
        assert not a.verified and a.ranking is rk and m.extracted == m.matched == 0
    else:
        assert a.verified and a.pairs == m.matched > 0


def test_an_unsure_answer_is_reordered_by_the_calibrated_score(tmp_path):
    mem = make_memory(tmp_path, {1: 3, 2: 3, 3: 3, 4: 3}, seed=3)
    q = np.asarray(mem.vectors[0], np.float32)
    rk = retrieve(mem, q[None], top_k=1)[0]
    second = int(rk.instances[1].instance_id)
    ver = SelectiveVerifier(mem, _cal(2.0), _views(mem, second), TagMatcher(mem, second))
    a = ver.answer(np.zeros((8, 8, 3), np.uint8), q, rk)
    assert a.verified
    assert a.ranking.best.instance_id == second
    ids = a.ranking.ids()
    assert sorted(ids) == sorted(r.instance_id for r in rk.instances)  # nothing lost
    assert ids[3:] == [r.instance_id for r in rk.instances[3:]]  # unverified keep their order


def test_same_category_mode_decides_only_between_look_alikes(tmp_path):
    mem = make_memory(tmp_path, {i: 3 for i in range(1, 9)}, seed=3)  # odd: chairs, even: tvs
    q = np.asarray(mem.vectors[0], np.float32)
    rk = retrieve(mem, q[None], top_k=1, n_instances=8)[0]
    cal = replace(_cal(2.0), candidates="same-category", top_n=8)
    cats = [r.category for r in rk.instances]
    slots = candidate_slots(cats, cal)
    assert slots == [k for k, c in enumerate(cats) if c == cats[0]] and len(slots) >= 2
    assert candidate_slots(cats, replace(cal, candidates="all", top_n=3)) == [0, 1, 2]
    other = next(r for r in rk.instances if r.category != cats[0])
    rival = rk.instances[slots[-1]]
    top = rk.instances[0].instance_id
    for favour, best in ((other.instance_id, top), (rival.instance_id, rival.instance_id)):
        ver = SelectiveVerifier(mem, cal, _views(mem, favour), TagMatcher(mem, favour))
        a = ver.answer(np.zeros((8, 8, 3), np.uint8), q, rk)
        assert a.verified and a.ranking.best.instance_id == best
        ids = a.ranking.ids()
        assert [ids[k] for k in range(len(ids)) if k not in slots] == [
            r.instance_id for k, r in enumerate(rk.instances) if k not in slots
        ]  # the other category keeps its places
    # no look-alike among the candidates: nothing to verify
    lone = replace(cal, top_n=1)
    ver = SelectiveVerifier(mem, lone, _views(mem, top), TagMatcher(mem, top))
    assert not ver.answer(np.zeros((8, 8, 3), np.uint8), q, rk).verified


def test_same_category_probes_calibrate_only_choices_between_look_alikes(tmp_path):
    from simview.memory.verification import PrepareConfig, prepare_verification

    mem = make_memory(tmp_path, {i: 4 for i in range(1, 9)}, seed=5)
    cfg = PrepareConfig(top_n=4, views=1, probes_per_instance=2, candidates="same-category")
    prep = prepare_verification(mem, cfg, TagMatcher(mem, favour=1))
    assert prep.calibration.candidates == "same-category" and len(prep.probes) >= 4
    for p in prep.probes:
        cats = {mem.instances[i].category for i in p.cand_ids}
        assert len(p.cand_ids) >= 2 and len(cats) == 1
        assert p.second == p.cosines[1]


def test_centre_inliers_join_the_two_central_squares():
    pts = np.array([[128, 128], [64, 64], [63, 128], [200, 100], [191, 191]], np.float32)
    assert in_centre(pts, (256, 256), 0.5).tolist() == [True, True, False, False, True]
    # a non-square image: the square is a fraction of the shorter side
    assert in_centre(np.array([[100, 50]]), (200, 100), 0.5).tolist() == [True]
    assert in_centre(np.array([[140, 50]]), (200, 100), 0.5).tolist() == [False]
    f = Features(np.zeros((0, 2), np.float32), np.zeros((0, 4), np.float32), (256, 256))
    p0 = np.array([[128, 128], [128, 128], [10, 10]], np.float32)
    p1 = np.array([[120, 130], [250, 10], [128, 128]], np.float32)
    pair = PairResult(5, 3, p0, p1)
    assert centre_inliers(pair, f, f, 0.5) == 1  # only the first joins both centres
    assert centre_inliers(pair, f, f, 0.0) == 0  # not counted
    assert centre_inliers(PairResult(5, 3), f, f, 0.5) == 0  # no points kept
