"""The free-space map of one floor: :class:`FreeSpace`, its files, its picture; :func:`floor_of`.

:mod:`simview.observe.freespace` computes the maps; :func:`floor_of` tells which floor something
stands on.

Files: ``free_space.npy`` (the grid) + ``free_space.json`` (its metadata) for floor 0,
``free_space_{k}.npy/json`` for floor k ≥ 1 (:func:`floor_file_stem`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.io import atomic_path, atomic_write, write_png

FORMAT = "simview-freespace/1"

#: An object stands on the highest floor at most this far (metres) above its lowest point.
FLOOR_TOLERANCE = 0.25


def floor_file_stem(floor: int) -> str:
    """File name stem of floor ``floor``'s map: ``free_space`` for 0, ``free_space_{k}`` else."""
    return "free_space" if int(floor) == 0 else f"free_space_{int(floor)}"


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
        floor: index of the floor (0 = the lowest), see
            :func:`simview.observe.freespace.compute_floors`.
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
