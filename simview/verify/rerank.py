"""Re-ranking retrieved instances by keypoint verification, and the matching-only baseline.

**Verification** (``simview query --verify``, ``simview navigate --verify``). For a query with
global ranking i₁, i₂, … (by max cosine m_i, SimView eq. 2), the first ``top_n`` instances
(default 5) are verified: the query is matched against each one's ``per_instance`` stored crops
(default 3) with the highest cosine to the query, and the instance's inlier count is the largest
over those crops (:mod:`simview.verify.keypoints`). Then, with ``mode = "combined"`` (default),

    score'_i = m_i + λ · min(inliers_i, cap) / cap        (λ = ``lam`` = 1, cap = 50)

and the verified instances are sorted by decreasing score' (ties: the global order). Because
score' ≥ m_i and the input is sorted by m_i, the verified block stays ahead of the unverified
instances, which keep their global order; with λ = 0 the order is the global one. With
``mode = "inliers"`` the verified block is sorted by decreasing inlier count with the global
order breaking ties. The order changes only through these formulas (tests/verify).

**Matching-only baseline** (``--method keypoints``, like GOAT / Mod-IIN): no embedding; the
query is matched against up to ``per_instance`` views of *every* instance (evenly spaced over the
instance's stored rows, which are ordered by obs_id), and instances are ranked by their largest
inlier count (ties: lower instance id).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from simview.errors import SimViewError
from simview.verify.keypoints import ImageLike, KeypointMatcher, Matcher

log = logging.getLogger(__name__)


class InstanceInfo(Protocol):
    """What verification reads of a stored instance (a memory's ``InstanceRecord``)."""

    @property
    def category(self) -> str:
        """Category name."""

    @property
    def centroid(self) -> tuple[float, float, float] | None:
        """(x, y, z) in metres, None when unknown."""


class Memory(Protocol):
    """What verification reads of a memory; :class:`simview.memory.Memory` is one.

    Verification sits below the memory stage (the memory calls it), so it names the memory's
    columns it uses instead of importing the memory: (N,) ``crop`` paths, ``obs_id`` and
    ``vectors`` rows, the instance segments (``segment_ids``, ``segment_starts``, rows of one
    instance are contiguous) and the ``instances`` table.
    """

    @property
    def vectors(self) -> np.ndarray:
        """(N, d) L2-normalised rows."""

    @property
    def obs_id(self) -> np.ndarray:
        """(N,) int64 observation ids."""

    @property
    def crop(self) -> np.ndarray:
        """(N,) absolute crop paths."""

    @property
    def segment_ids(self) -> np.ndarray:
        """(K,) instance id of each segment."""

    @property
    def segment_starts(self) -> np.ndarray:
        """(K,) first row of each segment."""

    @property
    def instances(self) -> Mapping[int, InstanceInfo]:
        """Instance id to its record."""

    def __len__(self) -> int:
        """Number of rows N."""


MODES = ("combined", "inliers")


@dataclass(frozen=True)
class VerifyConfig:
    """Re-ranking settings (see the module docstring).

    Attributes:
        top_n: instances verified per query (N).
        per_instance: stored crops matched per instance (M).
        lam: weight λ of the inlier term.
        cap: inlier count at which the inlier term saturates.
        mode: ``"combined"`` (score') or ``"inliers"`` (inliers first, global order breaks ties).
    """

    top_n: int = 5
    per_instance: int = 3
    lam: float = 1.0
    cap: int = 50
    mode: str = "combined"

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.top_n < 1:
            raise SimViewError(f"--verify-top must be >= 1, got {self.top_n}")
        if self.per_instance < 1:
            raise SimViewError(f"--verify-views must be >= 1, got {self.per_instance}")
        if self.cap < 1:
            raise SimViewError(f"inlier cap must be >= 1, got {self.cap}")
        if not (self.lam >= 0 and math.isfinite(self.lam)):
            raise SimViewError(f"lambda must be a finite number >= 0, got {self.lam}")
        if self.mode not in MODES:
            raise SimViewError(f"verify mode must be one of {', '.join(MODES)}, got {self.mode!r}")


@dataclass(frozen=True)
class VerifiedInstance:
    """One instance of a verified (or keypoint) ranking.

    Attributes:
        instance_id: instance id.
        category: its category.
        cosine: global score m_i (NaN for the keypoint baseline).
        inliers: largest inlier count over its matched crops (-1 = not verified).
        score: the value the ranking is sorted by (score', inliers, or m_i when not verified).
        obs_id: obs_id of its best crop (most inliers when verified, else highest cosine).
        crop: that crop's path.
        position: (x, y, z) centroid in metres, None when unknown.
    """

    instance_id: int
    category: str
    cosine: float
    inliers: int
    score: float
    obs_id: int
    crop: str
    position: tuple[float, float, float] | None


@dataclass(frozen=True)
class VerifiedRanking:
    """A re-ranked answer to one query (duck-compatible with :class:`~simview.memory.Ranking`).

    Attributes:
        instances: instances best first.
        seconds: wall-clock seconds spent verifying this query (feature extraction + matching).
        pairs: image pairs matched for it.
    """

    instances: tuple[VerifiedInstance, ...]
    seconds: float
    pairs: int

    @property
    def best(self) -> VerifiedInstance:
        """The retrieved instance after verification."""
        return self.instances[0]

    def ids(self) -> list[int]:
        """Instance ids best first."""
        return [r.instance_id for r in self.instances]


def combined_score(cosine: float, inliers: int, lam: float, cap: int) -> float:
    """Score' = cosine + λ · min(inliers, cap) / cap (inliers < 0 count as 0)."""
    return float(cosine) + float(lam) * min(max(int(inliers), 0), int(cap)) / float(cap)


def rerank(
    cosines: Sequence[float], inliers: Sequence[int], cfg: VerifyConfig
) -> tuple[np.ndarray, np.ndarray]:
    """New order of a globally ranked list given the inliers of its first instances.

    Args:
        cosines: (R,) global scores, non-increasing (the retrieval order).
        inliers: (V,) inlier counts of the first V = min(N, R) instances.
        cfg: λ, cap and mode.

    Returns:
        (order (R,) int64 indices into the input, scores (R,) float64 the value each sorted
        entry was ranked by — score' or inliers for verified entries, the cosine otherwise).

    Raises:
        ValueError: when cosines are not sorted or more inliers than instances are given.
    """
    c = np.asarray(cosines, np.float64)
    k = np.asarray(inliers, np.int64)
    if len(k) > len(c):
        raise ValueError("more inlier counts than ranked instances")
    if len(c) > 1 and np.any(np.diff(c) > 1e-9):
        raise ValueError("cosines must be in non-increasing (retrieval) order")
    v = len(k)
    if cfg.mode == "combined":
        key = np.array([combined_score(c[j], k[j], cfg.lam, cfg.cap) for j in range(v)])
    else:
        key = k.astype(np.float64)
    head = np.lexsort((np.arange(v), -key))  # decreasing key, ties by the global order
    order = np.r_[head, np.arange(v, len(c))].astype(np.int64)
    scores = np.r_[key[head], c[v:]]
    return order, scores


def _check_crops(memory: Memory, rows: np.ndarray) -> None:
    for r in rows.tolist():
        c = str(memory.crop[r]) if memory.crop[r] is not None else ""
        if not c:
            raise SimViewError(
                "the memory has no crop paths (needed to verify); re-register the observation "
                "directory with `simview register` so each vector keeps its crop"
            )
        if not Path(c).is_file():
            raise SimViewError(
                f"crop {c} of obs_id {int(memory.obs_id[r])} is missing (needed to verify); "
                "keep the observation directory next to the memory or re-register it"
            )


def check_memory_crops(memory: Memory) -> None:
    """Raise one clear error unless every stored vector has an existing crop file."""
    if len(memory) == 0:
        raise SimViewError("the memory is empty")
    _check_crops(memory, np.arange(len(memory)))


def _segment_rows(memory: Memory) -> dict[int, np.ndarray]:
    starts = memory.segment_starts
    ends = np.r_[starts[1:], len(memory)]
    return {
        int(i): np.arange(s, e)
        for i, s, e in zip(memory.segment_ids.tolist(), starts.tolist(), ends.tolist(), strict=True)
    }


def verify_rankings(
    memory: Memory,
    query_images: Sequence[ImageLike],
    query_features: np.ndarray,
    rankings: Sequence[Any],
    cfg: VerifyConfig | None = None,
    matcher: Matcher | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[VerifiedRanking]:
    """Verify the top-N instances of each global ranking and re-rank them.

    Args:
        memory: the :class:`~simview.memory.Memory` the rankings came from.
        query_images: (B) the query images (paths or RGB arrays), as embedded.
        query_features: (B, d) their L2-normalised features (to pick each instance's M crops).
        rankings: (B) :class:`~simview.memory.Ranking` of ``retrieve`` (instances by cosine).
        cfg: N, M, λ, cap, mode.
        matcher: a :class:`~simview.verify.keypoints.Matcher` (default: a new
            :class:`~simview.verify.keypoints.KeypointMatcher`).
        progress: called with (done, total) after each query.

    Returns:
        One :class:`VerifiedRanking` per query; every instance of the input ranking is kept.

    Raises:
        SimViewError: a memory without crop paths, or lengths that disagree.
    """
    cfg = cfg or VerifyConfig()
    q = np.asarray(query_features, np.float32)
    if q.ndim == 1:
        q = q[None]
    if not (len(query_images) == len(rankings) == len(q)):
        raise SimViewError(
            f"{len(query_images)} query images, {len(q)} features and {len(rankings)} rankings "
            "must agree in number"
        )
    if matcher is None:
        matcher = KeypointMatcher()
    seg = _segment_rows(memory)
    out = []
    for b, (img, rk) in enumerate(zip(query_images, rankings, strict=True)):
        t0 = time.perf_counter()
        ranked = list(rk.instances)
        head = ranked[: cfg.top_n]
        counts: list[int] = []
        best: list[tuple[int, str]] = []
        pairs = 0
        for ri in head:
            rows = seg.get(int(ri.instance_id))
            if rows is None or len(rows) == 0:
                counts.append(0)
                best.append((ri.obs_id, ri.crop))
                continue
            sims = np.asarray(memory.vectors[rows], np.float32) @ q[b]
            pick = rows[np.lexsort((rows, -sims))[: cfg.per_instance]]
            _check_crops(memory, pick)
            n = [matcher.inliers(img, str(memory.crop[r])) for r in pick.tolist()]
            pairs += len(n)
            j = int(np.argmax(n))
            counts.append(int(n[j]))
            best.append((int(memory.obs_id[pick[j]]), str(memory.crop[pick[j]])))
        order, scores = rerank([r.score for r in ranked], counts, cfg)
        inst = []
        for j, s in zip(order.tolist(), scores.tolist(), strict=True):
            ri = ranked[j]
            verified = j < len(counts)
            inst.append(
                VerifiedInstance(
                    instance_id=int(ri.instance_id),
                    category=str(ri.category),
                    cosine=float(ri.score),
                    inliers=counts[j] if verified else -1,
                    score=float(s),
                    obs_id=best[j][0] if verified else int(ri.obs_id),
                    crop=best[j][1] if verified else str(ri.crop),
                    position=ri.position,
                )
            )
        out.append(VerifiedRanking(tuple(inst), time.perf_counter() - t0, pairs))
        if progress is not None:
            progress(b + 1, len(rankings))
    return out


def evenly_spaced(n: int, m: int) -> np.ndarray:
    """Up to ``m`` distinct indices in [0, n) spread evenly (first and last included)."""
    if n <= m:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, m)).astype(np.int64))


