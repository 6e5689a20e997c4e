"""A built map against the ground-truth scene: instance matching and segmentation quality.

Every face of the built mesh takes the ground-truth instance of the nearest point of the
ground-truth surface (points sampled on it, area-uniformly, seeded; a face farther than
``max_distance`` from any takes 0: surface the map invented). Then:

- each built instance is **matched** to the ground-truth instance covering most of its surface
  (area-weighted; 0 when most of it is on nothing);
- per ground-truth goal instance g, over the built surface: **best IoU** = max over built
  instances b of area(b ∩ g) / area(b ∪ g) (``∩`` = faces of b labelled g); **pieces** = built
  object instances matched to g (> 1: *over-segmented*; 0: *missed*); *under-segmented* when
  the built instance holding most of g has more than ``under_fraction`` of its area on other
  ground-truth instances.

IoU is measured on the reconstructed surface: the parts of g no frame saw count for neither.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from simview.scene.types import GOAL_CATEGORIES, Scene

#: Ground-truth surface samples per square metre (capped by ``MAX_SAMPLES``).
SAMPLES_PER_M2 = 4000.0
MAX_SAMPLES = 4_000_000


@dataclass(frozen=True)
class GoalSegment:
    """Segmentation quality of one ground-truth goal instance.

    Attributes:
        gt_id: the ground-truth instance.
        category: its category.
        best_iou: best IoU with a built instance (0 when none overlaps).
        best_built: that built instance (0 when none).
        pieces: built object instances matched to it.
        under: the built instance holding most of it is mostly other instances.
    """

    gt_id: int
    category: str
    best_iou: float
    best_built: int
    pieces: int
    under: bool


@dataclass(frozen=True)
class MapMatch:
    """The matching of a built map to its ground truth.

    Attributes:
        built_to_gt: built instance id → matched ground-truth id (0 = none).
        coverage: built instance id → fraction of its area on its match.
        goals: per ground-truth goal instance, its segmentation quality.
    """

    built_to_gt: dict[int, int]
    coverage: dict[int, float]
    goals: tuple[GoalSegment, ...]

    def summary(self) -> dict[str, object]:
        """Mean best IoU, over / under-segmented and missed goal instances."""
        n = len(self.goals)
        ious = [g.best_iou for g in self.goals]
        return {
            "goal_instances": n,
            "mean_best_iou": round(float(np.mean(ious)), 4) if n else None,
            "over_segmented": sum(g.pieces > 1 for g in self.goals),
            "under_segmented": sum(g.under for g in self.goals),
            "missed": sum(g.pieces == 0 for g in self.goals),
        }

    def to_json(self) -> dict[str, object]:
        """The ``match.json`` document."""
        return {
            "summary": self.summary(),
            "built_to_gt": {str(k): v for k, v in sorted(self.built_to_gt.items())},
            "coverage": {str(k): round(v, 4) for k, v in sorted(self.coverage.items())},
            "goals": [g.__dict__ for g in self.goals],
        }

    @classmethod
    def from_json(cls, doc: dict[str, object]) -> MapMatch:
        """Read :meth:`to_json`'s document back."""
        b2g, cov, goals = doc["built_to_gt"], doc["coverage"], doc["goals"]
        assert isinstance(b2g, dict) and isinstance(cov, dict) and isinstance(goals, list)
        return cls(
            {int(k): int(v) for k, v in b2g.items()},
            {int(k): float(v) for k, v in cov.items()},
            tuple(GoalSegment(**g) for g in goals),
        )


def _areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    t = v[f].astype(np.float64)
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)


