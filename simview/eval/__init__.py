"""Evaluation: the paper's mAP protocol, error analysis, ARI, figures and the report (SimView §IV).

:mod:`simview.eval.metrics`, :mod:`~simview.eval.ari`, :mod:`~simview.eval.report` and
:mod:`~simview.eval.figures` need no torch; :mod:`~simview.eval.pipeline` reaches the upstream
stages (and torch) lazily.
"""

from simview.eval.ari import ViewSplit, kmeans_ari, split_views
from simview.eval.metrics import (
    ErrorShares,
    RetrievalScores,
    adjusted_rand_index,
    average_precision_per_instance,
    error_shares,
    mean_average_precision,
    sample_queries,
    score_rankings,
    top_k_accuracy,
)

__all__ = [
    "ErrorShares",
    "RetrievalScores",
    "ViewSplit",
    "adjusted_rand_index",
    "average_precision_per_instance",
    "error_shares",
    "kmeans_ari",
    "mean_average_precision",
    "sample_queries",
    "score_rankings",
    "split_views",
    "top_k_accuracy",
]
