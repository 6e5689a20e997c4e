"""Selective verification: re-rank a query only when its calibrated confidence is low.

For a query with global ranking (max cosine per instance), the calibrated confidence
q = P(top-1 right | c₁, c₁ − c₂) is computed (:class:`~simview.verify.calibrate.VerifyCalibration`).
When q ≥ τ the global ranking is returned unchanged and nothing is matched. Otherwise the query
crop is described once (ALIKED), matched against each of the top ``top_n`` candidates'
verification views (LightGlue + a homography for planar categories, a fundamental matrix
otherwise; a pair's evidence is its inliers beyond the model's minimal sample, since any 8
matches fit some fundamental matrix), and the candidates are re-ordered by the calibrated
s = b₁·c + b₂·log(1 + inliers) + b₃·log(1 + matches) + b₄·log(1 + centre inliers) (the inliers
joining the two context crops' central squares, where the objects are, :func:`centre_inliers`;
counted only when the calibration asks for them, off by default); the other instances keep
their global order after them.

Verification views (:class:`StoredViews`) are chosen once per memory for viewpoint diversity
(:func:`diverse_views`) and their keypoints are computed once, when the memory is prepared for
verification, and stored with it (:mod:`simview.memory.verification`), so a query pays only its
own extraction and its pairs. With ``view_mode = "cosine"`` the candidate's views with the highest
cosine to the query are matched instead: among its ``view_pool`` stored views, or, with no pool,
among all its rows (all stored by :func:`~simview.memory.verification.prepare_verification`; a
row without stored features is described on first use, through the matcher's cache).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from simview.verify.calibrate import (
    VerifyCalibration,
    combined_order,
    combined_scores,
    pair_geometry,
)
from simview.verify.keypoints import Features, ImageLike, KeypointMatcher, PairResult, load_rgb
from simview.verify.rerank import Memory, VerifiedInstance, VerifiedRanking


def diverse_views(bearing: np.ndarray, extent: np.ndarray, k: int) -> np.ndarray:
    """Up to ``k`` indices of one instance's views spread over the directions it was seen from.

    The first view is the one where the object is largest (most pixels to match); each next one
    is, among views at least half as large as the median, the one whose bearing (direction from
    the object to the camera, radians) is farthest from the views already chosen (ties: larger,
    then lower index). Views without a bearing (NaN) are spread evenly by index instead.

    Args:
        bearing: (n,) radians, NaN when unknown.
        extent: (n,) object size in the frame (pixels; the longer side of its box).
        k: views wanted.

    Returns:
        (min(k, n),) int64 distinct indices into the inputs.
    """
    n = len(bearing)
    if n == 0 or k <= 0:
        return np.zeros(0, np.int64)
    ext = np.asarray(extent, np.float64)
    b = np.asarray(bearing, np.float64)
    first = int(np.lexsort((np.arange(n), -ext))[0])
    chosen = [first]
    if np.isnan(b).any():
        rest = np.unique(np.round(np.linspace(0, n - 1, max(k, 1))).astype(np.int64))
        for r in rest.tolist():
            if len(chosen) >= min(k, n):
                break
            if r not in chosen:
                chosen.append(r)
        return np.asarray(chosen[:k], np.int64)
    ok = ext >= 0.5 * np.median(ext)
    while len(chosen) < min(k, n):
        diff = np.abs(np.angle(np.exp(1j * (b[:, None] - b[chosen][None, :]))))
        gap = diff.min(1)
        gap[~ok] -= 10.0  # small views only when no large one is left
        gap[chosen] = -np.inf
        chosen.append(int(np.lexsort((np.arange(n), -ext, -gap))[0]))
    return np.asarray(chosen, np.int64)


#: Matches that any fundamental matrix (7-point minimal sample, 8 with the 8-point check) or
#: homography (4) fits exactly: they are not evidence.
MINIMAL_SAMPLE = {"fundamental": 8, "homography": 4}


def excess_inliers(inliers: int, geometry: str) -> int:
    """Inliers beyond the geometric model's minimal sample (0 when not more)."""
    return max(0, int(inliers) - MINIMAL_SAMPLE[geometry])


