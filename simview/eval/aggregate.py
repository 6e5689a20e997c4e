"""Trials → the STAT records of ``results.json`` (mean ± std over trials). No torch."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from simview.eval.metrics import RetrievalScores, mean_std

__all__ = ["average_stat", "metric_values", "trial_stat"]


def metric_values(s: RetrievalScores) -> dict[str, float]:
    """The report's metric keys of one scored query set."""
    return {
        "map": s.map,
        "top1": s.top_k.get(1, float("nan")),
        "top3": s.top_k.get(3, float("nan")),
        "top5": s.top_k.get(5, float("nan")),
        "same_category": s.errors.same_category,
        "other_category": s.errors.other_category,
    }


def _stat(per_trial: Sequence[dict[str, float]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in per_trial[0]:
        vals = [float(t[key]) for t in per_trial]
        m, s = mean_std(vals)
        out[key] = {"mean": m, "std": s, "values": vals}
    return out


def trial_stat(trials: Sequence[RetrievalScores]) -> dict[str, Any]:
    """Mean ± std over trials of one method on one home.

    Args:
        trials: the scores of each trial, in trial order.

    Returns:
        STAT: metric → {"mean", "std", "values"}, plus ``n_queries`` (per trial, mean) and
        ``n_instances``.
    """
    if not trials:
        raise ValueError("no trials to summarise")
    out = _stat([metric_values(t) for t in trials])
    out["n_queries"] = float(np.mean([t.n_queries for t in trials]))
    out["n_instances"] = int(max(t.n_instances for t in trials))
    out["trials"] = len(trials)
    return out


def average_stat(per_home: Mapping[str, Sequence[RetrievalScores]]) -> dict[str, Any]:
    """Average over homes, trial by trial, then mean ± std over trials.

    Args:
        per_home: home → its scores per trial (every home the same number of trials).

    Returns:
        STAT of the home-averaged metrics.
    """
    lists = list(per_home.values())
    if not lists:
        raise ValueError("no homes to average")
    n = {len(v) for v in lists}
    if len(n) != 1:
        raise ValueError(f"homes have different numbers of trials: {sorted(n)}")
    per_trial = []
    for t in range(n.pop()):
        vals = [metric_values(v[t]) for v in lists]
        per_trial.append({k: float(np.mean([d[k] for d in vals])) for k in vals[0]})
    out = _stat(per_trial)
    out["n_queries"] = float(sum(np.mean([s.n_queries for s in v]) for v in lists))
    out["n_instances"] = int(sum(max(s.n_instances for s in v) for v in lists))
    out["trials"] = len(per_trial)
    return out


def fmt_mean_std(ms: dict[str, Any] | None, digits: int = 3) -> str:
    """``"0.712 ± 0.031"`` from a STAT's ``{"mean", "std"}``; a dash for None or NaN."""
    if not ms or ms.get("mean") is None or math.isnan(float(ms["mean"])):
        return "—"
    return f"{float(ms['mean']):.{digits}f} ± {float(ms['std']):.{digits}f}"
