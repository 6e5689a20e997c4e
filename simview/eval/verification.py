"""Verification rows of the evaluation: keypoint re-ranking and the matching-only baseline.

The methods table of ``simview evaluate --verify`` gains, per home, on a seeded subset of the
query pool (``verify_queries_per_instance`` queries per goal instance, the same subset for every
verified row and for the embedding-only numbers printed beside them):

- ``<model> + verification``: the model's max-cosine ranking re-ranked by
  :func:`simview.verify.rerank.verify_rankings` (top N = 5 instances × M = 3 crops,
  score' = cos + λ·min(inliers, cap)/cap);
- ``keypoints (GOAT/Mod-IIN-style)``: :func:`simview.verify.rerank.keypoint_rankings`, every
  instance's M evenly spaced views ranked by inliers, no embedding.

**Latency.** :class:`ChargedMatcher` charges each query the measured wall-clock of its own work:
decoding and describing the query image, and LightGlue + RANSAC for each of its pairs. Features
of *stored* crops are not charged: like the memory's vectors they are computed once per memory
(here on first use, cached on disk under ``work/keypoint-features``) and their total time is
reported separately. Each feature set and each pair is computed once per home and its measured
time is charged to every query (and every row) that uses it, so the numbers do not depend on the
order in which rows are run or on what the cache already held. A verification row's latency adds
the model's embedding + retrieval time per query. No torch at import time.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simview.io import atomic_write
from simview.memory.retrieve import retrieve
from simview.memory.store import Memory
from simview.verify.keypoints import Features, ImageLike, KeypointMatcher, load_rgb
from simview.verify.rerank import (
    VerifiedRanking,
    VerifyConfig,
    check_memory_crops,
    keypoint_rankings,
    ranked_ids,
    verify_rankings,
)

__all__ = ["ChargedMatcher", "SubsetRanking", "keypoint_subset", "verify_subset"]

#: The clock every charged interval is read from (wall-clock seconds).
_clock = time.perf_counter


class ChargedMatcher:
    """A :class:`~simview.verify.keypoints.Matcher` that accounts query-side time.

    Args:
        matcher: the underlying :class:`~simview.verify.keypoints.KeypointMatcher` (its feature
            cache, in memory and on disk, serves the stored crops).
    """

    def __init__(self, matcher: KeypointMatcher) -> None:
        self.m = matcher
        self._query: dict[str, tuple[Features, float]] = {}
        self._pairs: dict[tuple[str, str], tuple[int, float]] = {}
        self._charged: set[str] = set()
        self.charged_s = 0.0
        self.stored_s = 0.0
        self.stored: set[str] = set()

    def query_features(self, query: ImageLike) -> tuple[Features, float]:
        """Features of a query image and the seconds their extraction took (measured once)."""
        key = str(query)
        hit = self._query.get(key)
        if hit is None:
            t0 = _clock()
            f = self.m.features(load_rgb(query))  # an array: never read from a cache
            hit = self._query[key] = (f, _clock() - t0)
        return hit

    def inliers(self, query: ImageLike, crop: ImageLike) -> int:
        """Inliers of (query, stored crop); charges the query's extraction once and the pair."""
        fq, tq = self.query_features(query)
        q = str(query)
        if q not in self._charged:
            self._charged.add(q)
            self.charged_s += tq
        t0 = _clock()
        fc = self.m.features(crop)
        self.stored_s += _clock() - t0
        self.stored.add(str(crop))
        key = (q, str(crop))
        hit = self._pairs.get(key)
        if hit is None:
            t0 = _clock()
            n = int(self.m.match(fq, fc).inliers)
            hit = self._pairs[key] = (n, _clock() - t0)
        self.charged_s += hit[1]
        return hit[0]

    def take(self) -> float:
        """Seconds charged since the last call (one query's latency); starts the next query."""
        s, self.charged_s = self.charged_s, 0.0
        self._charged.clear()
        return s


