"""A FAISS index over a memory's vectors, for memories past ~1M vectors (docs/scale.md).

``retrieve(memory, q, index=VectorIndex.build(memory, IndexConfig("ivf")))`` answers with the
same records as the exact blocked scan of :mod:`simview.memory.retrieve`:

- ``flat``: ``faiss.IndexFlatIP``, an exact inner-product search (cosine, as the vectors are
  L2-normalised); the rankings equal the scan's up to float rounding of near-ties;
- ``ivf``: ``faiss.IndexIVFFlat`` (inner product) with ``nlist`` k-means cells, ``nprobe`` of
  them searched per query: approximate, much faster on large memories (recall and speed-up in
  docs/benchmarks.md, "FAISS").

An instance's score is its max cosine (eq. 2), i.e. its first appearance among the query's
nearest vectors; the search asks for more neighbours (doubling) until it has seen
``n_instances`` instances (or the whole memory). So an index answers ``aggregate="max"`` only,
and with ``ivf`` an instance none of whose vectors lies in the probed cells is not ranked.

FAISS is optional (``pip install 'simview[scale]'`` or faiss-cpu==1.15.1), imported here only.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.memory.retrieve import ObservationHit, RankedInstance, Ranking
from simview.memory.store import Memory

log = logging.getLogger(__name__)

__all__ = ["INDEX_KINDS", "IndexConfig", "VectorIndex"]

INDEX_KINDS = ("flat", "ivf")
#: Vectors added to a FAISS index at once (float32 copies of float16 memories).
ADD_ROWS = 65536


def _faiss() -> ModuleType:
    try:
        import faiss  # heavy optional dependency, imported on use
    except ImportError:
        raise SimViewError(
            "a FAISS index needs faiss-cpu: pip install 'simview[scale]' (or faiss-cpu==1.15.1)"
        ) from None
    return faiss


@dataclass(frozen=True)
class IndexConfig:
    """How to index a memory.

    Attributes:
        kind: ``flat`` (exact) or ``ivf`` (approximate).
        nlist: IVF cells (default ``4 * sqrt(N)``, at least 1, at most N / 39).
        nprobe: IVF cells searched per query.
        train_rows: vectors the IVF k-means is trained on (seeded sample).
        seed: seed of that sample and of the k-means.
    """

    kind: str = "flat"
    nlist: int | None = None
    nprobe: int = 16
    train_rows: int = 100_000
    seed: int = 0

    def __post_init__(self) -> None:
        """Reject impossible settings with one line."""
        if self.kind not in INDEX_KINDS:
            raise SimViewError(f"index must be one of {', '.join(INDEX_KINDS)}, got {self.kind!r}")
        if self.nlist is not None and self.nlist < 1:
            raise SimViewError(f"nlist must be >= 1, got {self.nlist}")
        if self.nprobe < 1:
            raise SimViewError(f"nprobe must be >= 1, got {self.nprobe}")


class VectorIndex:
    """A FAISS index over one memory's rows (row r of the index is row r of the memory).

    Build with :meth:`build`; pass as ``retrieve(..., index=...)``.
    """

    def __init__(self, memory: Memory, index: Any, cfg: IndexConfig) -> None:
        self.memory = memory
        self.index = index
        self.cfg = cfg
        ids = memory.segment_ids
        self._seg_of_id = {int(i): k for k, i in enumerate(ids.tolist())}

    @classmethod
    def build(cls, memory: Memory, cfg: IndexConfig | None = None) -> VectorIndex:
        """Index ``memory``'s vectors (IVF: k-means on a seeded sample first).

        Raises:
            SimViewError: faiss missing, an empty memory.
        """
        cfg = cfg or IndexConfig()
        faiss = _faiss()
        n, d = len(memory), int(memory.header.dim)
        if n == 0:
            raise SimViewError("the memory is empty")
        if cfg.kind == "flat":
            index = faiss.IndexFlatIP(d)
        else:
            nlist = cfg.nlist or int(4 * np.sqrt(n))
            nlist = max(1, min(nlist, n // 39 or 1))
            quantizer = faiss.IndexFlatIP(d)
            index = faiss.IndexIVFFlat(quantizer, d, nlist, faiss.METRIC_INNER_PRODUCT)
            index.cp.seed = cfg.seed
            rng = np.random.default_rng(cfg.seed)
            sample = np.sort(rng.choice(n, size=min(n, cfg.train_rows), replace=False))
            index.train(np.ascontiguousarray(memory.vectors[sample], dtype=np.float32))
            index.nprobe = min(cfg.nprobe, nlist)
        for a in range(0, n, ADD_ROWS):
            index.add(np.ascontiguousarray(memory.vectors[a : a + ADD_ROWS], dtype=np.float32))
        log.info("indexed %d vectors (d=%d) with faiss %s", n, d, cfg.kind)
        return cls(memory, index, cfg)

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(B, k) cosines and memory rows of each query's k nearest vectors (row -1: none)."""
        k = min(k, len(self.memory))
        scores, rows = self.index.search(np.ascontiguousarray(q, dtype=np.float32), k)
        return scores, rows

    def retrieve(
        self, memory: Memory, q: np.ndarray, *, top_k: int, n_instances: int | None
    ) -> list[Ranking]:
        """Rankings of (B, d) checked queries (called by :func:`~simview.memory.retrieve.retrieve`).

        Raises:
            SimViewError: ``memory`` is not the indexed memory.
        """
        if memory is not self.memory:
            raise SimViewError("the index was built for another memory; build it for this one")
        n = len(memory)
        m = len(memory.segment_ids)
        n_take = m if n_instances is None else min(int(n_instances), m)
        k = min(n, max(top_k, 4 * n_take, 64))
        out: list[Ranking | None] = [None] * len(q)
        todo = np.arange(len(q))
        while len(todo):
            scores, rows = self.search(q[todo], k)
            again = []
            for j, qi in enumerate(todo.tolist()):
                r = self._ranking(scores[j], rows[j], top_k, n_take)
                exhausted = bool((rows[j] < 0).any())  # IVF: the probed cells hold no more
                if r is None and k < n and not exhausted:
                    again.append(qi)
                else:
                    out[qi] = (
                        r
                        if r is not None
                        else self._ranking(scores[j], rows[j], top_k, n_take, partial=True)
                    )
            todo = np.asarray(again, dtype=np.int64)
            k = min(n, 2 * k)
        return [r for r in out if r is not None]

    def _ranking(
        self,
        scores: np.ndarray,
        rows: np.ndarray,
        top_k: int,
        n_take: int,
        *,
        partial: bool = False,
    ) -> Ranking | None:
        """A query's ranking from its nearest vectors; None when they show too few instances."""
        mem = self.memory
        ok = rows >= 0
        scores, rows = scores[ok], rows[ok]
        inst = mem.instance_id[rows]
        uniq, first = np.unique(inst, return_index=True)
        if len(uniq) < n_take and not partial:
            return None
        best = scores[first]
        order = np.lexsort((uniq, -best))[:n_take]
        cats, pos = mem.segment_categories, mem.segment_positions
        ranked = []
        for t in order.tolist():
            seg = self._seg_of_id[int(uniq[t])]
            r = int(rows[first[t]])
            p = pos[seg]
            ranked.append(
                RankedInstance(
                    instance_id=int(uniq[t]),
                    category=str(cats[seg]),
                    score=float(best[t]),
                    obs_id=int(mem.obs_id[r]),
                    crop=str(mem.crop[r]),
                    position=None if np.isnan(p[0]) else (float(p[0]), float(p[1]), float(p[2])),
                )
            )
        hits = tuple(
            ObservationHit(
                obs_id=int(mem.obs_id[r]),
                instance_id=int(mem.instance_id[r]),
                score=float(s),
                crop=str(mem.crop[r]),
            )
            for r, s in zip(rows[:top_k].tolist(), scores[:top_k].tolist(), strict=True)
        )
        return Ranking(tuple(ranked), hits)
