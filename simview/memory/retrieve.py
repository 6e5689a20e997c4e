"""Max-cosine retrieval from the instance memory (SimView §III-C, eqs. 2–3).

For a query feature q = f(query) (L2-normalised) and the stored vectors z_{i,n} of instance i,

    m_i = max_n cos(z_{i,n}, q),        J = argmax_i m_i.

The search is exact and vectorised: the scores q·zᵀ are computed block by block (blocks end on
instance boundaries, since the memory's rows are sorted by instance id), and each block's
per-instance maximum (or mean) is one ``np.maximum.reduceat`` (``np.add.reduceat``) over its
segments; there is no Python loop over instances or vectors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np

from simview.errors import SimViewError
from simview.memory.encoding import EncoderSignature
from simview.memory.store import Memory

if TYPE_CHECKING:
    from simview.models import Encoder

Aggregate = Literal["max", "mean"]

#: Fewest stored rows per matrix product.
BLOCK_ROWS = 16384
#: Scores per block (B × rows): 2**24 float32 = 64 MB.
SIM_BUDGET = 1 << 24
#: Most float16 rows converted to float32 at once (160 MB at d = 1280).
CONVERT_ROWS = 32768
#: Above this many ranked instances per query, best rows come from the blocked scan.
GATHER_INSTANCES = 32
#: Instances re-scored per chunk of queries after the scan.
REFINE_SEGMENTS = 256


@dataclass(frozen=True)
class RankedInstance:
    """One instance in a ranking.

    Attributes:
        instance_id: instance id.
        category: its category.
        score: aggregated cosine similarity (max or mean over its vectors).
        obs_id: obs_id of its best-matching (highest cosine) observation.
        crop: absolute crop path of that observation.
        position: (x, y, z) centroid in metres, None when unknown.
    """

    instance_id: int
    category: str
    score: float
    obs_id: int
    crop: str
    position: tuple[float, float, float] | None


@dataclass(frozen=True)
class ObservationHit:
    """One of the nearest stored observations of a query.

    Attributes:
        obs_id: obs_id in the memory.
        instance_id: its instance.
        score: cosine similarity to the query.
        crop: absolute crop path.
    """

    obs_id: int
    instance_id: int
    score: float
    crop: str


@dataclass(frozen=True)
class Ranking:
    """The answer to one query.

    Attributes:
        instances: instances by decreasing score (ties: increasing instance id).
        observations: the top-k stored observations by decreasing cosine.
    """

    instances: tuple[RankedInstance, ...]
    observations: tuple[ObservationHit, ...]

    @property
    def best(self) -> RankedInstance:
        """The retrieved instance J (eq. 3)."""
        return self.instances[0]


class Searcher(Protocol):
    """An index that answers :func:`retrieve` instead of the scan (``memory.index``: FAISS)."""

    def retrieve(
        self, memory: Memory, q: np.ndarray, *, top_k: int, n_instances: int | None
    ) -> list[Ranking]:
        """Rankings of (B, d) checked, L2-normalised queries (max aggregation)."""
        ...


@dataclass(frozen=True)
class InstanceScores:
    """Raw, unsorted scores of a batch of queries against every instance with vectors.

    Column k belongs to instance ``memory.segment_ids[k]``.

    Attributes:
        scores: (B, K) float32 aggregated score per query and instance (max or mean cosine).
        max_scores: (B, K) float32 max cosine per query and instance (eq. 2; ``scores`` itself
            when aggregating by max).
        best_row: (B, K) int64 memory row of each instance's first highest-cosine vector, or
            None when not asked for.
        sims: (B, N) float32 cosine of every query and stored row, kept when asked for and
            the scan took one block; else None.
    """

    scores: np.ndarray
    max_scores: np.ndarray
    best_row: np.ndarray | None
    sims: np.ndarray | None = None


def _blocks(starts: np.ndarray, n: int, block_rows: int) -> np.ndarray:
    """Block edges (ascending, first 0, last n) that fall on segment starts, ~block_rows apart."""
    targets = np.arange(0, n, max(1, block_rows))
    k = np.searchsorted(starts, targets, side="left")
    edges = np.where(k < len(starts), starts[np.minimum(k, len(starts) - 1)], n)
    return np.unique(np.r_[edges, n])


def _block_rows(memory: Memory, b: int) -> int:
    """Rows per block: the score block holds ~SIM_BUDGET floats; float16 blocks are converted."""
    rows = max(BLOCK_ROWS, SIM_BUDGET // max(b, 1))
    if memory.vectors.dtype != np.float32:
        rows = min(rows, CONVERT_ROWS)
    return rows


def instance_scores(
    memory: Memory,
    queries: np.ndarray,
    *,
    aggregate: Aggregate = "max",
    best_rows: bool = False,
    keep_sims: bool = False,
    block_rows: int | None = None,
) -> InstanceScores:
    """Score a batch of queries against every instance (SimView eq. 2).

    One matrix product per block of stored rows (blocks end on instance boundaries), then one
    ``np.maximum.reduceat`` (and ``np.add.reduceat`` for the mean) over the block's segments.

    Args:
        memory: the instance memory.
        queries: (B, d) float L2-normalised query features (a (d,) vector is one query).
        aggregate: ``"max"`` (the paper's m_i) or ``"mean"`` cosine over an instance's vectors.
        best_rows: also find each instance's best-matching row (costs a few passes over the
            (B, block) scores; :func:`retrieve` only asks for it when ranking many instances).
        keep_sims: keep the (B, N) cosines when they fit in one block (``SIM_BUDGET``).
        block_rows: stored rows per matrix product (default: adapted to B and the dtype).

    Returns:
        :class:`InstanceScores`.
    """
    q = _check_queries(memory, queries)
    if aggregate not in ("max", "mean"):
        raise SimViewError(f"aggregate must be 'max' or 'mean', got {aggregate!r}")
    n, b = len(memory), len(q)
    starts = memory.segment_starts
    lengths = np.diff(np.r_[starts, n])
    n_seg = len(starts)
    mx = np.empty((b, n_seg), np.float32)
    mean = np.empty((b, n_seg), np.float32) if aggregate == "mean" else mx
    best = np.empty((b, n_seg), np.int64) if best_rows else None
    edges = _blocks(starts, n, block_rows or _block_rows(memory, b))
    seg_edges = np.searchsorted(starts, edges)
    for lo, hi, s0, s1 in zip(edges[:-1], edges[1:], seg_edges[:-1], seg_edges[1:], strict=True):
        block = np.asarray(memory.vectors[lo:hi], dtype=np.float32)
        sims = q @ block.T  # (B, hi - lo)
        local = starts[s0:s1] - lo
        segmax = np.maximum.reduceat(sims, local, axis=1)
        mx[:, s0:s1] = segmax
        if aggregate == "mean":
            mean[:, s0:s1] = np.add.reduceat(sims, local, axis=1) / lengths[s0:s1]
        if best is not None:
            is_max = sims >= np.repeat(segmax, lengths[s0:s1], axis=1)
            cols = np.where(is_max, np.arange(hi - lo), hi - lo)
            best[:, s0:s1] = np.minimum.reduceat(cols, local, axis=1) + lo
    kept = sims if keep_sims and len(edges) == 2 else None
    return InstanceScores(mean, mx, best, kept)


def _top_batch(scores: np.ndarray, ids: np.ndarray, k: int) -> np.ndarray:
    """(B, k) column indices of each row's k largest scores, by decreasing score.

    Ties are broken by increasing ``ids`` (n,), exactly: rows with a tie at the k-th place are
    redone one by one.
    """
    b, n = scores.shape
    if k >= n:
        return np.lexsort((np.broadcast_to(ids, scores.shape), -scores), axis=1)
    part = np.argpartition(-scores, k - 1, axis=1)[:, :k]
    ps = np.take_along_axis(scores, part, axis=1)
    order = np.lexsort((ids[part], -ps), axis=1)
    out = np.take_along_axis(part, order, axis=1)
    kth = ps.min(axis=1)
    for r in np.flatnonzero((scores >= kth[:, None]).sum(axis=1) > k):
        cand = np.flatnonzero(scores[r] >= kth[r])
        out[r] = cand[np.lexsort((ids[cand], -scores[r, cand]))][:k]
    return out


def _refine(
    memory: Memory,
    q: np.ndarray,
    sel: np.ndarray | None,
    near: np.ndarray,
    lengths: np.ndarray,
    top_k: int,
    all_sims: np.ndarray | None = None,
) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
    """Re-score the rows of a few instances per query: their best rows and the top-k rows.

    Args:
        memory: the memory.
        q: (b, d) float32 queries.
        sel: (b, t) segments whose best row is wanted, or None.
        near: (b, k) segments holding each query's top-k observations.
        lengths: (K,) rows per segment.
        top_k: observations per query.
        all_sims: (b, N) cosines from the scan, when kept (then nothing is recomputed).

    Returns:
        best rows (b, t) or None, top-k rows (b, k') and their cosines (b, k'), best first.
    """
    segs = np.unique(near if sel is None else np.concatenate([sel.ravel(), near.ravel()]))
    ln = lengths[segs]
    offs = np.cumsum(ln) - ln
    total = int(ln.sum())
    rows = np.arange(total) + np.repeat(memory.segment_starts[segs] - offs, ln)
    if all_sims is not None:
        sims = all_sims[:, rows]
    else:
        sims = q @ np.asarray(memory.vectors[rows], dtype=np.float32).T  # (b, R)
    best = None
    if sel is not None:
        segmax = np.maximum.reduceat(sims, offs, axis=1)
        cols = np.where(sims >= np.repeat(segmax, ln, axis=1), np.arange(total), total)
        first = np.minimum.reduceat(cols, offs, axis=1)  # (b, len(segs))
        best = rows[np.take_along_axis(first, np.searchsorted(segs, sel), axis=1)]
    is_near = np.zeros((len(q), len(segs)), bool)
    np.put_along_axis(is_near, np.searchsorted(segs, near), True, axis=1)
    masked = np.where(is_near[:, np.repeat(np.arange(len(segs)), ln)], sims, -np.inf)
    top = _top_batch(masked, rows, min(top_k, len(memory)))
    return best, rows[top], np.take_along_axis(sims, top, axis=1)


def retrieve(
    memory: Memory,
    queries: np.ndarray,
    *,
    top_k: int = 5,
    aggregate: Aggregate = "max",
    n_instances: int | None = None,
    encoder: Encoder | EncoderSignature | None = None,
    index: Searcher | None = None,
) -> list[Ranking]:
    """Rank the memory's instances for each query (SimView §III-C, eqs. 2–3).

    The k nearest observations are found among the rows of the k instances with the highest
    max cosine (each of the k nearest observations belongs to one of those), so after the
    blocked scan only a few instances' rows are scored again.

    Args:
        memory: the instance memory.
        queries: (B, d) float L2-normalised query features made with the memory's encoder.
        top_k: number of nearest observations per query.
        aggregate: ``"max"`` (paper) or ``"mean"`` cosine over each instance's vectors.
        n_instances: how many ranked instances to return (None = all with vectors).
        encoder: the ``Encoder`` (or :class:`~simview.memory.encoding.EncoderSignature`) that
            made ``queries``; when given, a different encoder than the memory's is refused.
        index: answer from this index instead of the scan (:class:`simview.memory.index.
            VectorIndex`, FAISS, for memories past ~1M vectors; ``aggregate="max"`` only).

    Returns:
        One :class:`Ranking` per query; instances by decreasing score (ties: lower id first).

    Raises:
        SimViewError: on an encoder mismatch or queries of the wrong shape.
    """
    if encoder is not None:
        memory.check_encoder(encoder)
    if top_k < 1:
        raise SimViewError(f"top_k must be >= 1, got {top_k}")
    if n_instances is not None and n_instances < 1:
        raise SimViewError(f"n_instances must be >= 1, got {n_instances}")
    q = _check_queries(memory, queries)
    if index is not None:
        if aggregate != "max":
            raise SimViewError("an index answers aggregate='max' only (eq. 2); drop the index")
        return index.retrieve(memory, q, top_k=top_k, n_instances=n_instances)
    ids = memory.segment_ids
    m = len(ids)
    n_take = m if n_instances is None else min(int(n_instances), m)
    res = instance_scores(
        memory, q, aggregate=aggregate, best_rows=n_take > GATHER_INSTANCES, keep_sims=True
    )
    lengths = np.diff(np.r_[memory.segment_starts, len(memory)])
    sel_all = _top_batch(res.scores, ids, n_take)
    near_all = _top_batch(res.max_scores, ids, min(top_k, m))
    cats = memory.segment_categories
    pos = memory.segment_positions
    out = []
    per_chunk = max(1, REFINE_SEGMENTS // (n_take + near_all.shape[1]))
    for c0 in range(0, len(q), per_chunk):
        c1 = min(c0 + per_chunk, len(q))
        sel_c = sel_all[c0:c1]
        best_c, obs_rows, obs_scores = _refine(
            memory, q[c0:c1], sel_c if res.best_row is None else None, near_all[c0:c1],
            lengths, top_k, None if res.sims is None else res.sims[c0:c1],
        )  # fmt: skip
        if best_c is None:
            assert res.best_row is not None
            best_c = np.take_along_axis(res.best_row[c0:c1], sel_c, axis=1)
        for i in range(c1 - c0):
            out.append(
                _ranking(memory, ids, cats, pos, res.scores[c0 + i], sel_c[i], best_c[i],
                         obs_rows[i], obs_scores[i])
            )  # fmt: skip
    return out


def _ranking(
    memory: Memory,
    ids: np.ndarray,
    cats: np.ndarray,
    pos: np.ndarray,
    s: np.ndarray,
    sel: np.ndarray,
    best_rows: np.ndarray,
    obs_rows: np.ndarray,
    obs_scores: np.ndarray,
) -> Ranking:
    """Records for one query."""
    ranked = tuple(
        RankedInstance(
            instance_id=int(ids[j]),
            category=str(cats[j]),
            score=float(s[j]),
            obs_id=int(memory.obs_id[r]),
            crop=str(memory.crop[r]),
            position=None
            if np.isnan(pos[j, 0])
            else (float(pos[j, 0]), float(pos[j, 1]), float(pos[j, 2])),
        )
        for j, r in zip(sel.tolist(), best_rows.tolist(), strict=True)
    )
    hits = tuple(
        ObservationHit(
            obs_id=int(memory.obs_id[r]),
            instance_id=int(memory.instance_id[r]),
            score=float(sc),
            crop=str(memory.crop[r]),
        )
        for r, sc in zip(obs_rows.tolist(), obs_scores.tolist(), strict=True)
    )
    return Ranking(ranked, hits)


def _check_queries(memory: Memory, queries: np.ndarray) -> np.ndarray:
    q = np.asarray(queries, dtype=np.float32)
    if q.ndim == 1:
        q = q[None, :]
    d = memory.header.dim
    if q.ndim != 2 or q.shape[1] != d:
        raise SimViewError(
            f"queries must be (B, {d}) features of the memory's encoder, got {q.shape}"
        )
    if len(memory) == 0:
        raise SimViewError("the memory is empty")
    if q.size and not np.all(np.isfinite(q)):
        raise SimViewError("queries contain NaN or inf")
    norms = np.linalg.norm(q, axis=1)
    if q.size and not np.all(np.abs(norms - 1.0) < 1e-2):
        raise SimViewError("queries must be L2-normalised (as embed_images returns them)")
    return np.ascontiguousarray(q)
