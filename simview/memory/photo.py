"""Whole-photo queries: score every instance by its best candidate region (no mask needed).

A query photo is cut into regions (:mod:`simview.observe.regions`): the whole image
(``crop="full"``), the caller's box (``"given"``) or the candidate set (``"auto"``: the whole
image plus centred and offset squares). All regions of all photos are embedded in one batched
pass; each region is retrieved like a crop (SimView eq. 2), and instance i of photo p scores

    m_i(p) = max_r max_n cos(z_{i,n}, f(region_r(p))),

its best region. The ranking is exact: an instance among the best ``n`` by m_i is among the best
``n`` of the region that gives its m_i, so merging each region's top ``n`` suffices. The region
of the best instance is the answer's ``region``.

Regions under :data:`MIN_REGION_SIDE` pixels are dropped (a photo smaller than the encoder's
input keeps its whole image, which the encoder's preprocessing resizes).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from simview.errors import SimViewError
from simview.memory import encoding
from simview.memory.retrieve import ObservationHit, RankedInstance, Ranking, retrieve
from simview.memory.store import Memory
from simview.observe.regions import (
    CROP_MODES,
    Box,
    RegionConfig,
    candidate_regions,
    check_box,
    cut_regions,
)

if TYPE_CHECKING:
    from simview.models import Encoder

log = logging.getLogger(__name__)

#: Shortest side, in pixels, of a candidate region that is embedded.
MIN_REGION_SIDE = 32


@dataclass(frozen=True)
class PhotoRanking:
    """The ranking of one photo and the region each ranked instance scored best in.

    Attributes:
        ranking: instances by decreasing best-region score (ties: lower id first).
        regions: the winning region of each ranked instance, in ranking order.
        n_regions: regions embedded for this photo.
    """

    ranking: Ranking
    regions: tuple[Box, ...]
    n_regions: int

    @property
    def region(self) -> Box:
        """The region of the best instance (the answer's ``region``)."""
        return self.regions[0]


def photo_regions(
    rgb: np.ndarray,
    crop: str,
    box: Box | None = None,
    *,
    cfg: RegionConfig | None = None,
    where: str = "query image",
) -> list[Box]:
    """The regions embedded for one photo under a crop mode (see the module docstring).

    Raises:
        SimViewError: an unknown mode, ``given`` without a box, a box outside the image.
    """
    if crop not in CROP_MODES:
        raise SimViewError(f"crop must be one of {', '.join(CROP_MODES)}, got {crop!r}")
    h, w = rgb.shape[:2]
    if crop == "given":
        if box is None:
            raise SimViewError(f"{where}: --crop given needs a box (--box x0,y0,x1,y1)")
        return [check_box(box, w, h, where)]
    if box is not None:
        raise SimViewError(f"{where}: a box is only used with --crop given (got --crop {crop})")
    if crop == "full":
        return [(0, 0, w, h)]
    regions = candidate_regions(w, h, cfg)
    kept = [b for b in regions if min(b[2] - b[0], b[3] - b[1]) >= MIN_REGION_SIDE]
    if len(kept) < len(regions):
        log.info("%s: %dx%d px, %d regions under %d px dropped", where, w, h,
                 len(regions) - len(kept), MIN_REGION_SIDE)  # fmt: skip
    return kept or [(0, 0, w, h)]


def merge_rankings(
    rankings: Sequence[Ranking], regions: Sequence[Box], n_instances: int | None, top_k: int
) -> PhotoRanking:
    """One photo's ranking from the rankings of its regions (each instance at its best region).

    Args:
        rankings: one ranking per region (each its top ``n_instances`` instances).
        regions: the regions, same order.
        n_instances: instances kept (None = all that appear).
        top_k: nearest observations kept.
    """
    best: dict[int, tuple[RankedInstance, int]] = {}
    hits: dict[int, ObservationHit] = {}
    for k, rk in enumerate(rankings):
        for ri in rk.instances:
            cur = best.get(ri.instance_id)
            if cur is None or ri.score > cur[0].score:
                best[ri.instance_id] = (ri, k)
        for h in rk.observations:
            if h.obs_id not in hits or h.score > hits[h.obs_id].score:
                hits[h.obs_id] = h
    order = sorted(best.values(), key=lambda t: (-t[0].score, t[0].instance_id))
    if n_instances is not None:
        order = order[:n_instances]
    obs = sorted(hits.values(), key=lambda h: (-h.score, h.obs_id))[:top_k]
    ranking = Ranking(tuple(ri for ri, _ in order), tuple(obs))
    return PhotoRanking(ranking, tuple(regions[k] for _, k in order), len(regions))


def rank_photos(
    memory: Memory,
    images: Sequence[np.ndarray],
    encoder: Encoder,
    *,
    crop: str = "auto",
    boxes: Sequence[Box | None] | None = None,
    cfg: RegionConfig | None = None,
    top_k: int = 5,
    n_instances: int | None = None,
    batch_size: int = 64,
    precision: str = "auto",
    names: Sequence[str] | None = None,
) -> tuple[list[PhotoRanking], np.ndarray]:
    """Rank the memory's instances for whole photos by their best region.

    Args:
        memory: the instance memory.
        images: (H, W, 3) uint8 photos (upright: EXIF already applied).
        encoder: the memory's encoder.
        crop: ``"full"``, ``"given"`` or ``"auto"``.
        boxes: one box (or None) per photo for ``"given"``.
        cfg: the candidate-region set of ``"auto"``.
        top_k: nearest observations per photo.
        n_instances: ranked instances per photo (None = all).
        batch_size: regions per forward pass.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
        names: names of the photos in messages.

    Returns:
        (one :class:`PhotoRanking` per photo, (P, d) features of each photo's winning region).

    Raises:
        SimViewError: a bad crop mode or box (before anything is embedded).
    """
    if boxes is not None and len(boxes) != len(images):
        raise SimViewError(f"{len(boxes)} boxes for {len(images)} query images")
    per: list[list[Box]] = []
    for i, rgb in enumerate(images):
        where = names[i] if names is not None else f"query image {i}"
        per.append(photo_regions(rgb, crop, None if boxes is None else boxes[i], cfg=cfg,
                                 where=where))  # fmt: skip
    cuts = [c for rgb, regs in zip(images, per, strict=True) for c in cut_regions(rgb, regs)]
    q = encoding.embed(encoder, cuts, batch_size=batch_size, precision=precision)
    rankings = retrieve(memory, q, top_k=top_k, n_instances=n_instances)
    out: list[PhotoRanking] = []
    feats = []
    start = 0
    for regs in per:
        pr = merge_rankings(rankings[start : start + len(regs)], regs, n_instances, top_k)
        out.append(pr)
        feats.append(q[start + regs.index(pr.region)])
        start += len(regs)
    return out, np.stack(feats) if feats else np.zeros((0, memory.header.dim), np.float32)


__all__ = ["MIN_REGION_SIDE", "PhotoRanking", "merge_rankings", "photo_regions", "rank_photos"]
