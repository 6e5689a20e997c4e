"""A home's query pool and the draws scored on it (SimView §IV-C). No torch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.eval.config import EvalConfig
from simview.eval.metrics import sample_queries
from simview.images import open_rgb
from simview.observe.context import context_crop
from simview.observe.table import read_queries

__all__ = ["QueryPool", "pool_context_crops", "read_pool", "trial_draws", "verification_subset"]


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
    """Read a query directory's ``queries.parquet`` (with read_queries).

    Raises:
        SimViewError: when the table is missing, unreadable or has no rows.
    """
    if not (query_dir / "queries.parquet").is_file():
        raise SimViewError(f"{query_dir}: no queries.parquet; run `simview queries` for this home")
    table = read_queries(
        query_dir,
        columns=("instance_id", "crop"),
        optional=("query_id", "category", "pos_x", "pos_z"),
    )
    n = len(table)
    if n == 0:
        raise SimViewError(
            f"{table.path}: the query table is empty; this home has no queries to evaluate"
        )
    present = set(table.column_names)

    def column(name: str, default: Any) -> list[Any]:
        return table.values(name) if name in present else [default] * n

    return QueryPool(
        query_dir=query_dir,
        query_id=np.asarray(
            table.values("query_id") if "query_id" in present else range(n), np.int64
        ),
        instance_id=np.asarray(table.values("instance_id"), np.int64),
        category=np.asarray(column("category", "unknown"), object),
        crop=np.asarray([str(p.resolve()) for p in table.files("crop")], object),
        cam_xz=np.stack(
            [
                np.asarray(column("pos_x", np.nan), float),
                np.asarray(column("pos_z", np.nan), float),
            ],
            axis=1,
        ),
    )


def trial_draws(pool: QueryPool, cfg: EvalConfig) -> list[np.ndarray]:
    """Pool rows of each trial: K per instance, trial t drawn with seed ``query seed + t``."""
    q = cfg.queries
    return [sample_queries(pool.instance_id, q.per_trial, q.seed + t) for t in range(cfg.trials)]


def verification_subset(pool: QueryPool, cfg: EvalConfig) -> np.ndarray:
    """(S,) pool rows of the verification subset: K_v queries per instance, seed query_seed."""
    return sample_queries(pool.instance_id, cfg.verify.queries_per_instance, cfg.queries.seed)


def pool_context_crops(query_dir: Path, factor: float) -> list[np.ndarray]:
    """The context crop of every pool query, cut from its goal image around its box.

    Pool order; the goal images are decoded one at a time (docs/context.md).
    """
    t = read_queries(query_dir, columns=("image", "x0", "y0", "x1", "y1"))
    boxes = zip(*(t.array(c, np.int64).tolist() for c in ("x0", "y0", "x1", "y1")), strict=True)
    return [
        context_crop(open_rgb(p), (x0, y0, x1, y1), factor)
        for p, (x0, y0, x1, y1) in zip(t.files("image"), boxes, strict=True)
    ]
