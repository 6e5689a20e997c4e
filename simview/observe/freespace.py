"""Free-space map: where a cylindrical robot fits on the floor of a scene (SimView §III-A-1).

The map is a 2D grid over the floor plane (rows = z, cols = x; y is up). Cell ``(r, c)`` covers
``x ∈ [origin_x + c·cell, origin_x + (c+1)·cell)`` and ``z ∈ [origin_z + r·cell, …)``; its centre is
at ``+ 0.5·cell``. A cell is free when a robot of radius ``robot_radius`` and height
``robot_height`` standing with its axis through the cell centre fits:

1. *floor below*: vertical rays cast down through every cell centre (all hits, not just the first)
   find the floor levels — heights of horizontal surfaces with at least ``robot_height`` of
   clearance above them (surfaces of category ``floor`` when the map has them, else covered
   surfaces, i.e. with something above). The most common height is the first level; further
   levels (the storeys of a house) are the next most common heights at least ``robot_height``
   away from every level found, while their surface covers at least :data:`MIN_FLOOR_AREA` m²
   and :data:`MIN_FLOOR_SHARE` of the first level's. A cell has floor on a level when one of its
   hits is a horizontal surface within ``step`` of it;
2. *nothing in between*: every triangle is sampled (≤ half a cell apart) and samples with height in
   ``(floor + step, floor + robot_height)`` mark their cell as an obstacle;
3. cells without floor and obstacle cells are *blocked*; a cell is free when no blocked cell's
   square comes within ``robot_radius`` of its centre (a disk dilation that is conservative, since
   an obstacle may lie anywhere in its cell);
4. only the largest 4-connected free region of each level is kept (a level whose region is
   under :data:`MIN_FLOOR_AREA` m² is dropped).

Floors are numbered from the lowest, 0 up (:func:`compute_floors`). A map is saved as
``free_space.npy`` + ``free_space.json`` for floor 0 and ``free_space_{k}.npy/json`` for floor
k ≥ 1 (:func:`floor_file_stem`); a one-floor map's files carry no floor keys, so they are the
same as those of a scene explored before floors existed. :func:`floor_of` gives the floor an
instance or a camera stands on. The map itself (:class:`FreeSpace`, its files, its picture)
lives in :mod:`simview.observe.freespace_map`; its names are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.observe.freespace_map import (
    FLOOR_TOLERANCE,
    FORMAT,
    FreeSpace,
    floor_file_stem,
    floor_of,
)
from simview.render.raycast import Renderer
from simview.scene.types import Scene

__all__ = [
    "FLOOR_TOLERANCE",
    "FORMAT",
    "MIN_FLOOR_AREA",
    "MIN_FLOOR_SHARE",
    "FreeSpace",
    "FreeSpaceConfig",
    "compute_floors",
    "compute_free_space",
    "floor_file_stem",
    "floor_of",
    "instance_floor",
]

#: Smallest floor surface (m²) of a level, and of its free region, for it to count as a floor.
MIN_FLOOR_AREA = 4.0
#: Smallest floor surface of a further level, as a share of the first (most common) level's.
MIN_FLOOR_SHARE = 0.2


@dataclass(frozen=True)
class FreeSpaceConfig:
    """How the free-space map is computed.

    Attributes:
        cell: grid cell side in metres.
        robot_radius: robot radius in metres.
        robot_height: robot height in metres (geometry below it blocks the robot).
        step: highest obstacle the robot ignores, and the floor-height tolerance, in metres.
        floor_normal_y: a surface is horizontal when ``|normal_y| >=`` this.
        floor_categories: categories whose surfaces are preferred as floor.
        max_hits: most surfaces recorded per vertical ray.
    """

    cell: float = 0.05
    robot_radius: float = 0.18
    robot_height: float = 1.41
    step: float = 0.05
    floor_normal_y: float = 0.8
    floor_categories: tuple[str, ...] = ("floor",)
    max_hits: int = 24

    def __post_init__(self) -> None:
        """Reject impossible robots and grids."""
        for name in ("cell", "robot_height", "step"):
            validate.positive(getattr(self, name), f"free space: {name}")
        validate.non_negative(self.robot_radius, "free space: robot_radius")
        validate.in_range(self.floor_normal_y, "free space: floor_normal_y", 0, 1, lo_open=True)
        validate.integer(self.max_hits, "free space: max_hits", min_value=1)
        if self.step >= self.robot_height:
            raise SimViewError("free space: step must be lower than robot_height")


def _column_hits(
    scene: Scene, xs: np.ndarray, zs: np.ndarray, top: float, max_hits: int
) -> tuple[np.ndarray, np.ndarray]:
    """All surfaces along vertical rays cast down from ``top`` through (xs, zs).

    Returns:
        heights (N, max_hits) float64 (NaN where fewer hits), faces (N, max_hits) int64 (-1).
    """
    r = Renderer(scene, shading=False)
    n = len(xs)
    heights = np.full((n, max_hits), np.nan)
    faces = np.full((n, max_hits), -1, np.int64)
    y = np.full(n, top, np.float64)
    active = np.arange(n)
    down = np.array([[0.0, -1.0, 0.0]], np.float32)
    for k in range(max_hits):
        if len(active) == 0:
            break
        o = np.stack([xs[active], y[active], zs[active]], axis=1)
        hits = r.cast(o, np.repeat(down, len(active), axis=0))
        ok = hits.face >= 0
        act = active[ok]
        hy = y[act] - hits.t[ok].astype(np.float64)
        heights[act, k] = hy
        faces[act, k] = hits.face[ok]
        y[act] = hy - 1e-3  # continue just below the surface (skips surfaces closer than 1 mm)
        active = act
    return heights, faces


def _face_normals_y(scene: Scene) -> np.ndarray:
    tri = scene.vertices[scene.faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.maximum(np.linalg.norm(n, axis=1), 1e-12)
    return np.abs(n[:, 1]) / ln


def _floor_candidates(
    heights: np.ndarray, faces: np.ndarray, scene: Scene, ny: np.ndarray, cfg: FreeSpaceConfig
) -> np.ndarray:
    """Heights (K,) of the horizontal surfaces with room for the robot above them.

    Surfaces of ``cfg.floor_categories`` when the map has any; else covered ones (something
    above) when they are at least a tenth of them; else all.
    """
    valid = faces >= 0
    horiz = np.zeros_like(valid)
    horiz[valid] = ny[faces[valid]] >= cfg.floor_normal_y
    above = np.full_like(heights, np.inf)
    above[:, 1:] = heights[:, :-1]  # the surface hit just before (above) each hit
    clear = valid & horiz & (above - heights >= cfg.robot_height)
    covered = clear & np.isfinite(above)
    if not clear.any():
        return np.zeros(0)
    cand = clear
    floor_ids = set(scene.ids_of(list(cfg.floor_categories)))
    if floor_ids:
        inst = np.zeros(faces.shape, np.int64)
        inst[valid] = scene.face_instance[faces[valid]]
        sem = clear & np.isin(inst, list(floor_ids))
        if sem.any():
            cand = sem
    if cand is clear and covered.sum() >= 0.1 * clear.sum():
        cand = covered
    return np.asarray(heights[cand])


def _level_at_mode(h: np.ndarray, step: float) -> tuple[float, int]:
    """(median height near the most common ``step`` bin, candidates in that bin)."""
    bins = np.floor(h / step).astype(np.int64)
    vals, counts = np.unique(bins, return_counts=True)
    k = int(np.argmax(counts))  # ties → the lowest level
    best = vals[k]
    sel = h[np.abs(h - (best + 0.5) * step) <= step]
    return float(np.median(sel)), int(counts[k])


def _floor_levels(cand: np.ndarray, cfg: FreeSpaceConfig) -> list[float]:
    """Floor heights, most common first (module docstring, step 1)."""
    if len(cand) == 0:
        return []
    first, n_first = _level_at_mode(cand, cfg.step)
    levels = [first]
    cell_area = cfg.cell * cfg.cell
    rest = cand[np.abs(cand - first) >= cfg.robot_height]
    while len(rest):
        level, n = _level_at_mode(rest, cfg.step)
        if n * cell_area < MIN_FLOOR_AREA or n < MIN_FLOOR_SHARE * n_first:
            break
        levels.append(level)
        rest = rest[np.abs(rest - level) >= cfg.robot_height]
    return levels


def _obstacle_cells(
    scene: Scene,
    lo_y: float,
    hi_y: float,
    origin: tuple[float, float],
    shape: tuple[int, int],
    cell: float,
) -> np.ndarray:
    """(rows, cols) bool: cells holding any triangle point with height in (lo_y, hi_y)."""
    tri = scene.vertices[scene.faces].astype(np.float64)  # (F, 3, 3)
    ty = tri[:, :, 1]
    sel = (ty.max(1) > lo_y) & (ty.min(1) < hi_y)
    tri = tri[sel]
    out = np.zeros(shape, bool)
    if len(tri) == 0:
        return out
    edges = np.stack(
        [
            np.linalg.norm(tri[:, 1] - tri[:, 0], axis=1),
            np.linalg.norm(tri[:, 2] - tri[:, 1], axis=1),
            np.linalg.norm(tri[:, 0] - tri[:, 2], axis=1),
        ],
        axis=1,
    ).max(1)
    nseg = np.clip(np.ceil(edges / (0.5 * cell)).astype(np.int64), 1, 4000)
    rows, cols = shape
    for n in np.unique(nseg):
        group = tri[nseg == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        w1 = (i[keep] / n).astype(np.float64)
        w2 = (j[keep] / n).astype(np.float64)
        w0 = 1.0 - w1 - w2
        per = max(1, 2_000_000 // len(w0))
        for s in range(0, len(group), per):
            g = group[s : s + per]
            pts = w0[None, :, None] * g[:, None, 0] + w1[None, :, None] * g[:, None, 1]
            pts = pts + w2[None, :, None] * g[:, None, 2]
            pts = pts.reshape(-1, 3)
            m = (pts[:, 1] > lo_y) & (pts[:, 1] < hi_y)
            p = pts[m]
            c = np.floor((p[:, 0] - origin[0]) / cell).astype(np.int64)
            r = np.floor((p[:, 2] - origin[1]) / cell).astype(np.int64)
            ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            out[r[ok], c[ok]] = True
    return out


def _robot_disk(radius: float, cell: float) -> np.ndarray:
    """(2k+1, 2k+1) bool: cell offsets whose square comes within ``radius`` of a cell centre."""
    k = int(math.ceil(radius / cell + 0.5))
    d = np.abs(np.arange(-k, k + 1, dtype=np.float64)) * cell
    gap = np.maximum(d - 0.5 * cell, 0.0)
    return (gap[:, None] ** 2 + gap[None, :] ** 2) <= radius * radius


def compute_floors(scene: Scene, cfg: FreeSpaceConfig | None = None) -> list[FreeSpace]:
    """Free-space map of every floor of a scene (see the module docstring for the rule).

    Args:
        scene: the semantic map (metres, y up).
        cfg: robot and grid parameters.

    Returns:
        One :class:`FreeSpace` per floor, lowest first (``floor`` 0, 1, …), each holding only
        its largest connected free region; all share one grid (origin, shape, cell). With more
        than one floor, each map's ``meta["floors"]`` is their number.

    Raises:
        SimViewError: when no cell of the scene fits the robot.
    """
    maps = _compute_levels(scene, cfg or FreeSpaceConfig())
    return _numbered(sorted(maps, key=lambda m: m.floor_y))


def compute_free_space(scene: Scene, cfg: FreeSpaceConfig | None = None) -> FreeSpace:
    """Free-space map of a scene's main floor: the level with the most floor surface.

    For a one-floor scene this is its floor; :func:`compute_floors` gives every floor.

    Args:
        scene: the semantic map (metres, y up).
        cfg: robot and grid parameters.

    Returns:
        :class:`FreeSpace` holding only the largest connected free region (``floor`` is its
        index among the scene's floors, lowest first).

    Raises:
        SimViewError: when no cell of the scene fits the robot.
    """
    maps = _compute_levels(scene, cfg or FreeSpaceConfig())
    main = maps[0]
    return next(
        m for m in _numbered(sorted(maps, key=lambda m: m.floor_y)) if m.floor_y == main.floor_y
    )


def _numbered(maps: list[FreeSpace]) -> list[FreeSpace]:
    """Maps with their floor index (lowest first) and, when several, the number of floors."""
    n = len(maps)
    extra: dict[str, object] = {"floors": n} if n > 1 else {}
    return [
        FreeSpace(m.grid, m.origin_x, m.origin_z, m.cell, m.floor_y, {**m.meta, **extra}, k)
        for k, m in enumerate(maps)
    ]


def instance_floor(scene: Scene, floors: Sequence[FreeSpace], instance_id: int) -> FreeSpace:
    """The map of the floor an instance stands on (:func:`floor_of` its lowest point).

    With one map, that map; an instance missing from the scene gets the first map.
    """
    ins = scene.instances.get(int(instance_id))
    if len(floors) == 1 or ins is None:
        return floors[0]
    return floor_of(floors, float(ins.bounds_min[1]))


def _compute_levels(scene: Scene, cfg: FreeSpaceConfig) -> list[FreeSpace]:
    """Maps of the floor levels, most common level first (floor index not yet set)."""
    from scipy import ndimage

    lo, hi = scene.bounds
    cell = cfg.cell
    pad = cell  # one blocked cell of margin all round
    origin_x, origin_z = float(lo[0]) - pad, float(lo[2]) - pad
    cols = int(math.ceil((float(hi[0]) - origin_x + pad) / cell))
    rows = int(math.ceil((float(hi[2]) - origin_z + pad) / cell))
    if rows * cols > 60_000_000:
        raise SimViewError(
            f"scene {scene.name!r} spans {rows}x{cols} cells of {cell} m; use a larger --cell"
        )
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    xs = origin_x + (cc.ravel() + 0.5) * cell
    zs = origin_z + (rr.ravel() + 0.5) * cell
    heights, faces = _column_hits(scene, xs, zs, float(hi[1]) + 1.0, cfg.max_hits)
    ny = _face_normals_y(scene)
    levels = _floor_levels(_floor_candidates(heights, faces, scene, ny, cfg), cfg)
    no_space = SimViewError(
        f"scene {scene.name!r} has no free space: no floor cell fits a robot of radius "
        f"{cfg.robot_radius} m and height {cfg.robot_height} m; check that the scene has a floor "
        "and open space (y up, metres)"
    )
    valid = faces >= 0
    horiz = np.zeros_like(valid)
    horiz[valid] = ny[faces[valid]] >= cfg.floor_normal_y
    hz = np.nan_to_num(heights, nan=np.inf)
    disk = _robot_disk(cfg.robot_radius, cell)
    maps: list[FreeSpace] = []
    for k, level in enumerate(levels):
        on_level = valid & horiz & (np.abs(hz - level) <= cfg.step)
        floor_ok = on_level.any(axis=1).reshape(rows, cols)
        obst = _obstacle_cells(
            scene,
            level + cfg.step,
            level + cfg.robot_height,
            (origin_x, origin_z),
            (rows, cols),
            cell,
        )
        blocked = obst | ~floor_ok
        blocked[0, :] = blocked[-1, :] = True
        blocked[:, 0] = blocked[:, -1] = True
        free = ~ndimage.binary_dilation(blocked, structure=disk)
        labels, n = ndimage.label(free)
        if n == 0:
            if k == 0:
                raise no_space
            continue
        sizes = np.bincount(labels.ravel())[1:]
        keep = int(np.argmax(sizes)) + 1
        if k > 0 and sizes[keep - 1] * cell * cell < MIN_FLOOR_AREA:
            continue
        grid = labels == keep
        meta: dict[str, object] = {"scene": scene.name, "config": asdict(cfg), "regions": int(n)}
        maps.append(FreeSpace(grid, origin_x, origin_z, cell, level, meta))
    if not maps:
        raise no_space
    return maps
