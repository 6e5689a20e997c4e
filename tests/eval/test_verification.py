"""The evaluation's verification rows: latency accounting and wiring (fake matchers only)."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.eval import verification as V
from simview.memory.retrieve import retrieve
from simview.memory.store import InstanceRecord, Memory, MemoryHeader, Source
from simview.verify.keypoints import PairResult
from simview.verify.rerank import VerifyConfig, keypoint_rankings, ranked_ids, verify_rankings


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeKeypointMatcher:
    """features/match like KeypointMatcher; each call advances the fake clock by a fixed cost."""

    QUERY_S, CROP_S, PAIR_S = 2.0, 5.0, 1.0

    def __init__(self, clock: Clock, inliers) -> None:
        self.clock = clock
        self.fn = inliers
        self.crop_cache: dict[str, tuple[str, str]] = {}
        self.extracted: list[str] = []
        self.matched = 0

    def features(self, image):
        if isinstance(image, np.ndarray):  # the query, decoded by ChargedMatcher
            self.clock.t += self.QUERY_S
            self.extracted.append("query")
            return ("q", str(int(image[0, 0, 0])))
        key = str(image)
        if key not in self.crop_cache:
            self.clock.t += self.CROP_S
            self.extracted.append(key)
            self.crop_cache[key] = ("c", key)
        return self.crop_cache[key]

    def match(self, f0, f1):
        self.clock.t += self.PAIR_S
        self.matched += 1
        return PairResult(10, self.fn(f0[1], f1[1]))


def _png(path: Path, value: int) -> Path:
    Image.fromarray(np.full((6, 6, 3), value, np.uint8)).save(path)
    return path


def test_charged_matcher_charges_query_work_once_per_query_not_stored_crops(tmp_path, monkeypatch):
    clock = Clock()
    monkeypatch.setattr(V, "_clock", clock)
    fake = FakeKeypointMatcher(clock, lambda q, c: int(q) + len(c))
    cm = V.ChargedMatcher(fake)
    q1, q2 = _png(tmp_path / "q1.png", 7), _png(tmp_path / "q2.png", 9)
    crops = [_png(tmp_path / f"c{k}.png", k) for k in range(3)]
    # query 1 against 3 crops: its extraction once + 3 pairs; the crops' 3 x 5 s not charged
    n = [cm.inliers(q1, c) for c in crops]
    assert n == [7 + len(str(c)) for c in crops]
    assert cm.take() == pytest.approx(2.0 + 3 * 1.0)
    assert cm.stored_s == pytest.approx(3 * 5.0) and len(cm.stored) == 3
    # query 2 against 2 of them: crops are cached, still charged its own work
    [cm.inliers(q2, c) for c in crops[:2]]
    assert cm.take() == pytest.approx(2.0 + 2 * 1.0)
    # query 1 again (another row): nothing recomputed, the same measured cost charged
    before = (len(fake.extracted), fake.matched, clock.t)
    assert [cm.inliers(q1, c) for c in crops] == n
    assert (len(fake.extracted), fake.matched, clock.t) == before
    assert cm.take() == pytest.approx(2.0 + 3 * 1.0)
    assert cm.take() == 0.0


def _memory(tmp: Path, views: dict[int, int], dim: int = 8) -> Memory:
    rng = np.random.default_rng(3)
    ids = sorted(views)
    inst = np.concatenate([np.full(views[i], i, np.int32) for i in ids])
    n = len(inst)
    v = rng.standard_normal((n, dim)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    crops = np.asarray([str(_png(tmp / f"m{r}.png", r)) for r in range(n)], object)
    h = MemoryHeader("fake", "fake", None, "0" * 64, {}, dim, "float32", n, len(ids),
                     (Source(str(tmp), "s", None, None, n, 0),))  # fmt: skip
    recs = {i: InstanceRecord(i, "chair", -1, None, None, None, views[i]) for i in ids}
    return Memory(h, v, np.arange(n, dtype=np.int64), inst, crops, np.zeros(n, np.int32),
                  np.arange(n, dtype=np.int64), recs)  # fmt: skip


class PlainMatcher:
    def __init__(self, fn) -> None:
        self.fn = fn

    def inliers(self, query, crop) -> int:
        return self.fn(query, crop)


def test_verify_and_keypoint_subsets_equal_the_library_rankings(tmp_path, monkeypatch):
    clock = Clock()
    monkeypatch.setattr(V, "_clock", clock)
    mem = _memory(tmp_path, {1: 4, 2: 3, 3: 5, 4: 2, 5: 3, 6: 2})
    rng = np.random.default_rng(0)
    pool = np.asarray([str(_png(tmp_path / f"q{k}.png", 100 + k)) for k in range(8)], object)
    qf = rng.standard_normal((8, 8)).astype(np.float32)
    qf /= np.linalg.norm(qf, axis=1, keepdims=True)
    rows = np.array([1, 4, 6])

    def score(q: str, c: str) -> int:  # any deterministic function of the two images
        return (sum(map(ord, Path(q).name)) * 7 + sum(map(ord, Path(c).name)) * 3) % 61

    fake = FakeKeypointMatcher(clock, lambda q, c: score(pool[int(q) - 100], c))
    cm = V.ChargedMatcher(fake)
    cfg = VerifyConfig(top_n=3, per_instance=2)
    got = V.verify_subset(mem, pool, qf, rows, cfg, cm, width=5)
    ref = verify_rankings(
        mem, list(pool[rows]), qf[rows], retrieve(mem, qf[rows], top_k=1, n_instances=5), cfg,
        PlainMatcher(score),
    )  # fmt: skip
    assert np.array_equal(got.rows, rows)
    assert np.array_equal(got.ids, ranked_ids(ref, 5))
    assert np.array_equal(got.top1_inliers, [r.best.inliers for r in ref])
    # charged: each query's extraction + its pairs (3 instances x <= 2 crops), fake seconds
    assert np.allclose(got.latency_s, 2.0 + got.pairs * 1.0)
    kp = V.keypoint_subset(mem, pool, rows, 2, cm, width=6)
    kref = keypoint_rankings(mem, list(pool[rows]), 2, PlainMatcher(score))
    assert np.array_equal(kp.ids, ranked_ids(kref, 6))
    assert np.array_equal(kp.pairs, [2 * 6] * 3)
    # the query features were computed by the first row: the second is still charged them
    assert np.allclose(kp.latency_s, 2.0 + 12 * 1.0)
    back = V.SubsetRanking.load(got.save(tmp_path / "v.json"))
    for k in ("rows", "ids", "latency_s", "wall_s", "pairs", "top1_inliers"):
        assert np.array_equal(getattr(back, k), getattr(got, k))