def in_centre(points: np.ndarray, size: tuple[int, int], fraction: float) -> np.ndarray:
    """(K,) bool: which (x, y) points lie in the central square of an image.

    The square has side ``fraction`` times the image's shorter side, about the image's centre
    (a context crop at factor f holds its object's square crop in the central 1 / f).
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    w, h = float(size[0]), float(size[1])
    half = 0.5 * fraction * min(w, h)
    return (np.abs(p[:, 0] - 0.5 * w) <= half) & (np.abs(p[:, 1] - 0.5 * h) <= half)


def centre_inliers(pair: PairResult, f0: Features, f1: Features, fraction: float) -> int:
    """Inliers of a pair whose ends both lie in their images' central squares (:func:`in_centre`).

    0 when ``fraction`` is 0 or the pair kept no inlier points.
    """
    if fraction <= 0 or pair.points0 is None or pair.points1 is None or pair.inliers == 0:
        return 0
    a = in_centre(pair.points0, f0.image_size, fraction)
    b = in_centre(pair.points1, f1.image_size, fraction)
    return int(np.count_nonzero(a & b))


@dataclass(frozen=True)
class Evidence:
    """What matching a query against its candidates' views found, per candidate.

    Attributes:
        inliers: the largest excess inliers (:func:`excess_inliers`) with one of its views.
        matches: that pair's matches.
        centre: the most centre inliers (:func:`centre_inliers`) with one of its views (0 when
            the calibration counts none).
        pairs: image pairs matched in all.
    """

    inliers: list[int]
    matches: list[int]
    centre: list[int]
    pairs: int


@dataclass(frozen=True)
class StoredViews:
    """A memory's verification views and their cached local features.

    Attributes:
        rows: instance id → (V,) int64 memory rows of its views.
        features: memory row → :class:`~simview.verify.keypoints.Features`.
    """

    rows: Mapping[int, np.ndarray]
    features: Mapping[int, Features]


@dataclass(frozen=True)
class SelectiveAnswer:
    """One query's answer under selective verification.

    Attributes:
        ranking: the global ranking (not verified) or a re-ranked
            :class:`~simview.verify.rerank.VerifiedRanking`.
        confidence: calibrated P(global top-1 right).
        verified: whether it was below the threshold and matched.
        seconds: wall-clock of its verification (query extraction + matching; 0 when not).
        pairs: image pairs matched.
    """

    ranking: Any
    confidence: float
    verified: bool
    seconds: float
    pairs: int


class SelectiveVerifier:
    """Calibrated, selective keypoint verification over one memory.

    A verified answer is a :class:`~simview.verify.rerank.VerifiedRanking` whose instances'
    ``inliers`` are the excess inliers of their best pair (-1: not verified) and ``score`` the
    calibrated s.

    Args:
        memory: the memory (its vectors, crops, segments and instance categories).
        calibration: the memory's fitted :class:`~simview.verify.calibrate.VerifyCalibration`.
        views: its :class:`StoredViews`.
        matcher: a :class:`~simview.verify.keypoints.KeypointMatcher` with the calibration's
            keypoint settings.
        images: memory row → the image matched for it when its features are not stored
            (default: its crop; the calibration's ``images`` say which kind).
    """

    def __init__(
        self,
        memory: Memory,
        calibration: VerifyCalibration,
        views: StoredViews,
        matcher: KeypointMatcher,
        images: Callable[[int], ImageLike] | None = None,
    ) -> None:
        self.memory = memory
        self.cal = calibration
        self.views = views
        self.matcher = matcher
        self.images = images
        self._rows_of: dict[int, np.ndarray] | None = None

    def candidate_rows(
        self, iid: int, qvec: np.ndarray | None, exclude: Callable[[np.ndarray], np.ndarray] | None
    ) -> np.ndarray:
        """The rows of instance ``iid`` matched for one query (``exclude``: a row mask filter)."""
        if self.cal.view_mode == "cosine" and qvec is not None:
            if self.cal.view_pool:
                seg = np.asarray(self.views.rows.get(int(iid), np.zeros(0, np.int64)), np.int64)
            else:
                seg = self._segments().get(int(iid), np.zeros(0, np.int64))
            if exclude is not None:
                seg = seg[~exclude(seg)]
            sims = np.asarray(self.memory.vectors[seg], np.float32) @ qvec
            return seg[np.lexsort((seg, -sims))[: self.cal.views]]
        rows = np.asarray(self.views.rows.get(int(iid), np.zeros(0, np.int64)), np.int64)
        if exclude is not None and len(rows):
            rows = rows[~exclude(rows)]
        return rows

    def _segments(self) -> dict[int, np.ndarray]:
        if self._rows_of is None:
            self._rows_of = _segments(self.memory)
        return self._rows_of

    def _features(self, row: int) -> Features:
        f = self.views.features.get(int(row))
        if f is not None:
            return f
        image = self.images(int(row)) if self.images is not None else str(self.memory.crop[row])
        return self.matcher.features(image)

    def evidence(
        self,
        query: Features,
        cand_ids: Sequence[int],
        qvec: np.ndarray | None = None,
        exclude: Callable[[np.ndarray], np.ndarray] | None = None,
        batched: bool = False,
    ) -> Evidence:
        """Per candidate: its best pair's excess inliers and matches, its most centre inliers.

        See :class:`Evidence`. Excess inliers (:func:`excess_inliers`) discount the matches
        any model fits.
        """
        geo = self.cal.geometry
        per: list[np.ndarray] = []
        feats: list[Features] = []
        geoms: list[str] = []
        for iid in cand_ids:
            rows = self.candidate_rows(int(iid), qvec, exclude)
            per.append(rows)
            cat = self.memory.instances[int(iid)].category
            for r in rows.tolist():
                feats.append(self._features(r))
                geoms.append(pair_geometry(cat, geo))
        if batched:
            res = self.matcher.match_many(query, feats, geoms)
        else:
            res = [self.matcher.match(query, f, g) for f, g in zip(feats, geoms, strict=True)]
        frac = float(self.cal.centre)
        inl, mat, cen, j = [], [], [], 0
        for rows in per:
            sl = slice(j, j + len(rows))
            part = [
                (excess_inliers(p.inliers, g), p.matches)
                for p, g in zip(res[sl], geoms[sl], strict=True)
            ]
            mid = [
                centre_inliers(p, query, f, frac) for p, f in zip(res[sl], feats[sl], strict=True)
            ]
            j += len(rows)
            best = max(part) if part else (0, 0)
            inl.append(int(best[0]))
            mat.append(int(best[1]))
            cen.append(max(mid, default=0))
        return Evidence(inl, mat, cen, len(feats))

    def answer(
        self, image: ImageLike, qvec: np.ndarray, ranking: Any, batched: bool = False
    ) -> SelectiveAnswer:
        """Verify one query if unsure.

        Args:
            image: the query crop (path or RGB array), as embedded; its context crop (or its
                surroundings) when the calibration's ``images`` are ``"context"``
                (``"surroundings"``).
            qvec: (d,) its L2-normalised feature.
            ranking: its global :class:`~simview.memory.Ranking` (instances by max cosine).
            batched: match all pairs in one batched LightGlue call.

        Returns:
            :class:`SelectiveAnswer`; unchanged ranking when the confidence is ≥ the threshold.
        """
        inst = list(ranking.instances)
        if not inst:
            return SelectiveAnswer(ranking, 0.0, False, 0.0, 0)
        slots = candidate_slots([str(r.category) for r in inst], self.cal)
        if len(slots) < 2:  # nothing to choose between
            q = self.cal.confidence_of(float(inst[0].score), -1.0)
            return SelectiveAnswer(ranking, q, False, 0.0, 0)
        head = [inst[k] for k in slots]
        c1, c2 = float(head[0].score), float(head[1].score)
        q = self.cal.confidence_of(c1, c2)
        if not q < self.cal.threshold:
            return SelectiveAnswer(ranking, q, False, 0.0, 0)
        t0 = time.perf_counter()
        fq = self.matcher.features(load_rgb(image))
        ev = self.evidence(
            fq, [int(r.instance_id) for r in head], np.asarray(qvec, np.float32), None, batched
        )
        counts, pairs = ev.inliers, ev.pairs
        cos = [r.score for r in head]
        order = combined_order(cos, counts, ev.matches, self.cal.combine, ev.centre)
        s = combined_scores(cos, counts, ev.matches, self.cal.combine, ev.centre)
        # the verified candidates take their slots in the new order; the others stay put
        new = [_vi(r, -1, float(r.score)) for r in inst]
        for k, j in zip(slots, order.tolist(), strict=True):
            new[k] = _vi(head[j], counts[j], float(s[j]))
        secs = time.perf_counter() - t0
        return SelectiveAnswer(VerifiedRanking(tuple(new), secs, pairs), q, True, secs, pairs)


def candidate_slots(categories: Sequence[str], cal: VerifyCalibration) -> list[int]:
    """Positions in a global ranking (by its instances' categories) that verification decides.

    The first ``cal.top_n``; with ``cal.candidates == "same-category"`` only those of the
    top-1's category (the top-1 first).
    """
    top = list(categories[: cal.top_n])
    if cal.candidates == "same-category":
        return [k for k, c in enumerate(top) if c == top[0]] if top else []
    return list(range(len(top)))


def _vi(r: Any, inliers: int, score: float) -> VerifiedInstance:
    return VerifiedInstance(
        instance_id=int(r.instance_id),
        category=str(r.category),
        cosine=float(r.score),
        inliers=int(inliers),
        score=score,
        obs_id=int(r.obs_id),
        crop=str(r.crop),
        position=r.position,
    )


def _segments(memory: Memory) -> dict[int, np.ndarray]:
    starts = np.asarray(memory.segment_starts, np.int64)
    ends = np.r_[starts[1:], len(memory)]
    return {
        int(i): np.arange(s, e, dtype=np.int64)
        for i, s, e in zip(memory.segment_ids.tolist(), starts.tolist(), ends.tolist(), strict=True)
    }


__all__ = [
    "Evidence",
    "SelectiveAnswer",
    "SelectiveVerifier",
    "StoredViews",
    "candidate_slots",
    "centre_inliers",
    "diverse_views",
    "in_centre",
]
