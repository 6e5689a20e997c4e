"""Near-duplicate views: which crops add nothing new to a memory (``simview pipeline``).

On the paper's 0.30 m grid with 12 headings a distant object is seen from neighbouring points
along the same heading in almost the same box: the crops are nearly the same pixels, and
embedding each of them costs as much as embedding a new view. :class:`Pruner` keeps a view
unless an already *kept* view of the same instance has

- a camera centre at most ``radius`` metres away,
- a viewing direction at most ``angle`` degrees off, and
- a tight box whose IoU with this one is at least ``iou``.

Views are offered in frame order and compared with kept views only (a chain of small steps
never prunes a view far from every kept one), so the decision for a given table is fixed
whatever the number of render workers. The defaults (0.35 m, 1°, IoU 0.80) merge the same
heading at adjacent points of a 0.30 m grid only; on a coarser grid (the demo's 0.6 m) they
prune nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simview import validate
from simview.observe.table import ObservationRecord, read_observations


@dataclass(frozen=True)
class PruneConfig:
    """When a view is a near-duplicate of a kept one.

    Attributes:
        radius: largest camera-centre distance in metres.
        angle: largest angle between viewing directions in degrees.
        iou: smallest intersection-over-union of the two tight boxes (pixels).
    """

    radius: float = 0.35
    angle: float = 1.0
    iou: float = 0.80

    def __post_init__(self) -> None:
        """Reject impossible thresholds with one clear line."""
        validate.non_negative(self.radius, "--prune-radius (metres)")
        validate.in_range(self.angle, "--prune-angle", 0, 180, unit="degrees")
        validate.in_range(self.iou, "--prune-iou", 0, 1, lo_open=True)


def view_direction(rotation: tuple[float, float, float, float]) -> np.ndarray:
    """Unit viewing direction (world) of a camera-to-world quaternion (x, y, z, w).

    The camera looks along its -z axis.
    """
    x, y, z, w = (float(v) for v in rotation)
    d = -np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    return d / max(float(np.linalg.norm(d)), 1e-12)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of one box ``a`` (4,) against boxes ``b`` (K, 4), (x0, y0, x1, y1) exclusive ends."""
    ix = np.clip(np.minimum(a[2], b[:, 2]) - np.maximum(a[0], b[:, 0]), 0, None)
    iy = np.clip(np.minimum(a[3], b[:, 3]) - np.maximum(a[1], b[:, 1]), 0, None)
    inter = ix * iy
    area = (a[2] - a[0]) * (a[3] - a[1]) + (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return np.asarray(inter / np.maximum(area - inter, 1e-12))


class Pruner:
    """Decides, view by view in frame order, whether a crop is kept (see the module docstring).

    Attributes:
        cfg: the thresholds.
        offered: views offered so far.
        kept: views kept so far.
    """

    def __init__(self, cfg: PruneConfig) -> None:
        self.cfg = cfg
        self.offered = 0
        self.kept = 0
        self._cos = float(np.cos(np.radians(cfg.angle)))
        self._seen: dict[int, list[np.ndarray]] = {}  # instance → kept rows (pos3, dir3, box4)

    def offer(self, rec: ObservationRecord) -> bool:
        """Whether to keep ``rec`` (True) or drop it as a near-duplicate of a kept view."""
        return self.offer_view(rec.instance_id, rec.position, rec.rotation, rec.bbox)

    def offer_view(
        self,
        instance_id: int,
        position: tuple[float, float, float] | np.ndarray,
        rotation: tuple[float, float, float, float] | np.ndarray,
        bbox: tuple[int, int, int, int] | np.ndarray,
    ) -> bool:
        """:meth:`offer` for one view given by its fields (metres, quaternion x y z w, pixels)."""
        self.offered += 1
        x, y, z, w = (float(v) for v in rotation)
        pos, box = np.asarray(position, float), np.asarray(bbox, float)
        row = np.concatenate([pos, view_direction((x, y, z, w)), box])
        rows = self._seen.setdefault(int(instance_id), [])
        if rows:
            k = np.stack(rows)
            near = np.linalg.norm(k[:, :3] - row[:3], axis=1) <= self.cfg.radius
            near &= k[:, 3:6] @ row[3:6] >= self._cos - 1e-12
            if near.any() and bool((box_iou(row[6:], k[near, 6:]) >= self.cfg.iou).any()):
                return False
        rows.append(row)
        self.kept += 1
        return True


def keep_mask(obs_dir: str | Path, cfg: PruneConfig) -> np.ndarray:
    """The rows of an observation directory's table that :class:`Pruner` keeps, in table order.

    Returns:
        (n,) bool.
    """
    cols = (
        "instance_id",
        "pos_x",
        "pos_y",
        "pos_z",
        "qx",
        "qy",
        "qz",
        "qw",
        "x0",
        "y0",
        "x1",
        "y1",
    )
    t = read_observations(obs_dir, columns=cols)
    a = {c: t.array(c, np.float64) for c in cols}
    pos = np.stack([a["pos_x"], a["pos_y"], a["pos_z"]], axis=1)
    rot = np.stack([a["qx"], a["qy"], a["qz"], a["qw"]], axis=1)
    box = np.stack([a["x0"], a["y0"], a["x1"], a["y1"]], axis=1)
    pr = Pruner(cfg)
    views = zip(a["instance_id"], pos, rot, box, strict=True)
    return np.array([pr.offer_view(int(i), p, q, b) for i, p, q, b in views], bool)
