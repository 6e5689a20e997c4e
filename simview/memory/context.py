"""Retrieval from object and context features: telling identical objects apart.

A memory registered from observations with context crops (``simview explore --context``,
:mod:`simview.observe.context`) holds, for every stored view n of instance i, the object feature
z_{i,n} (the square crop, as in SimView §III-A-3) and the context feature c_{i,n} (the context
crop of the same box). A query gives an object feature q and a context feature q_c (its crop
and the context crop around the same box of the photo). Each view is scored by

    s_{i,n} = (1 - w) cos(z_{i,n}, q) + w cos(r_{i,n}, r_q),

where r is the *residual* context feature: the context feature with its component along the
same view's object feature removed, ``r = normalise(c - (c·z) z)`` (what the surroundings say
beyond the object itself, which fills the middle of every context crop),

and each instance by its best view, ``m_i = max_n s_{i,n}`` (max over views, as eq. 2);
``w = 0`` is the paper's retrieval. Combining per view keeps the object and its surroundings
from the same picture, so a twin whose own crop matches but whose surroundings do not scores
lower than the right one.

The weight is calibrated on the memory itself, without any query label (:func:`calibrate`):
held-out memory views act as pseudo-queries (their instance id is the pseudo-label the memory
already has); every view of the same instance taken from within ``exclude_m`` metres of the
held-out view's camera is left out of its search, so the right answer must come from somewhere
else, as a person's photo would; the weight on a grid with the best mean reciprocal rank of the
true instance wins (ties: the smaller weight). A tie between the true instance and another
counts as half a place (the expected rank under a random tie-break), so exact twins do not
look solved at ``w = 0``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simview.errors import SimViewError
from simview.memory.retrieve import ObservationHit, RankedInstance, Ranking
from simview.memory.store import Memory
from simview.observe.context import context_crop
from simview.observe.crops import crop_square, square_box
from simview.observe.table import read_observations

log = logging.getLogger(__name__)

__all__ = [
    "WEIGHTS",
    "Calibration",
    "ContextRanking",
    "calibrate",
    "context_scores",
    "photo_views",
    "query_context_crops",
    "rank_with_context",
    "residual",
    "retrieve_with_context",
]

#: Context weights tried by :func:`calibrate`.
WEIGHTS = tuple(round(0.1 * k, 1) for k in range(11))
#: Queries scored per matrix product.
_CHUNK = 256


@dataclass(frozen=True)
class ContextRanking:
    """Rankings of a batch of queries by combined object and context scores.

    Attributes:
        ids: (P, R) int64 instance ids by decreasing score (ties: increasing id).
        scores: (P, R) float32 their scores ``m_i``.
        best_row: (P, R) int64 memory row of each ranked instance's best view.
    """

    ids: np.ndarray
    scores: np.ndarray
    best_row: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """The fitted context weight and how each weight did on the held-out memory views.

    Attributes:
        weight: the chosen w.
        weights: the weights tried.
        mrr: (len(weights),) mean reciprocal rank of the true instance per weight.
        top1: (len(weights),) top-1 accuracy per weight.
        queries: pseudo-queries used.
        exclude_m: views of the true instance within this distance of the pseudo-query's camera
            were left out of its search.
    """

    weight: float
    weights: tuple[float, ...]
    mrr: tuple[float, ...]
    top1: tuple[float, ...]
    queries: int
    exclude_m: float
    within: str = "category"

    def to_json(self) -> dict[str, object]:
        """JSON-compatible dict."""
        return {
            "weight": self.weight,
            "weights": list(self.weights),
            "mrr": [round(v, 4) for v in self.mrr],
            "top1": [round(v, 4) for v in self.top1],
            "queries": self.queries,
            "exclude_m": self.exclude_m,
            "within": self.within,
        }


def _need_context(memory: Memory) -> np.ndarray:
    if memory.context is None:
        raise SimViewError(
            "this memory has no context features; explore with `simview explore --context` "
            "and register again"
        )
    return memory.context


def residual(ctx: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """(N, d) context features minus their component along the object features, L2-normalised.

    A row whose context is (almost) its object feature gives a zero row (it says nothing).
    """
    c = np.asarray(ctx, np.float32)
    z = np.asarray(obj, np.float32)
    r = c - np.sum(c * z, axis=1, keepdims=True) * z
    n = np.linalg.norm(r, axis=1, keepdims=True)
    return np.where(n > 1e-4, r / np.maximum(n, 1e-12), 0.0).astype(np.float32)


def _segment_max(s: np.ndarray, starts: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-segment max of (B, N) scores and the first column holding it."""
    m = np.maximum.reduceat(s, starts, axis=1)
    counts = np.diff(np.append(starts, n))
    hit = s >= np.repeat(m, counts, axis=1)
    cols = np.where(hit, n - np.arange(n)[None, :], 0)
    first = n - np.maximum.reduceat(cols, starts, axis=1)
    return m, first.astype(np.int64)


