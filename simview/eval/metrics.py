"""Retrieval metrics of the paper's protocol (SimView §IV-C, Tables I–III). No torch.

Every function takes plain arrays:

- ``true_ids`` (Q,) int: the instance each query image shows;
- ``ranked`` (Q, R) int: per query, instance ids ranked best first (as ``retrieve`` returns them);
  ``-1`` pads rows that have fewer than R instances;
- ``categories``: instance id → category name, for every id that can appear in either array.

The paper's mAP: for each goal instance there are K query images; a query scores 1 when the
top-1 retrieved instance is its instance, else 0; an instance's AP is the mean over its K
queries; mAP is the mean of the APs over instances. Top-k accuracy and the error shares are
fractions of queries.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "ErrorShares",
    "RetrievalScores",
    "adjusted_rand_index",
    "average_precision_per_instance",
    "contingency_table",
    "error_shares",
    "mean_average_precision",
    "mean_std",
    "sample_queries",
    "score_rankings",
    "top_k_accuracy",
]


def _check(true_ids: np.ndarray, ranked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(true_ids)
    r = np.asarray(ranked)
    if r.ndim == 1:
        r = r[:, None]
    if t.ndim != 1 or r.ndim != 2 or len(t) != len(r):
        raise ValueError(f"true_ids must be (Q,) and ranked (Q, R); got {t.shape} and {r.shape}")
    if len(t) == 0:
        raise ValueError("no queries to score")
    if r.shape[1] == 0:
        raise ValueError("ranked has no columns (R = 0)")
    return t.astype(np.int64), r.astype(np.int64)


def average_precision_per_instance(true_ids: np.ndarray, ranked: np.ndarray) -> dict[int, float]:
    """Per-instance AP of the paper (§IV-C): the share of its queries answered by itself at top-1.

    Args:
        true_ids: (Q,) instance id shown by each query.
        ranked: (Q, R) ranked instance ids per query (only column 0 is used).

    Returns:
        instance id → AP in [0, 1], for every id in ``true_ids``.
    """
    t, r = _check(true_ids, ranked)
    hit = (r[:, 0] == t).astype(np.float64)
    return {int(i): float(hit[t == i].mean()) for i in np.unique(t)}


def mean_average_precision(true_ids: np.ndarray, ranked: np.ndarray) -> float:
    """MAP of the paper (§IV-C): the mean over instances of :func:`average_precision_per_instance`.

    Args:
        true_ids: (Q,) instance id shown by each query.
        ranked: (Q, R) ranked instance ids per query.

    Returns:
        mAP in [0, 1]. Every instance weighs the same, however many queries it has.
    """
    ap = average_precision_per_instance(true_ids, ranked)
    return float(np.mean(list(ap.values())))


def top_k_accuracy(true_ids: np.ndarray, ranked: np.ndarray, k: int) -> float:
    """Fraction of queries whose instance is among the first ``k`` ranked instances.

    Args:
        true_ids: (Q,) instance ids.
        ranked: (Q, R) ranked ids; when R < k all R columns are used.
        k: cut-off, ≥ 1.

    Returns:
        Accuracy in [0, 1].
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    t, r = _check(true_ids, ranked)
    return float((r[:, :k] == t[:, None]).any(axis=1).mean())


@dataclass(frozen=True)
class ErrorShares:
    """Where the top-1 answers went (paper Table II); the three shares sum to 1.

    Attributes:
        correct: fraction of queries whose top-1 is their own instance.
        same_category: fraction whose top-1 is another instance of the same category.
        other_category: fraction whose top-1 is an instance of another category.
    """

    correct: float
    same_category: float
    other_category: float


def error_shares(
    true_ids: np.ndarray, ranked: np.ndarray, categories: Mapping[int, str]
) -> ErrorShares:
    """Split the top-1 answers into correct / same category / other category (Table II).

    Args:
        true_ids: (Q,) instance ids.
        ranked: (Q, R) ranked ids; column 0 is the answer. A row without an answer (-1)
            counts as another category.
        categories: instance id → category for every id in ``true_ids`` and ``ranked[:, 0]``.

    Returns:
        :class:`ErrorShares` with fractions of the Q queries.

    Raises:
        KeyError: an id has no category.
    """
    t, r = _check(true_ids, ranked)
    top = r[:, 0]
    correct = top == t
    same = np.zeros(len(t), bool)
    for q in np.flatnonzero(~correct):
        if top[q] < 0:
            continue
        same[q] = categories[int(top[q])] == categories[int(t[q])]
    n = float(len(t))
    c, s = correct.sum() / n, same.sum() / n
    return ErrorShares(correct=float(c), same_category=float(s), other_category=float(1.0 - c - s))