def keypoint_rankings(
    memory: Memory,
    query_images: Sequence[ImageLike],
    per_instance: int = 3,
    matcher: Matcher | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[VerifiedRanking]:
    """The matching-only baseline: rank every instance by inliers with the query (no embedding).

    Args:
        memory: the memory (its crops and instance segments; the vectors are not used).
        query_images: (B) query images (paths or RGB arrays).
        per_instance: views matched per instance (evenly spaced over its stored rows).
        matcher: the matcher (default: a new :class:`~simview.verify.keypoints.KeypointMatcher`).
        progress: called with (done, total) after each query.

    Returns:
        One :class:`VerifiedRanking` per query over every instance with stored views, sorted by
        decreasing inlier count (ties: lower instance id); ``cosine`` is NaN.

    Raises:
        SimViewError: a memory without crop paths.
    """
    if per_instance < 1:
        raise SimViewError(f"views per instance must be >= 1, got {per_instance}")
    if matcher is None:
        matcher = KeypointMatcher()
    seg = _segment_rows(memory)
    picks = {i: rows[evenly_spaced(len(rows), per_instance)] for i, rows in seg.items()}
    for rows in picks.values():
        _check_crops(memory, rows)
    ids = np.asarray(sorted(picks), np.int64)
    out = []
    for b, img in enumerate(query_images):
        t0 = time.perf_counter()
        counts = np.zeros(len(ids), np.int64)
        best_row = np.zeros(len(ids), np.int64)
        pairs = 0
        for k, iid in enumerate(ids.tolist()):
            rows = picks[iid]
            n = [matcher.inliers(img, str(memory.crop[r])) for r in rows.tolist()]
            pairs += len(n)
            j = int(np.argmax(n))
            counts[k], best_row[k] = n[j], rows[j]
        order = np.lexsort((ids, -counts))
        inst = []
        for k in order.tolist():
            iid = int(ids[k])
            rec = memory.instances.get(iid)
            r = int(best_row[k])
            inst.append(
                VerifiedInstance(
                    instance_id=iid,
                    category=rec.category if rec is not None else "unknown",
                    cosine=math.nan,
                    inliers=int(counts[k]),
                    score=float(counts[k]),
                    obs_id=int(memory.obs_id[r]),
                    crop=str(memory.crop[r]),
                    position=rec.centroid if rec is not None else None,
                )
            )
        out.append(VerifiedRanking(tuple(inst), time.perf_counter() - t0, pairs))
        if progress is not None:
            progress(b + 1, len(query_images))
    return out


def ranked_ids(rankings: Sequence[Any], width: int) -> np.ndarray:
    """(Q, width) int64 ranked instance ids, -1 padded — the form eval's metrics take."""
    out = np.full((len(rankings), width), -1, np.int64)
    for q, r in enumerate(rankings):
        ids = [int(x.instance_id) for x in r.instances[:width]]
        out[q, : len(ids)] = ids
    return out
