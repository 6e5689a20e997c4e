"""Structural surfaces of a fused mesh: floors, ceilings and walls, as large planes.

- **Floors and ceilings** (y up is known from the poses): the faces whose normal is within
  ``horizontal_deg`` of +y (floors) or −y (ceilings) are binned by height (one voxel per bin,
  area-weighted, summed over three bins); a peak holding at least ``floor_min_area`` m² is a
  plane. Floors are taken lowest first, another only ``storey_height`` above the last (a table or
  bed top is a large up-facing plane too, but never a storey up); ceilings are down-facing peaks
  at least ``storey_height`` above the lowest floor. Every horizontal face of the right facing
  within ``plane_voxels`` voxels of a plane's height belongs to it.
- **Walls**: among the near-vertical faces left (normal within ``vertical_deg`` of horizontal),
  planes are found one at a time by RANSAC (Open3D's ``segment_plane``, seeded) on a seeded
  sample of at most ``ransac_points`` face centroids, the inliers (distance ``plane_voxels``
  voxels) then taken from all of them. A plane is a wall when it is vertical,
  its inliers whose normals agree (within 30°) hold at least ``wall_min_area`` m², and they
  reach up to within 0.3 m of a ceiling found above them (``wall_min_height`` m tall when there
  is none): a wardrobe front is vertical and large but stops short of the ceiling. Inliers whose
  colour is far from the plane's median colour (``color_tolerance``, RGB distance in [0, 1]) stay
  out: a picture hung on the wall is within a voxel of it. A rejected plane's inliers are set
  aside so the search moves on; it stops after ``max_walls`` walls or ``max_rejects`` rejections
  in a row.
- **Creases**: each plane then takes the remaining faces within its distance that connect to it
  (the rounded strip where a wall meets the floor or another wall).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from simview.mapping._deps import open3d
from simview.mapping.graph import FaceGraph

#: Cosine a face normal must exceed to agree with its wall plane's normal (30°).
_AGREE_COS = float(np.cos(np.radians(30.0)))


@dataclass(frozen=True)
class PlaneConfig:
    """Settings of the structural-surface detection (see the module docstring).

    Attributes:
        horizontal_deg: a floor / ceiling face's normal is this close to ±y, degrees.
        vertical_deg: a wall face's normal is this close to horizontal, degrees.
        plane_voxels: distance to the plane of its faces, in voxels.
        floor_min_area: m² a floor or ceiling plane holds at least.
        storey_height: metres between floors (and from a floor up to its ceiling) at least.
        wall_min_area: m² a wall holds at least.
        wall_min_height: metres a wall spans when no ceiling was found.
        color_tolerance: RGB distance (in [0, 1], over √3) from a wall's median colour.
        max_walls: walls at most.
        max_rejects: rejected planes in a row that end the search.
        ransac_iterations: RANSAC iterations per plane.
        ransac_points: face centroids RANSAC fits a plane to at most (a seeded sample; the
            inliers are then taken from all faces).
        seed: RANSAC seed.
    """

    horizontal_deg: float = 20.0
    vertical_deg: float = 15.0
    plane_voxels: float = 1.5
    floor_min_area: float = 2.0
    storey_height: float = 1.8
    wall_min_area: float = 1.0
    wall_min_height: float = 1.8
    color_tolerance: float = 0.25
    max_walls: int = 64
    max_rejects: int = 12
    ransac_iterations: int = 300
    ransac_points: int = 20000
    seed: int = 0


@dataclass(frozen=True)
class Plane:
    """One structural plane.

    Attributes:
        kind: ``"floor"``, ``"ceiling"`` or ``"wall"``.
        normal: (3,) unit normal.
        offset: ``normal · x + offset = 0`` on the plane.
        faces: (n,) int64 face indices.
        area: m².
    """

    kind: str
    normal: tuple[float, float, float]
    offset: float
    faces: np.ndarray
    area: float


def _peaks(y: np.ndarray, a: np.ndarray, bin_m: float, min_area: float) -> list[float]:
    """Heights of area peaks (three-bin windows) holding ``min_area`` m² at least, ascending."""
    if len(y) == 0:
        return []
    lo = float(y.min())
    idx = np.floor((y - lo) / bin_m).astype(np.int64)
    hist = np.bincount(idx, weights=a)
    win = hist.copy()
    win[1:] += hist[:-1]
    win[:-1] += hist[1:]
    out = []
    for i in np.flatnonzero(win >= min_area):
        left = win[i - 1] if i > 0 else -1.0
        right = win[i + 1] if i + 1 < len(win) else -1.0
        if win[i] >= left and win[i] > right:
            sel = np.abs(idx - i) <= 1
            out.append(float(np.average(y[sel], weights=a[sel])))
    return out


def horizontal_planes(g: FaceGraph, voxel: float, cfg: PlaneConfig) -> list[Plane]:
    """Floors (lowest first, one per storey) and ceilings of the mesh."""
    ny = g.normals[:, 1]
    cos_h = float(np.cos(np.radians(cfg.horizontal_deg)))
    tol = cfg.plane_voxels * voxel
    y = g.centroids[:, 1]
    planes: list[Plane] = []
    up, down = ny > cos_h, ny < -cos_h
    floors: list[float] = []
    for h in _peaks(y[up], g.areas[up], voxel, cfg.floor_min_area):
        if not floors or h - floors[-1] >= cfg.storey_height:
            floors.append(h)
    ceilings = []
    if floors:
        ceilings = [
            h
            for h in _peaks(y[down], g.areas[down], voxel, cfg.floor_min_area)
            if h - floors[0] >= cfg.storey_height
        ]
    for kind, heights, facing, sign in (
        ("floor", floors, up, 1.0),
        ("ceiling", ceilings, down, -1.0),
    ):
        for h in heights:
            faces = np.flatnonzero(facing & (np.abs(y - h) <= tol))
            planes.append(
                Plane(kind, (0.0, sign, 0.0), -sign * h, faces, float(g.areas[faces].sum()))
            )
    return planes


def wall_planes(
    g: FaceGraph, taken: np.ndarray, voxel: float, cfg: PlaneConfig, ceilings: list[float]
) -> list[Plane]:
    """Walls among the faces not ``taken`` (see the module docstring)."""
    o3d = open3d()
    o3d.utility.random.seed(cfg.seed)
    sin_v = float(np.sin(np.radians(cfg.vertical_deg)))
    rng = np.random.default_rng(cfg.seed)
    remaining = np.flatnonzero(~taken & (np.abs(g.normals[:, 1]) < sin_v))
    walls: list[Plane] = []
    rejects = 0
    while len(walls) < cfg.max_walls and rejects < cfg.max_rejects and len(remaining) >= 3:
        if g.areas[remaining].sum() < cfg.wall_min_area:
            break
        sample = remaining
        if len(remaining) > cfg.ransac_points:
            sample = np.sort(rng.choice(remaining, cfg.ransac_points, replace=False))
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(g.centroids[sample]))
        model, _ = pc.segment_plane(
            distance_threshold=cfg.plane_voxels * voxel,
            ransac_n=3,
            num_iterations=cfg.ransac_iterations,
        )
        n = np.asarray(model[:3], np.float64)
        scale = float(np.linalg.norm(n))
        if scale == 0:
            rejects += 1
            remaining = np.setdiff1d(remaining, sample, assume_unique=True)
            continue
        dist = np.abs(g.centroids[remaining] @ (n / scale) + float(model[3]) / scale)
        inliers = remaining[dist <= cfg.plane_voxels * voxel]
        if not len(inliers):  # cannot happen for a plane fitted to a subset; never loop on it
            inliers = sample
        remaining = np.setdiff1d(remaining, inliers, assume_unique=True)
        n, d = n / scale, float(model[3]) / scale
        members = inliers[np.abs(g.normals[inliers] @ n) > _AGREE_COS]
        if abs(n[1]) < sin_v and len(members):
            med = np.median(g.colors[members], axis=0)
            far = np.linalg.norm(g.colors[members] - med, axis=1) / np.sqrt(3.0)
            members = members[far <= cfg.color_tolerance]
        ok = abs(n[1]) < sin_v and len(members) > 0
        if ok:
            area = float(g.areas[members].sum())
            ys = g.vertices[g.faces[members], 1]
            bottom, top = float(ys.min()), float(ys.max())
            above = [c for c in ceilings if c > bottom]
            tall = top >= min(above) - 0.3 if above else top - bottom >= cfg.wall_min_height
            ok = area >= cfg.wall_min_area and tall
        if not ok:
            rejects += 1
            continue
        rejects = 0
        walls.append(Plane("wall", (float(n[0]), float(n[1]), float(n[2])), d, members, area))
    return walls


def absorb_creases(
    g: FaceGraph, planes: list[Plane], voxel: float, cfg: PlaneConfig
) -> list[Plane]:
    """Each plane also takes the free faces within its distance that connect to it.

    Marching cubes rounds the crease where a wall meets the floor (or another wall) into a strip
    of faces whose normals are neither; left alone they would become one long thin "object".
    """
    taken = np.zeros(len(g.faces), bool)
    for p in planes:
        taken[p.faces] = True
    tol = cfg.plane_voxels * voxel
    out = []
    for p in planes:
        dist = np.abs(g.centroids @ np.asarray(p.normal) + p.offset)
        near = ~taken & (dist <= tol)
        mine = np.zeros(len(g.faces), bool)
        mine[p.faces] = True
        comp = g.components(near | mine)
        keep = np.unique(comp[p.faces])
        extra = np.flatnonzero(near & np.isin(comp, keep))
        taken[extra] = True
        faces = np.concatenate([p.faces, extra])
        out.append(dataclasses.replace(p, faces=faces, area=float(g.areas[faces].sum())))
    return out


def structural_planes(g: FaceGraph, voxel: float, cfg: PlaneConfig | None = None) -> list[Plane]:
    """Floors, ceilings, then walls (then their creases); each face in at most one plane.

    Args:
        g: the mesh's face graph (metres, y up).
        voxel: the map's voxel edge in metres (bin width and plane tolerance unit).
        cfg: settings.
    """
    cfg = cfg or PlaneConfig()
    planes = horizontal_planes(g, voxel, cfg)
    taken = np.zeros(len(g.faces), bool)
    for p in planes:
        taken[p.faces] = True
    ceilings = [p.offset for p in planes if p.kind == "ceiling"]  # y = offset
    return absorb_creases(g, planes + wall_planes(g, taken, voxel, cfg, ceilings), voxel, cfg)


__all__ = [
    "Plane", "PlaneConfig", "absorb_creases", "horizontal_planes", "structural_planes",
    "wall_planes",
]  # fmt: skip