@dataclass(frozen=True)
class SubsetRanking:
    """A verified (or keypoint) ranking of a query subset.

    Attributes:
        rows: (S,) int64 query-pool rows.
        ids: (S, R) int64 ranked instance ids (-1 pads).
        latency_s: (S,) charged seconds per query (see the module docstring).
        wall_s: (S,) wall-clock seconds of each query as ``verify_rankings`` timed it (includes
            stored-crop features seen for the first time).
        pairs: (S,) image pairs matched per query.
        top1_inliers: (S,) inliers of each query's top-1 instance.
    """

    rows: np.ndarray
    ids: np.ndarray
    latency_s: np.ndarray
    wall_s: np.ndarray
    pairs: np.ndarray
    top1_inliers: np.ndarray

    def save(self, path: Path) -> Path:
        """Write as JSON (atomically)."""
        doc = {k: np.asarray(getattr(self, k)).tolist() for k in self.__dataclass_fields__}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return atomic_write(path, json.dumps(doc) + "\n")

    @classmethod
    def load(cls, path: Path) -> SubsetRanking:
        """Read what :meth:`save` wrote."""
        d = json.loads(Path(path).read_text())
        return cls(
            rows=np.asarray(d["rows"], np.int64),
            ids=np.asarray(d["ids"], np.int64).reshape(len(d["rows"]), -1),
            latency_s=np.asarray(d["latency_s"], np.float64),
            wall_s=np.asarray(d["wall_s"], np.float64),
            pairs=np.asarray(d["pairs"], np.int64),
            top1_inliers=np.asarray(d["top1_inliers"], np.int64),
        )


def _charge(
    matcher: ChargedMatcher,
    charged: list[float],
    progress: Callable[[int, int], None] | None,
) -> Callable[[int, int], None]:
    """A progress callback that closes each query's charged seconds."""

    def f(done: int, total: int) -> None:
        charged.append(matcher.take())
        if progress is not None:
            progress(done, total)

    return f


def _collect(
    rows: np.ndarray, res: Sequence[VerifiedRanking], charged: list[float], width: int
) -> SubsetRanking:
    return SubsetRanking(
        rows=np.asarray(rows, np.int64),
        ids=ranked_ids(res, width),
        latency_s=np.asarray(charged, np.float64),
        wall_s=np.asarray([r.seconds for r in res], np.float64),
        pairs=np.asarray([r.pairs for r in res], np.int64),
        top1_inliers=np.asarray([r.best.inliers if r.instances else -1 for r in res], np.int64),
    )


def verify_subset(
    memory: Memory,
    crops: Sequence[str],
    qfeat: np.ndarray,
    rows: np.ndarray,
    cfg: VerifyConfig,
    matcher: ChargedMatcher,
    width: int,
    progress: Callable[[int, int], None] | None = None,
) -> SubsetRanking:
    """Re-rank the max-cosine rankings of the pool rows ``rows`` by keypoint verification.

    Args:
        memory: the model's :class:`~simview.memory.Memory`.
        crops: (P,) the pool's query crops (absolute paths).
        qfeat: (P, d) their features by the memory's encoder.
        rows: (S,) pool rows to verify.
        cfg: :class:`~simview.verify.rerank.VerifyConfig`.
        matcher: the home's :class:`ChargedMatcher`.
        width: ranked instances kept per query.
        progress: called with (done, total) after each query.

    Returns:
        :class:`SubsetRanking` (latency: verification only; add the embedding time).
    """
    check_memory_crops(memory)
    rows = np.asarray(rows, np.int64)
    q = np.asarray(qfeat, np.float32)[rows]
    imgs = [str(crops[r]) for r in rows.tolist()]
    res = retrieve(memory, q, top_k=1, n_instances=max(width, cfg.top_n))
    charged: list[float] = []
    matcher.take()
    ver = verify_rankings(
        memory, imgs, q, res, cfg, matcher, progress=_charge(matcher, charged, progress)
    )
    return _collect(rows, ver, charged, width)


def keypoint_subset(
    memory: Memory,
    crops: Sequence[str],
    rows: np.ndarray,
    per_instance: int,
    matcher: ChargedMatcher,
    width: int,
    progress: Callable[[int, int], None] | None = None,
) -> SubsetRanking:
    """The matching-only baseline on the pool rows ``rows`` (every instance, by inliers).

    Args:
        memory: a memory of the home's observations (its crops and instance segments).
        crops: (P,) the pool's query crops.
        rows: (S,) pool rows.
        per_instance: views matched per instance.
        matcher: the home's :class:`ChargedMatcher`.
        width: ranked instances kept per query.
        progress: called with (done, total) after each query.

    Returns:
        :class:`SubsetRanking` (latency: matching only, no embedding).
    """
    rows = np.asarray(rows, np.int64)
    imgs = [str(crops[r]) for r in rows.tolist()]
    charged: list[float] = []
    matcher.take()
    res = keypoint_rankings(
        memory, imgs, per_instance, matcher, progress=_charge(matcher, charged, progress)
    )
    return _collect(rows, res, charged, width)
