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
instance or a camera stands on.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.io import atomic_path, atomic_write, write_png
from simview.render.raycast import Renderer
from simview.scene.types import Scene

FORMAT = "simview-freespace/1"

#: Smallest floor surface (m²) of a level, and of its free region, for it to count as a floor.
MIN_FLOOR_AREA = 4.0
#: Smallest floor surface of a further level, as a share of the first (most common) level's.
MIN_FLOOR_SHARE = 0.2
#: An object stands on the highest floor at most this far (metres) above its lowest point.
FLOOR_TOLERANCE = 0.25


def floor_file_stem(floor: int) -> str:
    """File name stem of floor ``floor``'s map: ``free_space`` for 0, ``free_space_{k}`` else."""
    return "free_space" if int(floor) == 0 else f"free_space_{int(floor)}"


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


@dataclass(frozen=True, eq=False)
class FreeSpace:
    """Occupancy grid of the floor: True where the robot fits.

    Attributes:
        grid: (rows, cols) bool, rows along +z, cols along +x.
        origin_x: x of the grid's lower corner in metres.
        origin_z: z of the grid's lower corner in metres.
        cell: cell side in metres.
        floor_y: floor height in metres (y up).
        meta: extra information saved with the map (config, scene name; ``floors``, the number
            of floors of the scene, when it has more than one).
        floor: index of the floor (0 = the lowest), see :func:`compute_floors`.
    """

    grid: np.ndarray
    origin_x: float
    origin_z: float
    cell: float
    floor_y: float
    meta: dict[str, object] = field(default_factory=dict)
    floor: int = 0

    def __post_init__(self) -> None:
        """Check the grid at the entry point."""
        if self.grid.ndim != 2 or self.grid.dtype != np.bool_:
            raise ValueError(f"grid must be 2D bool, got {self.grid.shape} {self.grid.dtype}")
        if not self.cell > 0:
            raise ValueError("cell must be > 0")

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols) of the grid."""
        return (int(self.grid.shape[0]), int(self.grid.shape[1]))

    @property
    def area_m2(self) -> float:
        """Free area in square metres."""
        return float(self.grid.sum()) * self.cell * self.cell

    def world_to_cell(
        self, x: float | np.ndarray, z: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cell (row, col) containing world point(s) (x, z); may lie outside the grid.

        Returns:
            (rows, cols) int64 arrays shaped like ``x``.
        """
        r = np.floor((np.asarray(z, np.float64) - self.origin_z) / self.cell).astype(np.int64)
        c = np.floor((np.asarray(x, np.float64) - self.origin_x) / self.cell).astype(np.int64)
        return r, c

    def cell_to_world(
        self, row: int | np.ndarray, col: int | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """World (x, z) in metres of the centre of cell(s) (row, col)."""
        x = self.origin_x + (np.asarray(col, np.float64) + 0.5) * self.cell
        z = self.origin_z + (np.asarray(row, np.float64) + 0.5) * self.cell
        return x, z

    def is_free(self, x: float | np.ndarray, z: float | np.ndarray) -> np.ndarray:
        """Whether world point(s) (x, z) lie in a free cell (False outside the grid)."""
        r, c = self.world_to_cell(x, z)
        rows, cols = self.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        out = np.zeros(np.shape(r), bool)
        out[inside] = self.grid[r[inside], c[inside]]
        return out

    @cached_property
    def _nearest_index(self) -> np.ndarray:
        from scipy import ndimage

        if not self.grid.any():
            raise SimViewError("free space map has no free cell")
        _, idx = ndimage.distance_transform_edt(~self.grid, return_indices=True)
        return np.asarray(idx)

    def nearest_free(
        self, x: float | np.ndarray, z: float | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Centre (x, z) in metres of the free cell nearest to world point(s) (x, z).

        Points outside the grid are first clamped to its border cells.
        """
        r, c = self.world_to_cell(x, z)
        rows, cols = self.shape
        r = np.clip(r, 0, rows - 1)
        c = np.clip(c, 0, cols - 1)
        idx = self._nearest_index
        return self.cell_to_world(idx[0][r, c], idx[1][r, c])

    def free_cells_world(self) -> np.ndarray:
        """(N, 2) float64 world (x, z) centres of all free cells, row-major order."""
        r, c = np.nonzero(self.grid)
        x, z = self.cell_to_world(r, c)
        return np.stack([x, z], axis=1)

    @property
    def floors(self) -> int:
        """Number of floors of the scene this map is one floor of."""
        n = self.meta.get("floors", 1)
        return int(n) if isinstance(n, int) else 1

    def to_json(self) -> dict[str, object]:
        """The metadata written to ``free_space.json`` (``floor`` only in a several-floor map)."""
        floor: dict[str, object] = (
            {"floor": self.floor} if self.floor != 0 or self.floors > 1 else {}
        )
        return {
            "format": FORMAT,
            **floor,
            "origin_x": self.origin_x,
            "origin_z": self.origin_z,
            "cell": self.cell,
            "floor_y": self.floor_y,
            "rows": self.shape[0],
            "cols": self.shape[1],
            "free_area_m2": self.area_m2,
            "axes": "grid[row, col]: row along +z, col along +x; "
            "cell centre = origin + (index + 0.5) * cell",
            **self.meta,
        }

    @property
    def stem(self) -> str:
        """File name stem of this floor's files (:func:`floor_file_stem`)."""
        return floor_file_stem(self.floor)

    def save(self, out_dir: str | os.PathLike[str]) -> Path:
        """Write ``{stem}.npy`` and ``{stem}.json`` atomically into ``out_dir``.

        The stem is ``free_space`` for floor 0 and ``free_space_{k}`` for floor k.
        """
        d = Path(out_dir)
        d.mkdir(parents=True, exist_ok=True)
        with atomic_path(d / f"{self.stem}.npy", suffix=".npy") as tmp:
            np.save(tmp, self.grid)
        atomic_write(d / f"{self.stem}.json", json.dumps(self.to_json(), indent=2))
        return d

    @classmethod
    def load(cls, path: str | os.PathLike[str], floor: int | None = None) -> FreeSpace:
        """Read a map saved by :meth:`save`.

        Args:
            path: a directory, or one of its ``free_space*.json`` / ``.npy`` files.
            floor: which floor of a directory (default 0; a file path names its own floor).

        Raises:
            SimViewError: missing files, invalid JSON, missing or non-finite keys, a pickled or
                non-2-D ``.npy``, or ``rows`` / ``cols`` that disagree with the grid's shape.
        """
        p = Path(path)
        if p.suffix in (".json", ".npy"):
            d, stem = p.parent, p.stem
        else:
            d, stem = p, floor_file_stem(floor or 0)
        js, npy = d / f"{stem}.json", d / f"{stem}.npy"
        if not js.is_file() or not npy.is_file():
            raise SimViewError(f"no {js.name} + {npy.name} in {d}; run `simview explore`")
        try:
            meta = json.loads(js.read_text())
        except (ValueError, OSError) as e:
            raise SimViewError(f"{js}: not valid JSON ({e})") from None
        if not isinstance(meta, dict):
            raise SimViewError(f"{js}: not a JSON object; not a free-space map")
        try:
            raw = np.load(npy, allow_pickle=False)
        except (ValueError, OSError, EOFError) as e:
            raise SimViewError(f"{npy}: not a readable .npy array ({e})") from None
        if not isinstance(raw, np.ndarray):
            raise SimViewError(f"{npy}: not a single .npy array; not a free-space map")
        if raw.ndim != 2 or raw.dtype.kind not in "biu":
            shape = raw.shape
            raise SimViewError(f"{npy}: must be a 2-D boolean grid, got {shape} {raw.dtype}")
        keys = (
            "format",
            "floor",
            "origin_x",
            "origin_z",
            "cell",
            "floor_y",
            "rows",
            "cols",
            "free_area_m2",
            "axes",
        )
        missing = [k for k in ("origin_x", "origin_z", "cell", "floor_y") if k not in meta]
        if missing:
            raise SimViewError(f"{js}: lacks {missing}; not a free-space map")
        for k, n in (("rows", 0), ("cols", 1)):
            if k in meta and validate.integer(meta[k], f"{js}: {k}") != raw.shape[n]:
                raise SimViewError(
                    f"{js}: {k} = {meta[k]} but {npy.name} has shape {raw.shape}; they disagree"
                )
        return cls(
            grid=raw.astype(bool),
            origin_x=validate.finite(meta["origin_x"], f"{js}: origin_x"),
            origin_z=validate.finite(meta["origin_z"], f"{js}: origin_z"),
            cell=validate.positive(meta["cell"], f"{js}: cell"),
            floor_y=validate.finite(meta["floor_y"], f"{js}: floor_y"),
            meta={k: v for k, v in meta.items() if k not in keys},
            floor=validate.integer(meta.get("floor", 0), f"{js}: floor", min_value=0),
        )

    @classmethod
    def load_floors(cls, path: str | os.PathLike[str]) -> list[FreeSpace]:
        """Every floor's map in a directory: ``free_space`` then ``free_space_1``, … in order.

        Raises:
            SimViewError: as :meth:`load`; or a floor's map missing while its ``floors`` says
                there are more.
        """
        d = Path(path)
        if d.suffix in (".json", ".npy"):
            d = d.parent
        out = [cls.load(d)]
        for k in range(1, out[0].floors):
            out.append(cls.load(d, floor=k))
        return out

    def to_image(
        self,
        points: np.ndarray | None = None,
        *,
        extra_points: np.ndarray | None = None,
        scale: int | None = None,
    ) -> np.ndarray:
        """Top-down picture: free cells white, blocked grey, points as red dots.

        Args:
            points: optional (N, 2) world (x, z) drawn in red.
            extra_points: optional (M, 2) world (x, z) drawn in blue (e.g. unused points).
            scale: pixels per cell (default: so the longer side is about 800 px).

        Returns:
            (rows·scale, cols·scale, 3) uint8 image; image rows follow +z, columns +x.
        """
        rows, cols = self.shape
        s = scale or max(1, min(8, 800 // max(rows, cols)))
        img = np.where(self.grid[..., None], np.uint8(245), np.uint8(90)).astype(np.uint8)
        img = np.repeat(np.repeat(np.broadcast_to(img, (rows, cols, 3)), s, 0), s, 1).copy()
        rad = max(1, s // 2 + 1)
        for pts, colour in ((extra_points, (60, 110, 230)), (points, (220, 30, 30))):
            if pts is None or len(pts) == 0:
                continue
            p = np.asarray(pts, np.float64)
            px = ((p[:, 0] - self.origin_x) / self.cell * s).astype(np.int64)
            py = ((p[:, 1] - self.origin_z) / self.cell * s).astype(np.int64)
            for dy in range(-rad, rad + 1):
                for dx in range(-rad, rad + 1):
                    if dx * dx + dy * dy > rad * rad:
                        continue
                    yy, xx = py + dy, px + dx
                    ok = (yy >= 0) & (yy < img.shape[0]) & (xx >= 0) & (xx < img.shape[1])
                    img[yy[ok], xx[ok]] = colour
        return img

    def save_png(
        self,
        path: str | os.PathLike[str],
        points: np.ndarray | None = None,
        *,
        extra_points: np.ndarray | None = None,
        scale: int | None = None,
    ) -> Path:
        """Write :meth:`to_image` as a PNG atomically."""
        image = self.to_image(points, extra_points=extra_points, scale=scale)
        return write_png(path, image, compress_level=3)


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


def floor_of(
    floors: Sequence[FreeSpace], y: float, tolerance: float = FLOOR_TOLERANCE
) -> FreeSpace:
    """The floor something at height ``y`` stands on: the highest with ``floor_y <= y + tolerance``.

    Args:
        floors: the maps of a scene's floors (any order; not empty).
        y: an object's lowest point (its ``bounds_min`` y) or a camera's height, metres.
        tolerance: how far an object may sink below its floor (default :data:`FLOOR_TOLERANCE`).

    Returns:
        That floor's map; the lowest floor when ``y`` is below all of them.
    """
    if not floors:
        raise SimViewError("no floor: the free-space map list is empty")
    order = sorted(floors, key=lambda m: m.floor_y)
    below = [m for m in order if m.floor_y <= y + tolerance]
    return below[-1] if below else order[0]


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
