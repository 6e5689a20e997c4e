"""A hand-made memory for the verification tests (no encoder, no rendering)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from simview.memory.store import InstanceRecord, Memory, MemoryHeader, Source


def make_memory(
    tmp: Path, views: dict[int, int], dim: int = 8, seed: int = 0, crops=True
) -> Memory:
    """A memory with ``views[i]`` random unit vectors per instance i and one tiny PNG per row."""
    rng = np.random.default_rng(seed)
    ids = sorted(views)
    inst = np.concatenate([np.full(views[i], i, np.int32) for i in ids])
    n = len(inst)
    v = rng.standard_normal((n, dim)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    paths = []
    for r in range(n):
        p = tmp / f"crop_{r}.png"
        if crops:
            Image.fromarray(np.full((8, 8, 3), r % 255, np.uint8)).save(p)
        paths.append(str(p) if crops else "")
    header = MemoryHeader(
        encoder="fake",
        encoder_spec="fake",
        weights=None,
        weights_sha256="0" * 64,
        preprocess={},
        dim=dim,
        dtype="float32",
        count=n,
        n_instances=len(ids),
        sources=(Source(str(tmp), "scene", None, None, n, 0),),
    )
    recs = {
        i: InstanceRecord(
            i, "chair" if i % 2 else "tv", -1, (float(i), 0.0, 0.0), None, None, views[i]
        )
        for i in ids
    }
    return Memory(
        header,
        v,
        np.arange(n, dtype=np.int64),
        inst,
        np.asarray(paths, object),
        np.zeros(n, np.int32),
        np.arange(n, dtype=np.int64),
        recs,
    )


class FakeMatcher:
    """Inliers per crop path, as given; records the calls."""

    def __init__(self, inliers_of_row: dict[int, int], memory: Memory) -> None:
        self.by_crop = {str(memory.crop[r]): k for r, k in inliers_of_row.items()}
        self.calls: list[tuple[str, str]] = []

    def inliers(self, query, crop) -> int:
        self.calls.append((str(query), str(crop)))
        return self.by_crop.get(str(crop), 0)
