"""Training data: an observation directory's crops with instance-id pseudo-labels (SimView §III-B).

The crops are decoded once into one (N, 3, S, S) uint8 tensor (S = the encoder's input crop);
augmentation then runs on batches of that tensor (see :mod:`simview.train.augment`), so no
data-loader workers are needed on a small CPU. Pairs for SimSiam are either two views of one
crop (``same-crop``, the paper's setting) or views of two different observations of the same
instance (``cross-view``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.observe import table as observe_table

log = logging.getLogger(__name__)

PAIRS = ("same-crop", "cross-view")


@dataclass(frozen=True)
class CropSet:
    """Decoded crops and their labels.

    Attributes:
        images: (N, 3, S, S) uint8 crops resized to S × S.
        labels: (N,) int64 class index in [0, K) of each crop.
        instance_ids: (K,) instance id of each class index (sorted ascending).
        obs_ids: (N,) int64 observation id of each crop.
        paths: absolute crop paths, one per crop.
    """

    images: torch.Tensor
    labels: torch.Tensor
    instance_ids: tuple[int, ...]
    obs_ids: tuple[int, ...]
    paths: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    @property
    def num_classes(self) -> int:
        """K, the number of instance ids."""
        return len(self.instance_ids)


@dataclass(frozen=True)
class ObsRow:
    """One row of an observation table that training needs."""

    obs_id: int
    instance_id: int
    crop: Path
    context: Path | None = None


def read_observations(obs_dir: Path) -> list[ObsRow]:
    """Read ``observations.parquet`` of an observation directory.

    Args:
        obs_dir: directory written by ``simview explore`` (see docs/contracts.md).

    Returns:
        Rows in table order with absolute crop paths.

    Raises:
        SimViewError: when the table is missing, lacks a needed column or names a crop outside
            its directory (:func:`simview.observe.table.read_observations`).
    """
    table = observe_table.read_observations(
        obs_dir, columns=("obs_id", "instance_id", "crop"), optional=("context",)
    )
    ids, insts = table.array("obs_id", np.int64).tolist(), table.array("instance_id").tolist()
    ctx = table.files("context") if "context" in table.column_names else [None] * len(ids)
    return [
        ObsRow(int(o), int(i), c, x)
        for o, i, c, x in zip(ids, insts, table.files("crop"), ctx, strict=True)
    ]


def with_context(rows: list[ObsRow], where: Path) -> list[ObsRow]:
    """The rows followed by one row per context crop (same obs_id and instance id).

    Raises:
        SimViewError: when the observations have no context crops.
    """
    if any(r.context is None for r in rows):
        raise SimViewError(
            f"{where} has no context crops; explore with `simview explore --context` or train "
            "without --context"
        )
    return rows + [ObsRow(r.obs_id, r.instance_id, r.context) for r in rows if r.context]


def subsample(rows: list[ObsRow], max_per_instance: int | None, seed: int) -> list[ObsRow]:
    """At most ``max_per_instance`` rows per instance, chosen with ``seed`` (table order kept)."""
    if max_per_instance is None:
        return rows
    if max_per_instance < 1:
        raise SimViewError(f"--max-per-instance must be >= 1, got {max_per_instance}")
    rng = np.random.default_rng(seed)
    by_inst: dict[int, list[int]] = {}
    for k, r in enumerate(rows):
        by_inst.setdefault(r.instance_id, []).append(k)
    keep: list[int] = []
    for iid in sorted(by_inst):
        idx = by_inst[iid]
        if len(idx) > max_per_instance:
            idx = sorted(rng.choice(idx, size=max_per_instance, replace=False).tolist())
        keep += idx
    return [rows[k] for k in sorted(keep)]


def load_crops(rows: list[ObsRow], size: int) -> CropSet:
    """Decode and resize the crops; label each with its instance's class index.

    Args:
        rows: observation rows (see :func:`read_observations`).
        size: side S in pixels of the stored square crops.

    Returns:
        The :class:`CropSet`.

    Raises:
        SimViewError: with fewer than two instances (the classifier needs two), a missing or
            unreadable crop file, or instance id 0 (background).
    """
    ids = sorted({r.instance_id for r in rows})
    if len(ids) < 2:
        raise SimViewError(
            f"the observation table has {len(ids)} instance(s) ({len(rows)} crops); fine-tuning "
            "needs crops of at least two instances: explore more of the scene"
        )
    if ids[0] <= 0:
        raise SimViewError("observation table has instance_id <= 0 (background); drop those rows")
    missing = [r.crop for r in rows if not r.crop.is_file()]
    if missing:
        raise SimViewError(
            f"{len(missing)} crop file(s) missing, e.g. {missing[0]}; re-run `simview explore` "
            "or fix the crop paths in observations.parquet"
        )
    index = {iid: k for k, iid in enumerate(ids)}
    images = torch.empty(len(rows), 3, size, size, dtype=torch.uint8)
    for k, r in enumerate(rows):
        arr = open_rgb(r.crop, what="crop", exif_transpose=False)
        if arr.shape[:2] != (size, size):
            im = Image.fromarray(arr).resize((size, size), Image.Resampling.BILINEAR)
            arr = np.asarray(im, dtype=np.uint8)
        images[k] = torch.from_numpy(arr.copy()).permute(2, 0, 1)
    labels = torch.tensor([index[r.instance_id] for r in rows], dtype=torch.int64)
    log.info("loaded %d crops of %d instances at %dx%d", len(rows), len(ids), size, size)
    return CropSet(
        images=images,
        labels=labels,
        instance_ids=tuple(ids),
        obs_ids=tuple(r.obs_id for r in rows),
        paths=tuple(str(r.crop) for r in rows),
    )


class PairSampler:
    """Epochs of shuffled batches of crop indices and their partners.

    Args:
        labels: (N,) class index per crop.
        batch_size: pairs per step; the last incomplete batch is dropped when N >= batch size
            (BatchNorm needs more than one sample).
        pairs: ``"same-crop"`` (partner = the crop itself) or ``"cross-view"`` (partner = a
            different crop of the same instance, drawn uniformly; the crop itself when its
            instance has a single crop).
    """

    def __init__(self, labels: torch.Tensor, batch_size: int, pairs: str) -> None:
        if pairs not in PAIRS:
            raise SimViewError(f"--pairs must be one of {', '.join(PAIRS)}, got {pairs!r}")
        self.labels = labels
        self.n = int(labels.shape[0])
        self.batch_size = min(batch_size, self.n)
        self.pairs = pairs
        order = torch.argsort(labels, stable=True)
        counts = torch.bincount(labels)
        starts = torch.cumsum(counts, 0) - counts
        self._order, self._counts, self._starts = order, counts, starts

    def steps_per_epoch(self) -> int:
        """Number of batches in one epoch."""
        return self.n // self.batch_size

    def partners(self, idx: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        """Partner crop index for each index in ``idx`` (B,) -> (B,)."""
        if self.pairs == "same-crop":
            return idx.clone()
        lab = self.labels[idx]
        cnt = self._counts[lab]
        # Draw among the other crops of the instance: offset in [0, cnt-1), skip idx itself.
        inv = torch.empty(self.n, dtype=torch.int64)
        inv[self._order] = torch.arange(self.n)
        own = inv[idx] - self._starts[lab]
        r = (torch.rand(idx.shape[0], generator=g) * (cnt - 1).clamp(min=1)).long()
        r = torch.where(r >= own, r + 1, r)
        pos = torch.where(cnt > 1, r, own)
        return self._order[self._starts[lab] + pos]

    def epoch(self, g: torch.Generator) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Batches ``(idx, partner)`` of (B,) int64 for one epoch."""
        perm = torch.randperm(self.n, generator=g)
        out = []
        for s in range(self.steps_per_epoch()):
            idx = perm[s * self.batch_size : (s + 1) * self.batch_size]
            out.append((idx, self.partners(idx, g)))
        return out