def context_scores(
    memory: Memory,
    q_obj: np.ndarray,
    q_ctx: np.ndarray,
    weight: float,
    *,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Combined score of every query and instance with vectors (see the module docstring).

    Args:
        memory: a memory with context features.
        q_obj: (B, d) L2-normalised object features of the queries.
        q_ctx: (B, d) L2-normalised context features of the same queries.
        weight: w in [0, 1].
        mask: optional (B, N) bool, True for stored rows a query must not see.

    Returns:
        ``(scores, best_row)``: (B, K) float32 ``m_i`` per query and segment (column k is
        instance ``memory.segment_ids[k]``; -inf when every row of it is masked) and (B, K)
        int64 memory row of each one's best view.

    Raises:
        SimViewError: a memory without context, mismatched shapes or a weight outside [0, 1].
    """
    ctx = _need_context(memory)
    if not 0.0 <= weight <= 1.0:
        raise SimViewError(f"context weight must be in [0, 1], got {weight}")
    q_obj = np.asarray(q_obj, np.float32)
    q_ctx = np.asarray(q_ctx, np.float32)
    d = memory.header.dim
    if q_obj.ndim != 2 or q_obj.shape[1] != d or q_ctx.shape != q_obj.shape:
        raise SimViewError(
            f"query features must be two (B, {d}) arrays, got {q_obj.shape} and {q_ctx.shape}"
        )
    n = len(memory)
    starts = memory.segment_starts
    vec = np.asarray(memory.vectors, np.float32)
    cv = residual(ctx, vec)
    q_ctx = residual(q_ctx, q_obj)
    scores = np.empty((len(q_obj), len(starts)), np.float32)
    best = np.empty((len(q_obj), len(starts)), np.int64)
    for a in range(0, len(q_obj), _CHUNK):
        b = min(a + _CHUNK, len(q_obj))
        s = (1.0 - weight) * (q_obj[a:b] @ vec.T) + weight * (q_ctx[a:b] @ cv.T)
        if mask is not None:
            s[mask[a:b]] = -np.inf
        scores[a:b], best[a:b] = _segment_max(s, starts, n)
    return scores, best


def rank_with_context(
    memory: Memory, q_obj: np.ndarray, q_ctx: np.ndarray, weight: float, ranked: int
) -> ContextRanking:
    """The first ``ranked`` instances of each query by combined score (ties: smaller id first).

    Args as :func:`context_scores`; ``ranked`` >= 1 instances kept (fewer when the memory has
    fewer; the rest is padded with id -1, score -inf, row -1).
    """
    scores, best = context_scores(memory, q_obj, q_ctx, weight)
    ids = memory.segment_ids.astype(np.int64)
    k = min(ranked, len(ids))
    order = np.lexsort((np.broadcast_to(ids, scores.shape), -scores), axis=1)[:, :k]
    out_ids = np.full((len(scores), ranked), -1, np.int64)
    out_sc = np.full((len(scores), ranked), -np.inf, np.float32)
    out_row = np.full((len(scores), ranked), -1, np.int64)
    out_ids[:, :k] = ids[order]
    out_sc[:, :k] = np.take_along_axis(scores, order, axis=1)
    out_row[:, :k] = np.take_along_axis(best, order, axis=1)
    return ContextRanking(out_ids, out_sc, out_row)


def _camera_xz(memory: Memory) -> np.ndarray:
    """(N, 2) camera (x, z) of every memory row, from its source observation table."""
    xz = np.full((len(memory), 2), np.nan)
    for si, src in enumerate(memory.header.sources):
        rows = np.flatnonzero(memory.source == si)
        if not len(rows):
            continue
        t = read_observations(Path(src.path), columns=("obs_id", "pos_x", "pos_z"))
        obs = t.array("obs_id", np.int64).tolist()
        px, pz = t.array("pos_x", np.float64).tolist(), t.array("pos_z", np.float64).tolist()
        pos = {o: (x, z) for o, x, z in zip(obs, px, pz, strict=True)}
        for r in rows:
            p = pos.get(int(memory.source_obs_id[r]))
            if p is not None:
                xz[r] = p
    return xz


def calibrate(
    memory: Memory,
    *,
    weights: Sequence[float] = WEIGHTS,
    per_instance: int = 8,
    exclude_m: float = 1.0,
    seed: int = 0,
    camera_xz: np.ndarray | None = None,
    within: str = "category",
) -> Calibration:
    """Fit the context weight on held-out memory views (no query labels; module docstring).

    Args:
        memory: a memory with context features.
        weights: weights tried, each in [0, 1].
        per_instance: pseudo-queries drawn per instance (seeded).
        exclude_m: leave out the true instance's views within this distance (metres, on the
            floor plane) of the pseudo-query's camera; 0 leaves out only the view itself.
        seed: seed of the draw.
        camera_xz: (N, 2) camera positions of the memory's rows; read from the source
            observation tables when None.
        within: ``"category"`` (default) ranks each pseudo-query's instance among the instances
            of its own category only (telling those apart is the context's job; pseudo-queries
            of a category with one instance are left out); ``"all"`` among every instance.

    Raises:
        SimViewError: a memory without context, fewer than two instances, or nothing to
            calibrate on.
    """
    _need_context(memory)
    if len(memory.segment_ids) < 2:
        raise SimViewError("calibrating the context weight needs a memory of two instances")
    xz = _camera_xz(memory) if camera_xz is None else np.asarray(camera_xz, float)
    rng = np.random.default_rng(seed)
    n = len(memory)
    ends = np.append(memory.segment_starts[1:], n)
    picks = []
    for a, b in zip(memory.segment_starts.tolist(), ends.tolist(), strict=True):
        rows = np.arange(a, b)
        if len(rows) > per_instance:
            rows = np.sort(rng.choice(rows, per_instance, replace=False))
        picks.append(rows)
    q = np.concatenate(picks)
    inst = memory.instance_id
    same = inst[q][:, None] == inst[None, :]
    dist = np.linalg.norm(xz[q][:, None, :] - xz[None, :, :], axis=2)
    near = np.where(np.isnan(dist), False, dist <= exclude_m)
    mask = same & near
    mask[np.arange(len(q)), q] = True
    # a pseudo-query whose instance has no view left tells nothing
    keep = ~np.all(mask | ~same, axis=1)
    q, mask = q[keep], mask[keep]
    if not len(q):
        raise SimViewError("no held-out view has another view of its instance to find")
    true_col = np.searchsorted(memory.segment_ids, inst[q])
    if within not in ("category", "all"):
        raise SimViewError(f"within must be 'category' or 'all', got {within!r}")
    other = np.zeros((len(q), len(memory.segment_ids)), bool)
    if within == "category":
        cats = memory.segment_categories
        other = cats[None, :] != cats[true_col][:, None]
        rivals = (~other).sum(axis=1) > 1
        q, mask, true_col, other = q[rivals], mask[rivals], true_col[rivals], other[rivals]
        if not len(q):
            raise SimViewError("no category of the memory has two instances to tell apart")
    vec = np.asarray(memory.vectors, np.float32)
    ctx = np.asarray(memory.context, np.float32)
    mrr, top1 = [], []
    for w in weights:
        s, _ = context_scores(memory, vec[q], ctx[q], float(w), mask=mask)
        s[other] = -np.inf
        t = s[np.arange(len(q)), true_col][:, None]
        # expected rank when ties are broken at random (twins tie exactly at w = 0)
        rank = 1 + (s > t).sum(axis=1) + 0.5 * ((s == t).sum(axis=1) - 1)
        mrr.append(float(np.mean(1.0 / rank)))
        top1.append(float(np.mean(rank == 1)))
    best = int(np.argmax(np.asarray(mrr)))  # first of the best: the smallest weight
    cal = Calibration(
        float(weights[best]),
        tuple(float(w) for w in weights),
        tuple(mrr),
        tuple(top1),
        len(q),
        exclude_m,
        within,
    )
    log.info("context weight %.2f (MRR %.3f vs %.3f at w=0)", cal.weight, mrr[best], mrr[0])
    return cal


def query_context_crops(
    images: Sequence[np.ndarray], boxes: Sequence[tuple[int, int, int, int]], factor: float
) -> list[np.ndarray]:
    """Context crops of query photos around known object boxes (same rule as the memory's).

    Args:
        images: (H, W, 3) uint8 photos.
        boxes: the object's tight box (x0, y0, x1, y1) in each photo.
        factor: the memory's ``header.context_factor``.

    Returns:
        One square uint8 context crop per photo.
    """
    if len(images) != len(boxes):
        raise SimViewError(f"{len(images)} photos but {len(boxes)} boxes")
    out = []
    for im, b in zip(images, boxes, strict=True):
        x0, y0, x1, y1 = (int(v) for v in b)
        out.append(context_crop(im, (x0, y0, x1, y1), factor))
    return out


def photo_views(
    images: Sequence[np.ndarray], boxes: Sequence[tuple[int, int, int, int]], factor: float
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The square object crop and the context crop of each photo around its object's box.

    Cut as the memory's were (:func:`simview.observe.crops.crop_square` of the square box, and
    :func:`simview.observe.context.context_crop`), so a whole photo with a known (or detected)
    box is queried the same way as the stored observations.
    """
    ctx = query_context_crops(images, boxes, factor)
    obj = []
    for im, b in zip(images, boxes, strict=True):
        x0, y0, x1, y1 = (int(v) for v in b)
        obj.append(crop_square(im, square_box((x0, y0, x1, y1))))
    return obj, ctx


def retrieve_with_context(
    memory: Memory,
    q_obj: np.ndarray,
    q_ctx: np.ndarray,
    weight: float,
    *,
    top_k: int = 5,
    n_instances: int | None = None,
) -> list[Ranking]:
    """:func:`simview.memory.retrieve.retrieve`'s records, ranked by the combined score.

    Instances by decreasing ``m_i`` (ties: lower id first), each with its best view's obs_id
    and crop; ``observations`` are the ``top_k`` stored views with the highest combined score.
    """
    if top_k < 1:
        raise SimViewError(f"top_k must be >= 1, got {top_k}")
    k = len(memory.segment_ids) if n_instances is None else max(1, int(n_instances))
    r = rank_with_context(memory, q_obj, q_ctx, weight, ranked=k)
    cats = dict(zip(memory.segment_ids.tolist(), memory.segment_categories.tolist(), strict=True))
    pos = dict(zip(memory.segment_ids.tolist(), memory.segment_positions.tolist(), strict=True))
    vec = np.asarray(memory.vectors, np.float32)
    cv = residual(np.asarray(memory.context), vec)
    q_res = residual(q_ctx, q_obj)
    out = []
    for i in range(len(r.ids)):
        ranked = []
        for iid, sc, row in zip(r.ids[i], r.scores[i], r.best_row[i], strict=True):
            if iid < 0:
                break
            p = pos[int(iid)]
            ranked.append(
                RankedInstance(
                    int(iid),
                    str(cats[int(iid)]),
                    float(sc),
                    int(memory.obs_id[row]),
                    str(memory.crop[row]),
                    None if np.isnan(p[0]) else (float(p[0]), float(p[1]), float(p[2])),
                )
            )
        rows = (1.0 - weight) * (vec @ q_obj[i]) + weight * (cv @ q_res[i])
        near = np.argsort(-rows, kind="stable")[:top_k]
        hits = tuple(
            ObservationHit(
                int(memory.obs_id[j]), int(memory.instance_id[j]), float(rows[j]),
                str(memory.crop[j]),
            )
            for j in near
        )  # fmt: skip
        out.append(Ranking(tuple(ranked), hits))
    return out
