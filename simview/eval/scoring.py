"""Per-home scores: rankings of the query pool, mAP per trial, ARI, verification (SimView §IV-C).

Every function returns a frozen record; :class:`HomeScores` holds one home's numbers, which
:mod:`simview.eval.results` turns into ``results.json``. No torch.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simview.eval.ari import kmeans_ari
from simview.eval.config import AriSettings
from simview.eval.metrics import RetrievalScores, score_rankings
from simview.eval.pool import QueryPool
from simview.eval.verification import SubsetRanking
from simview.memory.context import calibrate, rank_with_context
from simview.memory.retrieve import retrieve
from simview.memory.store import Memory

log = logging.getLogger(__name__)

__all__ = [
    "AriScore",
    "HomeScores",
    "IdenticalSetScores",
    "KeypointWork",
    "MethodScores",
    "ModelRun",
    "PoolRanking",
    "VerifyScores",
    "ari_score",
    "categories",
    "identical_set_scores",
    "rank_pool",
    "score_subset",
    "score_trials",
    "short_of_queries",
]


@dataclass(frozen=True)
class PoolRanking:
    """Rankings of every pool query by one model.

    Attributes:
        ids: (P, R) int64 ranked instance ids (-1 pads).
        crops: (P, R) object str best-matching stored crop of each ranked instance.
    """

    ids: np.ndarray
    crops: np.ndarray


def rank_pool(
    memory: Memory, qfeat: np.ndarray, ranked: int, qctx: np.ndarray | None = None
) -> PoolRanking:
    """Retrieve (SimView eqs. 2–3) for every pool query; keep the first ``ranked`` instances.

    Args:
        memory: the home's memory.
        qfeat: (P, D) float32 query features, pool order.
        ranked: instances kept per query.
        qctx: (P, D) context features of the queries; with a memory holding context features
            the ranking combines both, weight calibrated on the memory (docs/context.md).
    """
    if qctx is not None and memory.context is not None:
        w = calibrate(memory).weight
        cr = rank_with_context(memory, qfeat, qctx, w, ranked)
        crops = np.where(cr.best_row >= 0, memory.crop[np.maximum(cr.best_row, 0)], "")
        return PoolRanking(cr.ids, crops.astype(object))
    res = retrieve(memory, qfeat, top_k=1, n_instances=ranked)
    ids = np.full((len(res), ranked), -1, np.int64)
    crops = np.full((len(res), ranked), "", object)
    for q, r in enumerate(res):
        for j, ri in enumerate(r.instances[:ranked]):
            ids[q, j] = ri.instance_id
            crops[q, j] = ri.crop
    return PoolRanking(ids, crops)


@dataclass(frozen=True)
class ModelRun:
    """One registered model on one home (kept while the home is evaluated).

    Attributes:
        memory: its memory of the home's observations.
        ranking: its ranking of the query pool.
        mem_key: its memory's name under ``work/<home>/memory/``.
    """

    memory: Memory
    ranking: PoolRanking
    mem_key: str


def categories(memory: Memory, pool: QueryPool) -> dict[int, str]:
    """Category of every instance of the memory and of the pool."""
    cats = {int(i): str(r.category) for i, r in memory.instances.items()}
    for i, c in zip(pool.instance_id.tolist(), pool.category.tolist(), strict=True):
        cats.setdefault(int(i), str(c))
    return cats


def short_of_queries(pool: QueryPool, k: int) -> dict[int, int]:
    """Goal instances with fewer than ``k`` pool queries → how many they have."""
    ids, counts = np.unique(pool.instance_id, return_counts=True)
    return {int(i): int(c) for i, c in zip(ids, counts, strict=True) if c < k}


@dataclass(frozen=True)
class IdenticalSetScores:
    """Table II on a home's identical objects: each trial's draw split by its goals.

    Attributes:
        goals: goal instances of the pool that are in an identical set.
        twins: scores of each trial's queries whose goal is in an identical set
            (:func:`simview.eval.twins.identical_sets`).
        others: scores of each trial's other queries (empty when every goal is a twin).
        twins_object, others_object: the same for the object-only ranking when the method's
            ranking also used context features (empty otherwise: its ranking is object only).
    """

    goals: int
    twins: tuple[RetrievalScores, ...]
    others: tuple[RetrievalScores, ...]
    twins_object: tuple[RetrievalScores, ...] = ()
    others_object: tuple[RetrievalScores, ...] = ()


@dataclass(frozen=True)
class MethodScores:
    """One method on one home.

    Attributes:
        trials: scores of each trial's draw.
        latency_s: seconds per query (embedding the pool + retrieving it, per query).
        identical: its scores on the home's identical sets (None: the home has none among
            its goals, or no scene to find them in).
    """

    trials: tuple[RetrievalScores, ...]
    latency_s: float
    identical: IdenticalSetScores | None = None


def identical_set_scores(
    pool: QueryPool,
    draws: Sequence[np.ndarray],
    rankings: Sequence[PoolRanking],
    cats: Mapping[int, str],
    twins: Mapping[int, int],
    object_rankings: Sequence[PoolRanking] | None = None,
) -> IdenticalSetScores | None:
    """Each trial's draw scored on the queries whose goal is in an identical set, and the rest.

    Trial t uses ``rankings[t mod len(rankings)]`` as :func:`score_trials` does;
    ``object_rankings`` (the object-only rankings of a method that ranked with context) are
    scored the same way. None when no goal of the pool is in an identical set.
    """
    in_set = np.isin(pool.instance_id, np.asarray(sorted(twins), np.int64))
    if not in_set.any():
        return None

    def part(rks: Sequence[PoolRanking], want: bool) -> tuple[RetrievalScores, ...]:
        out = []
        for t, d in enumerate(draws):
            sel = d[in_set[d] == want]
            if not len(sel):
                return ()
            out.append(
                score_rankings(pool.instance_id[sel], rks[t % len(rks)].ids[sel], dict(cats))
            )
        return tuple(out)

    obj = object_rankings or ()
    return IdenticalSetScores(
        goals=len(np.unique(pool.instance_id[in_set])),
        twins=part(rankings, True),
        others=part(rankings, False),
        twins_object=part(obj, True) if obj else (),
        others_object=part(obj, False) if obj else (),
    )


def score_trials(
    pool: QueryPool,
    draws: Sequence[np.ndarray],
    rankings: Sequence[PoolRanking],
    cats: Mapping[int, str],
) -> tuple[RetrievalScores, ...]:
    """Scores of each trial; trial t uses ``rankings[t mod len(rankings)]`` (its model)."""
    return tuple(
        score_rankings(pool.instance_id[d], rankings[t % len(rankings)].ids[d], dict(cats))
        for t, d in enumerate(draws)
    )


@dataclass(frozen=True)
class AriScore:
    """ARI of k-means on the two halves of the observations (NaN: k-means impossible)."""

    train: float
    test: float

    def to_json(self) -> dict[str, float]:
        """``{"train", "test"}``."""
        return {"train": self.train, "test": self.test}


def _vectors_by_obs(memory: Memory, obs_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Memory rows of the given obs_ids (source 0): (features (n, d), instance ids (n,))."""
    src_ids = np.asarray(memory.source_obs_id, np.int64)
    pos = {int(o): k for k, o in enumerate(src_ids.tolist())}
    rows = np.asarray([pos[int(o)] for o in obs_ids if int(o) in pos], np.int64)
    return np.asarray(memory.vectors[rows], np.float32), np.asarray(memory.instance_id[rows])


