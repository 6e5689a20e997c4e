"""The geometric check of a pair's matches, and mutual-nearest matching of descriptors.

:func:`geometric_inlier_mask` keeps the matches consistent with one fundamental matrix (the
object is 3D and seen from different viewpoints) or one homography (planar objects), OpenCV's
``USAC_MAGSAC`` with the :class:`~simview.verify.keypoints.KeypointConfig`'s threshold (pixels of
the resized images), confidence and iterations; :func:`mutual_nearest` pairs descriptors that
are each other's nearest (the matcher's ``"mnn"`` mode). Used by
:class:`~simview.verify.keypoints.KeypointMatcher`.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np

from simview.verify._deps import require_cv2

log = logging.getLogger(__name__)


class KeypointConfig(Protocol):
    """The settings the check reads (:class:`simview.verify.keypoints.KeypointConfig` has them)."""

    @property
    def geometry(self) -> str: ...
    @property
    def ransac_threshold(self) -> float: ...
    @property
    def ransac_confidence(self) -> float: ...
    @property
    def ransac_iters(self) -> int: ...
    @property
    def min_matches(self) -> int: ...


GEOMETRIES = ("fundamental", "homography")


def geometric_inliers(
    p0: np.ndarray, p1: np.ndarray, cfg: KeypointConfig, geometry: str | None = None
) -> int:
    """Count matches consistent with one fundamental matrix (or homography), OpenCV USAC_MAGSAC.

    The count of :func:`geometric_inlier_mask` (see there).
    """
    return int(np.count_nonzero(geometric_inlier_mask(p0, p1, cfg, geometry)))


def geometric_inlier_mask(
    p0: np.ndarray, p1: np.ndarray, cfg: KeypointConfig, geometry: str | None = None
) -> np.ndarray:
    """Which matches are consistent with one fundamental matrix (or homography), USAC_MAGSAC.

    Args:
        p0: (M, 2) float matched points in image 0 (pixels).
        p1: (M, 2) float the corresponding points in image 1.
        cfg: geometry, threshold (pixels), confidence, iterations and ``min_matches``.
        geometry: ``"fundamental"`` or ``"homography"`` instead of ``cfg.geometry``.

    Returns:
        (M,) bool inlier mask (all False with fewer than ``cfg.min_matches`` matches or no
        model found).
    """
    cv2 = require_cv2()
    a = np.ascontiguousarray(p0, dtype=np.float64).reshape(-1, 2)
    b = np.ascontiguousarray(p1, dtype=np.float64).reshape(-1, 2)
    if len(a) != len(b):
        raise ValueError(f"point sets differ in length: {len(a)} vs {len(b)}")
    geometry = geometry or cfg.geometry
    if geometry not in GEOMETRIES:
        raise ValueError(f"geometry must be one of {GEOMETRIES}, got {geometry!r}")
    none = np.zeros(len(a), bool)
    if len(a) < max(cfg.min_matches, 8 if geometry == "fundamental" else 4):
        return none
    try:
        if geometry == "fundamental":
            _, mask = cv2.findFundamentalMat(
                a,
                b,
                cv2.USAC_MAGSAC,
                cfg.ransac_threshold,
                cfg.ransac_confidence,
                cfg.ransac_iters,
            )
        else:
            _, mask = cv2.findHomography(
                a,
                b,
                cv2.USAC_MAGSAC,
                cfg.ransac_threshold,
                maxIters=cfg.ransac_iters,
                confidence=cfg.ransac_confidence,
            )
    except cv2.error as e:  # degenerate configurations
        log.debug("geometric check failed: %s", e)
        return none
    return none if mask is None else np.asarray(mask, bool).reshape(-1)[: len(a)]


def mutual_nearest(
    d0: np.ndarray, d1: np.ndarray, min_similarity: float, sim: np.ndarray | None = None
) -> np.ndarray:
    """(S, 2) int64 index pairs that are each other's nearest descriptor, cosine ≥ the bound.

    Args:
        d0: (M, D) unit descriptors.
        d1: (N, D) unit descriptors.
        min_similarity: least cosine of a kept pair.
        sim: (M, N) ``d0 @ d1.T`` when already computed.
    """
    if len(d0) == 0 or len(d1) == 0:
        return np.zeros((0, 2), np.int64)
    if sim is None:
        sim = np.asarray(d0, np.float32) @ np.asarray(d1, np.float32).T
    j = sim.argmax(1)
    i = sim.argmax(0)
    a = np.arange(len(d0))
    keep = (i[j] == a) & (sim[a, j] >= min_similarity)
    return np.stack([a[keep], j[keep]], 1).astype(np.int64)


__all__ = ["GEOMETRIES", "geometric_inlier_mask", "geometric_inliers", "mutual_nearest"]
