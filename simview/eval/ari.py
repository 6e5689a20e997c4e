"""Clustering quality of features: k-means → adjusted Rand index (SimView appendix, Table III).

The paper splits each instance's views in half (train / test), fine-tunes on the train half
and clusters the features of each half with k-means, k = number of instances; the adjusted
Rand index against the instance ids measures how well the feature space separates instances.
No torch here: features arrive as arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simview.eval.metrics import adjusted_rand_index

__all__ = ["ViewSplit", "kmeans_ari", "split_views"]


@dataclass(frozen=True)
class ViewSplit:
    """Row indices of the train and test halves of an observation table.

    Attributes:
        train: (N_train,) int64 sorted row indices.
        test: (N_test,) int64 sorted row indices.
    """

    train: np.ndarray
    test: np.ndarray


def split_views(instance_ids: np.ndarray, seed: int, train_fraction: float = 0.5) -> ViewSplit:
    """Split each instance's views into train and test halves, seeded.

    Args:
        instance_ids: (N,) instance id of each observation.
        seed: the split's seed (same seed → same split).
        train_fraction: share of each instance's views that go to train; an instance gets
            ``round(n * train_fraction)`` train views, at least 1 and, when n ≥ 2, at most n − 1,
            so that every instance with two views is in both halves.

    Returns:
        :class:`ViewSplit`; the two halves are disjoint and cover all N rows.
    """
    if not 0.0 < train_fraction < 1.0:
        raise ValueError(f"train_fraction must be in (0, 1), got {train_fraction}")
    ids = np.asarray(instance_ids)
    rng = np.random.default_rng(seed)
    train: list[np.ndarray] = []
    test: list[np.ndarray] = []
    for iid in np.unique(ids):
        rows = rng.permutation(np.flatnonzero(ids == iid))
        n = len(rows)
        n_train = int(round(n * train_fraction))
        n_train = max(1, n_train if n < 2 else min(n_train, n - 1))
        train.append(rows[:n_train])
        test.append(rows[n_train:])
    empty = np.zeros(0, np.int64)
    return ViewSplit(
        train=np.sort(np.concatenate(train)).astype(np.int64) if train else empty,
        test=np.sort(np.concatenate(test)).astype(np.int64) if test else empty,
    )


def kmeans_ari(
    features: np.ndarray, instance_ids: np.ndarray, *, seed: int = 0, n_init: int = 10
) -> float:
    """k-means with k = number of instances, scored by the adjusted Rand index.

    Args:
        features: (N, d) float features (L2-normalised by the embedder; not re-normalised here).
        instance_ids: (N,) ground-truth instance id per row.
        seed: k-means seed (``random_state``).
        n_init: k-means restarts; the best inertia wins.

    Returns:
        ARI in [-1, 1] of the k-means clusters against ``instance_ids``.
    """
    from sklearn.cluster import KMeans

    x = np.asarray(features, np.float64)
    y = np.asarray(instance_ids)
    if x.ndim != 2 or len(x) != len(y):
        raise ValueError(f"features must be (N, d) with N = len(instance_ids); got {x.shape}")
    k = len(np.unique(y))
    if k < 2:
        raise ValueError(f"k-means ARI needs at least 2 instances, got {k}")
    if len(x) <= k:
        raise ValueError(f"k-means ARI needs more views ({len(x)}) than instances ({k})")
    pred = KMeans(n_clusters=k, n_init=n_init, random_state=seed).fit_predict(x)
    return adjusted_rand_index(y, pred)
