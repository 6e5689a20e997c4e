"""The navigation goal of a retrieved instance (SimView §III-C, issue 4 item 5).

The goal is the free-space cell nearest to the instance from which the instance is visible:
free cells are taken in increasing (x, z) distance from the instance's footprint (its
axis-aligned bounds seen from above), up to ``max_distance``; from each, rays are cast from a
camera at ``camera_height`` above the floor to sample points on the instance (centroids of its
triangles), and the cell is accepted when at least a fraction ``min_visible`` of the rays hit
that instance first. Coordinates: right-handed, metres, y up.

This module needs a :class:`~simview.render.Renderer` for ray casting but never renders images.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from simview.scene.types import Scene

log = logging.getLogger(__name__)


def cell_centres(free_space: Any) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) of the cell centres of a free-space grid's columns and rows.

    Args:
        free_space: a ``FreeSpace`` (grid (R, C) bool, rows along z, columns along x).

    Returns:
        (x (C,), z (R,)) float64 in metres.
    """
    rows, cols = np.asarray(free_space.grid).shape
    x, _ = free_space.cell_to_world(np.zeros(cols, np.int64), np.arange(cols))
    _, z = free_space.cell_to_world(np.arange(rows), np.zeros(rows, np.int64))
    return np.asarray(x, np.float64), np.asarray(z, np.float64)


def instance_samples(scene: Scene, instance_id: int, n_samples: int, seed: int = 0) -> np.ndarray:
    """(S, 3) float64 sample points on an instance: centroids of (a seeded subset of) its triangles.

    Triangles are drawn with probability proportional to their area, without replacement; an
    instance with at most ``n_samples`` triangles uses all of them. Empty when it has none.
    """
    sel = np.flatnonzero(scene.face_instance == instance_id)
    if len(sel) == 0:
        return np.zeros((0, 3))
    tri = scene.vertices[scene.faces[sel]].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = area > 0
    tri, area = tri[keep], area[keep]
    if len(tri) > n_samples:
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(tri), size=n_samples, replace=False, p=area / area.sum())
        tri = tri[np.sort(pick)]
    return tri.mean(axis=1)  # type: ignore[no-any-return]


def navigation_goal(
    scene: Scene,
    free_space: Any,
    instance_id: int,
    renderer: Any = None,
    *,
    camera_height: float = 1.31,
    max_distance: float = 3.0,
    n_samples: int = 64,
    min_visible: float = 0.1,
    cells_per_batch: int = 256,
    seed: int = 0,
) -> tuple[float, float, float] | None:
    """The nearest free-space cell from which an instance is visible, in world coordinates.

    Args:
        scene: the semantic map the free-space map was computed on.
        free_space: its ``FreeSpace`` (``simview.observe.freespace``): ``grid`` (R, C) bool
            (rows = z, cols = x, True = free), ``cell_to_world`` and ``floor_y``.
        instance_id: the retrieved instance J.
        renderer: a :class:`~simview.render.Renderer` of ``scene`` (built when None).
        camera_height: eye height above the floor in metres (default: the exploration camera's,
            InstanceImageNav v2 Stretch).
        max_distance: search radius around the instance's footprint in metres.
        n_samples: sample points on the instance (triangle centroids).
        min_visible: fraction of sample rays (at least one ray) whose first hit must be the
            instance for a cell to count.
        cells_per_batch: cells ray-traced per Embree call.
        seed: seed of the sample-point choice.

    Returns:
        (x, floor_y, z) of the goal cell's centre in metres, or None (with a warning) when no
        free cell within ``max_distance`` sees the instance.
    """
    ins = scene.instances.get(int(instance_id))
    pts = instance_samples(scene, int(instance_id), n_samples, seed)
    if ins is None or len(pts) == 0:
        log.warning("instance %s is not in scene %s; no navigation goal", instance_id, scene.name)
        return None
    lo, hi = np.asarray(ins.bounds_min, float), np.asarray(ins.bounds_max, float)
    grid = np.asarray(free_space.grid, dtype=bool)
    xs, zs = cell_centres(free_space)
    floor_y = float(free_space.floor_y)
    eye_y = floor_y + camera_height
    # Distance of every cell centre to the footprint rectangle [lo, hi] in (x, z).
    dx = np.maximum(np.maximum(lo[0] - xs, 0.0), xs - hi[0])  # (C,)
    dz = np.maximum(np.maximum(lo[2] - zs, 0.0), zs - hi[2])  # (R,)
    dist = np.hypot(dz[:, None], dx[None, :])  # (R, C)
    inside = (dx[None, :] == 0) & (dz[:, None] == 0) & (lo[1] <= eye_y <= hi[1])
    ok = grid & (dist <= max_distance) & ~inside
    rr, cc = np.nonzero(ok)
    if len(rr) == 0:
        log.warning(
            "no free cell within %.1f m of instance %d (%s); no navigation goal",
            max_distance, instance_id, ins.category,
        )  # fmt: skip
        return None
    order = np.lexsort((cc, rr, dist[rr, cc]))
    rr, cc = rr[order], cc[order]
    if renderer is None:
        from simview.render import Renderer

        renderer = Renderer(scene, shading=False)
    need = max(1, math.ceil(min_visible * len(pts)))
    n_pts = len(pts)
    for a in range(0, len(rr), cells_per_batch):
        r, c = rr[a : a + cells_per_batch], cc[a : a + cells_per_batch]
        eyes = np.stack([xs[c], np.full(len(c), eye_y), zs[r]], axis=1)  # (M, 3)
        d = pts[None, :, :] - eyes[:, None, :]  # (M, S, 3)
        norm = np.linalg.norm(d, axis=2, keepdims=True)
        d = d / np.maximum(norm, 1e-9)
        origins = np.repeat(eyes, n_pts, axis=0)
        hits = renderer.cast(origins, d.reshape(-1, 3))
        face = hits.face.reshape(len(c), n_pts)
        hit_inst = np.where(face >= 0, scene.face_instance[np.maximum(face, 0)], 0)
        seen = (hit_inst == instance_id).sum(axis=1)
        good = np.flatnonzero(seen >= need)
        if len(good):
            j = int(good[0])
            return (float(xs[c[j]]), floor_y, float(zs[r[j]]))
    log.warning(
        "instance %d (%s) is not visible from any free cell within %.1f m; no navigation goal",
        instance_id, ins.category, max_distance,
    )  # fmt: skip
    return None