@dataclass(frozen=True)
class RetrievalScores:
    """All the numbers one set of queries gives (one method, one home, one trial).

    Attributes:
        map: the paper's mAP (§IV-C).
        top_k: k → top-k accuracy (fraction of queries).
        errors: :class:`ErrorShares` of the top-1 answers.
        n_queries: Q.
        n_instances: number of goal instances queried.
        ap: instance id → AP.
    """

    map: float
    top_k: dict[int, float]
    errors: ErrorShares
    n_queries: int
    n_instances: int
    ap: dict[int, float]


def score_rankings(
    true_ids: np.ndarray,
    ranked: np.ndarray,
    categories: Mapping[int, str],
    ks: Sequence[int] = (1, 3, 5),
) -> RetrievalScores:
    """Every metric of one query set: mAP, top-k accuracies and error shares.

    Args:
        true_ids: (Q,) instance ids.
        ranked: (Q, R) ranked instance ids.
        categories: instance id → category.
        ks: cut-offs for top-k accuracy.

    Returns:
        :class:`RetrievalScores`.
    """
    ap = average_precision_per_instance(true_ids, ranked)
    return RetrievalScores(
        map=float(np.mean(list(ap.values()))),
        top_k={int(k): top_k_accuracy(true_ids, ranked, int(k)) for k in ks},
        errors=error_shares(true_ids, ranked, categories),
        n_queries=int(len(true_ids)),
        n_instances=len(ap),
        ap=ap,
    )


def sample_queries(pool_instance_ids: np.ndarray, k: int, seed: int) -> np.ndarray:
    """Draw K query rows per instance from a query pool, without replacement.

    Each trial of the protocol draws a fresh query set with its own seed; an instance with fewer
    than K pool rows contributes all it has.

    Args:
        pool_instance_ids: (P,) instance id of each pool row.
        k: queries per instance, ≥ 1.
        seed: the trial's query seed.

    Returns:
        (M,) int64 sorted row indices into the pool, M = Σ_i min(K, P_i).
    """
    if k < 1:
        raise ValueError(f"queries per instance must be >= 1, got {k}")
    ids = np.asarray(pool_instance_ids)
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    for iid in np.unique(ids):
        rows = np.flatnonzero(ids == iid)
        take = min(k, len(rows))
        out.append(rng.choice(rows, size=take, replace=False))
    if not out:
        return np.zeros(0, np.int64)
    return np.sort(np.concatenate(out)).astype(np.int64)


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof = 1; 0 for a single value) over trials."""
    v = np.asarray(values, np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def contingency_table(labels_true: np.ndarray, labels_pred: np.ndarray) -> np.ndarray:
    """Counts n_ij of items with true class i and predicted cluster j.

    Args:
        labels_true: (N,) any hashable integer labels.
        labels_pred: (N,) cluster labels.

    Returns:
        (C, K) int64 table, rows in sorted order of the true labels, columns of the predicted.
    """
    a, b = np.asarray(labels_true), np.asarray(labels_pred)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"labels must both be (N,), got {a.shape} and {b.shape}")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max(initial=-1) + 1, bi.max(initial=-1) + 1), np.int64)
    np.add.at(table, (ai, bi), 1)
    return table


def _comb2(x: np.ndarray | int) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return x * (x - 1.0) / 2.0


def adjusted_rand_index(labels_true: np.ndarray, labels_pred: np.ndarray) -> float:
    """Adjusted Rand index (Hubert & Arabie 1985) from the contingency table.

    ARI = (Σ_ij C(n_ij,2) − E) / (½[Σ_i C(a_i,2) + Σ_j C(b_j,2)] − E),
    E = Σ_i C(a_i,2) Σ_j C(b_j,2) / C(n,2), with a, b the row and column sums.

    Args:
        labels_true: (N,) ground-truth labels (instance ids).
        labels_pred: (N,) cluster assignments.

    Returns:
        ARI in [-1, 1]; 1 for identical partitions, ~0 for random ones. Two trivial partitions
        (both one cluster, or both all singletons) give 1.
    """
    table = contingency_table(labels_true, labels_pred)
    n = int(table.sum())
    sum_ij = float(_comb2(table).sum())
    sum_a = float(_comb2(table.sum(axis=1)).sum())
    sum_b = float(_comb2(table.sum(axis=0)).sum())
    total = float(_comb2(n))
    if total == 0:
        return 1.0
    expected = sum_a * sum_b / total
    max_index = 0.5 * (sum_a + sum_b)
    if max_index == expected:  # both partitions trivial in the same way
        return 1.0
    return float((sum_ij - expected) / (max_index - expected))