def ari_score(
    memory: Memory, halves: Mapping[str, np.ndarray], cfg: AriSettings, label: str, home: str
) -> AriScore:
    """ARI of ``memory``'s features on each half of the observations (appendix Table III).

    Args:
        memory: the model's memory of all observations.
        halves: obs_ids of the ``"train"`` and ``"test"`` halves.
        cfg: k-means seed and restarts.
        label: names the model in a warning.
        home: names the home in a warning.
    """
    got: dict[str, float] = {}
    for half in ("train", "test"):
        x, y = _vectors_by_obs(memory, halves[half])
        try:
            got[half] = kmeans_ari(x, y, seed=cfg.split_seed, n_init=cfg.n_init)
        except ValueError as e:
            log.warning("ARI %s %s on %s: %s", label, half, home, e)
            got[half] = float("nan")
    return AriScore(got["train"], got["test"])


@dataclass(frozen=True)
class VerifyScores:
    """A verification row on one home's verification subset.

    Attributes:
        scores: the row's scores.
        baseline: the embedding-only scores of its base model on the same queries.
        latency_s: seconds per query (embedding + verification, or keypoints only).
        details: work per query (``results.json`` ``details``).
    """

    scores: RetrievalScores
    baseline: RetrievalScores
    latency_s: float
    details: dict[str, Any]


