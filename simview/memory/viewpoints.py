"""Where each memory row was seen from: camera positions, bearings, the exploration spacing.

Selective verification (:mod:`simview.memory.verification`) chooses viewpoint-diverse views by
bearing and holds out, for each calibration probe, the rows seen from near the probe's camera
(:func:`query_like_holdout`: half the exploration grid's spacing, so a probe is about as far from
its nearest remaining views as a query is). Camera poses come from the memory's source
observation tables (:func:`simview.observe.table.read_observations`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from simview.errors import SimViewError
from simview.memory.store import Memory
from simview.observe.table import read_observations

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RowGeometry:
    """Where each memory row was seen from.

    Attributes:
        cam_xz: (N, 2) float64 camera (x, z) in metres (NaN when the source is gone).
        bearing: (N,) radians from the instance centroid to the camera (NaN when unknown).
        extent: (N,) float64 longer side of the object's box in the frame (pixels).
    """

    cam_xz: np.ndarray
    bearing: np.ndarray
    extent: np.ndarray


def row_geometry(memory: Memory) -> RowGeometry:
    """Camera positions, bearings and object sizes of the memory's rows from its sources."""
    n = len(memory)
    cam = np.full((n, 2), np.nan)
    ext = np.full(n, np.nan)
    for s, src in enumerate(memory.header.sources):
        rows = np.flatnonzero(memory.source == s)
        try:
            t = read_observations(
                src.path, columns=("obs_id", "pos_x", "pos_z", "x0", "y0", "x1", "y1")
            )
        except SimViewError as e:
            log.warning("no camera poses for source %s (%s); views spread by index", src.path, e)
            continue
        ids = t.array("obs_id", np.int64)
        at = {int(o): k for k, o in enumerate(ids.tolist())}
        k = np.asarray([at.get(int(o), -1) for o in memory.source_obs_id[rows].tolist()])
        ok = k >= 0
        px, pz = t.array("pos_x", np.float64), t.array("pos_z", np.float64)
        w = t.array("x1", np.float64) - t.array("x0", np.float64)
        h = t.array("y1", np.float64) - t.array("y0", np.float64)
        cam[rows[ok]] = np.c_[px[k[ok]], pz[k[ok]]]
        ext[rows[ok]] = np.maximum(w, h)[k[ok]]
    cent = np.full((n, 2), np.nan)
    for i, rec in memory.instances.items():
        if rec.centroid is not None:
            cent[memory.instance_id == i] = (rec.centroid[0], rec.centroid[2])
    d = cam - cent
    bearing = np.arctan2(d[:, 1], d[:, 0])
    ext = np.where(np.isnan(ext), 1.0, ext)
    return RowGeometry(cam, bearing, ext)


def exploration_spacing(geo: RowGeometry) -> float | None:
    """The exploration grid's spacing in metres, from where the memory's rows were seen.

    The median, over the distinct camera positions (floor plane, to the millimetre), of the
    distance to the nearest other one; None with fewer than two positions known.
    """
    xz = geo.cam_xz[~np.isnan(geo.cam_xz).any(axis=1)]
    pts = np.unique(np.round(xz, 3), axis=0)
    if len(pts) < 2:
        return None
    nearest = np.full(len(pts), np.inf)
    for a in range(0, len(pts), 1024):  # (1024, P) distances at a time
        d = np.linalg.norm(pts[a : a + 1024, None, :] - pts[None, :, :], axis=2)
        d[np.arange(len(d)), np.arange(a, a + len(d))] = np.inf
        nearest[a : a + len(d)] = d.min(axis=1)
    return float(np.median(nearest))


def query_like_holdout(memory: Memory, default: float = 0.75) -> float:
    """A probe holdout radius that leaves probes no closer views than a query has: half the spacing.

    Rows seen from within half the exploration spacing of a probe's camera are held out: its own
    exploration point, every heading; its nearest remaining views are one grid step away. A
    query taken from anywhere in the home is at most ``spacing / sqrt(2)`` from the nearest
    exploration point (on the demo's home-0, 570 pool queries: median 0.26 m, 90 % within
    0.45 m, at 0.6 m spacing), so probes are still a little harder than queries, where the
    0.75 m default (the probe's point and its four neighbours) made them much harder
    (docs/verify.md). ``default`` when the spacing is unknown.
    """
    spacing = exploration_spacing(row_geometry(memory))
    return default if spacing is None else 0.5 * spacing


def _holdout(geo: RowGeometry, row: int, radius: float) -> np.ndarray:
    """(N,) bool rows held out for a probe: its own row and rows seen from within ``radius``."""
    p = geo.cam_xz[row]
    out = np.zeros(len(geo.cam_xz), bool)
    if not np.isnan(p).any():
        d = np.linalg.norm(geo.cam_xz - p, axis=1)
        out |= d < radius
    out[row] = True
    return out


__all__ = ["RowGeometry", "exploration_spacing", "query_like_holdout", "row_geometry"]
