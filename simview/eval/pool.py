"""A home's query pool and the draws scored on it (SimView §IV-C). No torch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from simview.errors import SimViewError
from simview.eval.config import EvalConfig
from simview.eval.metrics import sample_queries

__all__ = ["QueryPool", "read_pool", "trial_draws", "verification_subset"]


@dataclass(frozen=True)
class QueryPool:
    """A home's query pool, rows in table order.

    Attributes:
        query_dir: the query directory.
        query_id: (P,) int64.
        instance_id: (P,) int64 goal instance of each query.
        category: (P,) object str.
        crop: (P,) object str absolute crop paths (what is embedded).
        cam_xz: (P, 2) float64 query camera (x, z) in metres.
    """

    query_dir: Path
    query_id: np.ndarray
    instance_id: np.ndarray
    category: np.ndarray
    crop: np.ndarray
    cam_xz: np.ndarray


def read_pool(query_dir: Path) -> QueryPool:
    """Read a query directory's ``queries.parquet``.

    Raises:
        SimViewError: when the table is missing or has no rows.
    """
    t = query_dir / "queries.parquet"
    if not t.is_file():
        raise SimViewError(f"{query_dir}: no queries.parquet; run `simview queries` for this home")
    tab = _read_query_table(t)
    if not tab.get("instance_id"):
        raise SimViewError(f"{t}: the query table is empty; this home has no queries to evaluate")
    crop = np.asarray([str((query_dir / c).resolve()) for c in tab["crop"]], object)
    n = len(crop)
    qid = np.asarray(tab.get("query_id", list(range(n))), np.int64)
    return QueryPool(
        query_dir=query_dir,
        query_id=qid,
        instance_id=np.asarray(tab["instance_id"], np.int64),
        category=np.asarray(tab.get("category", ["unknown"] * n), object),
        crop=crop,
        cam_xz=np.stack(
            [
                np.asarray(tab.get("pos_x", [np.nan] * n), float),
                np.asarray(tab.get("pos_z", [np.nan] * n), float),
            ],
            axis=1,
        ),
    )


def _read_query_table(path: Path) -> dict[str, list[Any]]:
    """Every column of a ``queries.parquet`` (the evaluation's only reader of that table)."""
    return pq.read_table(path).to_pydict()


def trial_draws(pool: QueryPool, cfg: EvalConfig) -> list[np.ndarray]:
    """Pool rows of each trial: K per instance, trial t drawn with seed ``query seed + t``."""
    q = cfg.queries
    return [sample_queries(pool.instance_id, q.per_trial, q.seed + t) for t in range(cfg.trials)]


def verification_subset(pool: QueryPool, cfg: EvalConfig) -> np.ndarray:
    """(S,) pool rows of the verification subset: K_v queries per instance, seed query_seed."""
    return sample_queries(pool.instance_id, cfg.verify.queries_per_instance, cfg.queries.seed)