def score_subset(
    res: SubsetRanking,
    baseline: PoolRanking,
    pool: QueryPool,
    cats: Mapping[int, str],
    base_latency_s: float,
) -> VerifyScores:
    """Score a verification row's rankings of the subset ``res.rows`` beside its base model's.

    Args:
        res: the row's rankings of the subset.
        baseline: the base model's ranking of the whole pool.
        pool: the query pool.
        cats: instance categories.
        base_latency_s: seconds per query charged on top of the row's own (0 for keypoints).
    """
    sub = res.rows
    true = pool.instance_id[sub]
    return VerifyScores(
        scores=score_rankings(true, res.ids, dict(cats)),
        baseline=score_rankings(true, baseline.ids[sub], dict(cats)),
        latency_s=base_latency_s + float(np.mean(res.latency_s)),
        details={
            "queries": len(sub),
            "pairs_per_query": float(np.mean(res.pairs)),
            "wall_ms_per_query": float(np.mean(res.wall_s) * 1000.0),
            "charged_ms_per_query": float(np.mean(res.latency_s) * 1000.0),
            "top1_inliers_median": float(np.median(res.top1_inliers)),
        },
    )


@dataclass(frozen=True)
class KeypointWork:
    """The keypoint work of one home's verification (stored-crop features, pairs)."""

    stored_crops_described: int
    features_extracted: int
    feature_seconds: float
    pairs_matched: int
    match_seconds: float
    ransac_seconds: float

    def to_json(self) -> dict[str, Any]:
        """The ``results.json`` ``verification.keypoint_work`` entry of the home."""
        return {
            "stored_crops_described": self.stored_crops_described,
            "features_extracted": self.features_extracted,
            "feature_seconds": self.feature_seconds,
            "pairs_matched": self.pairs_matched,
            "match_seconds": self.match_seconds,
            "ransac_seconds": self.ransac_seconds,
        }


@dataclass(frozen=True)
class HomeScores:
    """Every number of one home.

    Attributes:
        home: the home's name.
        short: goal instances with fewer pool queries than K → how many they have.
        methods: method key → its scores (methods run on this home).
        ari: ARI row label → its score.
        verify: verification row key → its scores.
        keypoint_work: the verification's keypoint work (None: no verification).
        episodes_dir: the home's navigation episodes (None: no navigation).
        nav_runs: navigation method key → its ``simview navigate`` run directory.
    """

    home: str
    short: Mapping[int, int]
    methods: Mapping[str, MethodScores]
    ari: Mapping[str, AriScore]
    verify: Mapping[str, VerifyScores] = field(default_factory=dict)
    keypoint_work: KeypointWork | None = None
    episodes_dir: Path | None = None
    nav_runs: Mapping[str, Path] = field(default_factory=dict)