def sample_surface(scene: Scene, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform points on a scene's surface and their instance ids ((N, 3), (N,))."""
    area = _areas(scene.vertices, scene.faces)
    n = int(min(MAX_SAMPLES, max(1000.0, area.sum() * SAMPLES_PER_M2)))
    rng = np.random.default_rng(seed)
    face = rng.choice(len(area), size=n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    t = scene.vertices[scene.faces[face]].astype(np.float64)
    pts = (
        (1 - r1)[:, None] * t[:, 0]
        + (r1 * (1 - r2))[:, None] * t[:, 1]
        + (r1 * r2)[:, None] * t[:, 2]
    )
    # every face gets its centroid too, so small faces are never missed
    cen = scene.vertices[scene.faces].astype(np.float64).mean(axis=1)
    pts = np.concatenate([pts, cen])
    ids = np.concatenate([scene.face_instance[face], scene.face_instance])
    return pts, ids.astype(np.int64)


def face_labels(built: Scene, gt: Scene, max_distance: float) -> np.ndarray:
    """(F_built,) int64 ground-truth instance of each built face (0 beyond ``max_distance``)."""
    pts, ids = sample_surface(gt)
    tree = cKDTree(pts)
    cen = built.vertices[built.faces].astype(np.float64).mean(axis=1)
    dist, j = tree.query(cen, k=1, distance_upper_bound=max_distance, workers=1)
    out = np.zeros(len(cen), np.int64)
    hit = np.isfinite(dist)
    out[hit] = ids[j[hit]]
    return out


def match_map(
    built: Scene, gt: Scene, *, max_distance: float = 0.06, under_fraction: float = 0.25
) -> MapMatch:
    """Match a built map to the ground truth (see the module docstring).

    Args:
        built: the built map (same world frame as ``gt``).
        gt: the ground-truth scene.
        max_distance: metres; a built face farther from the ground truth matches nothing.
        under_fraction: share of a built instance on other instances that makes it merged.
    """
    lab = face_labels(built, gt, max_distance)
    area = _areas(built.vertices, built.faces)
    b = built.face_instance.astype(np.int64)
    pair_b, pair_g = b[b > 0], lab[b > 0]
    pa = area[b > 0]
    base = int(lab.max()) + 1
    uk, inv = np.unique(pair_b * base + pair_g, return_inverse=True)
    inter = np.bincount(inv, weights=pa)
    kb, kg = uk // base, uk % base
    ub, binv = np.unique(pair_b, return_inverse=True)
    b_area = dict(zip(ub.tolist(), np.bincount(binv, weights=pa).tolist(), strict=True))
    g_area: dict[int, float] = {}
    for g_, a in zip(kg.tolist(), inter.tolist(), strict=True):
        g_area[g_] = g_area.get(g_, 0.0) + a
    built_to_gt: dict[int, int] = {}
    coverage: dict[int, float] = {}
    best_share: dict[int, float] = {}
    for bi, gi, a in zip(kb.tolist(), kg.tolist(), inter.tolist(), strict=True):
        if a > best_share.get(bi, -1.0):
            best_share[bi] = a
            built_to_gt[bi] = gi
    for bi in built_to_gt:
        coverage[bi] = best_share[bi] / max(b_area[bi], 1e-12)
    goals = []
    for gid in gt.ids_of(list(GOAL_CATEGORIES)):
        sel = kg == gid
        best_iou, best_b, most, most_b = 0.0, 0, 0.0, 0
        for bi, a in zip(kb[sel].tolist(), inter[sel].tolist(), strict=True):
            iou = a / (b_area[bi] + g_area[gid] - a)
            if iou > best_iou:
                best_iou, best_b = iou, bi
            if a > most:
                most, most_b = a, bi
        pieces = sum(
            1 for bi, g_ in built_to_gt.items()
            if g_ == gid and built.category_of(bi) == "object"
        )  # fmt: skip
        under = most_b > 0 and 1.0 - most / b_area[most_b] > under_fraction
        goals.append(
            GoalSegment(gid, gt.category_of(gid), round(best_iou, 4), best_b, pieces, bool(under))
        )
    return MapMatch(built_to_gt, coverage, tuple(goals))


__all__ = ["GoalSegment", "MapMatch", "face_labels", "match_map", "sample_surface"]
