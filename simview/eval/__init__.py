"""Evaluation: the paper's mAP protocol, error analysis, ARI, figures and the report (SimView §IV).

One job per module: :mod:`~simview.eval.config` (settings and presets),
:mod:`~simview.eval.homes`, :mod:`~simview.eval.plan` (the table's rows),
:mod:`~simview.eval.pool` (query pool and draws), :mod:`~simview.eval.stages` (cached stages),
:mod:`~simview.eval.scoring` (per-home scores), :mod:`~simview.eval.report_figures`,
:mod:`~simview.eval.results` (``results.json``), :mod:`~simview.eval.report` and
:mod:`~simview.eval.run` (:func:`~simview.eval.run.evaluate`, which composes them). Only
:mod:`~simview.eval.stages`, :mod:`~simview.eval.run` and :mod:`~simview.eval.demo` import
torch (through training and the encoders); the metric code and the modules above them do not.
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
