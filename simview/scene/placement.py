"""Placing furniture in a home: occupancy grids, collision and connectivity tests.

A :class:`Furnisher` keeps, per home, the floor the robot may use (``inside``), the floor blocked
by walls and furniture inflated by the robot's radius (``inflated``), the floor in front of doors
(``reserved``) and the boxes already placed. :meth:`Furnisher.place` puts a group of
:class:`Piece` (an object and what stands on it) against a wall, in a corner, anywhere, or on a
wall, and accepts a pose only when it collides with nothing and leaves the free space connected.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from scipy import ndimage

from simview.scene import furniture as fu
from simview.scene.builder import MeshBuilder
from simview.scene.home_config import HomeConfig
from simview.scene.layout import Room

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

#: A parameter record of a furniture sampler (a frozen dataclass).
P = TypeVar("P", bound="DataclassInstance")


@dataclass
class Piece:
    """One object of a group: its parts, category and pose in the group's frame."""

    parts: fu.Parts
    category: str
    local: np.ndarray  # (4, 4) piece -> group frame
    on_floor: bool = True  # an obstacle on the floor (False: on top of another piece, or on a wall)
    flat: bool = False  # a rug: others may stand on it
    look: tuple[object, ...] | None = None


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the box ``lo``..``hi``."""
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def transformed_box(m: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of the box ``lo``..``hi`` moved by the (4, 4) matrix ``m``."""
    c = box_corners(lo, hi) @ m[:3, :3].T + m[:3, 3]
    return c.min(0), c.max(0)


class Furnisher:
    """Mutable state while furnishing one home."""

    CELL = 0.05
    WALL_INFLATE = 0.2
    FURN_INFLATE = 0.25

    def __init__(
        self,
        rng: np.random.Generator,
        cfg: HomeConfig,
        builder: MeshBuilder,
        pal: fu.Palette,
        rooms: list[Room],
        interiors: list[tuple[float, float, float, float]],
        width: float,
        depth: float,
    ) -> None:
        self.rng, self.cfg, self.builder, self.pal = rng, cfg, builder, pal
        self.rooms, self.interiors = rooms, interiors
        self.ox, self.oz = -0.3, -0.3
        self.nx = int(math.ceil((width + 0.6) / self.CELL))
        self.nz = int(math.ceil((depth + 0.6) / self.CELL))
        self.inside = np.zeros((self.nz, self.nx), bool)
        self._fill(self.inside, 0.1, 0.1, width - 0.1, depth - 0.1)
        self.inflated = np.zeros_like(self.inside)
        self.reserved = np.zeros_like(self.inside)
        self.boxes: list[tuple[np.ndarray, np.ndarray, bool]] = []
        self.keepout: list[tuple[np.ndarray, np.ndarray]] = []
        self.looks: dict[str, set[tuple[object, ...]]] = {}
        self.counts: dict[str, int] = {}

    # grid helpers
    def _slices(self, x0: float, z0: float, x1: float, z1: float) -> tuple[slice, slice]:
        c0 = max(0, int(math.floor((x0 - self.ox) / self.CELL)))
        c1 = min(self.nx, int(math.ceil((x1 - self.ox) / self.CELL)))
        r0 = max(0, int(math.floor((z0 - self.oz) / self.CELL)))
        r1 = min(self.nz, int(math.ceil((z1 - self.oz) / self.CELL)))
        return slice(r0, max(r0, r1)), slice(c0, max(c0, c1))

    def _fill(self, grid: np.ndarray, x0: float, z0: float, x1: float, z1: float) -> None:
        grid[self._slices(x0, z0, x1, z1)] = True

    def add_static(self, x0: float, z0: float, x1: float, z1: float) -> None:
        """A wall piece or door jamb on the floor."""
        r = self.WALL_INFLATE
        self._fill(self.inflated, x0 - r, z0 - r, x1 + r, z1 + r)

    def add_keepout(self, x0: float, z0: float, x1: float, z1: float) -> None:
        """Floor in front of a door: nothing may stand here."""
        self._fill(self.reserved, x0, z0, x1, z1)
        self.keepout.append((np.array([x0, 0.0, z0]), np.array([x1, self.cfg.wall_height, z1])))

    def connected(self, grid: np.ndarray | None = None) -> bool:
        """Whether the robot's free space (inside, not inflated) is one region."""
        free = self.inside & ~(self.inflated if grid is None else grid)
        lab, n = ndimage.label(free)
        if n <= 1:
            return n == 1
        sizes = np.bincount(lab.ravel())[1:]
        return int((sizes >= 8).sum()) == 1

    # placement
    def _world_boxes(
        self, pieces: list[Piece], bounds: list[tuple[np.ndarray, np.ndarray]], m: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        return [
            transformed_box(m @ p.local, lo, hi) for p, (lo, hi) in zip(pieces, bounds, strict=True)
        ]

    def _ok(
        self, pieces: list[Piece], world: list[tuple[np.ndarray, np.ndarray]], room: int
    ) -> np.ndarray | None:
        ix0, iz0, ix1, iz1 = self.interiors[room]
        eps = 1e-4
        grid = None
        for p, (lo, hi) in zip(pieces, world, strict=True):
            if lo[0] < ix0 - eps or lo[2] < iz0 - eps or hi[0] > ix1 + eps or hi[2] > iz1 + eps:
                return None
            if hi[1] > self.cfg.wall_height - 0.02:
                return None
            for klo, khi in self.keepout:
                if np.all(lo < khi) and np.all(hi > klo):
                    return None
            for blo, bhi, bflat in self.boxes:
                if bflat != p.flat:  # rugs only collide with rugs
                    continue
                if np.all(lo < bhi - eps) and np.all(hi > blo + eps):
                    return None
            if p.on_floor and not p.flat:
                sl = self._slices(lo[0], lo[2], hi[0], hi[2])
                if self.reserved[sl].any():
                    return None
                if grid is None:
                    grid = self.inflated.copy()
                r = self.FURN_INFLATE
                grid[self._slices(lo[0] - r, lo[2] - r, hi[0] + r, hi[2] + r)] = True
        if grid is not None and not self.connected(grid):
            return None
        return grid if grid is not None else self.inflated

    def place(
        self,
        pieces: list[Piece],
        room: int,
        mode: str,
        *,
        side: int | None = None,
        height: float = 0.0,
        tries: int = 60,
        free_yaw: bool = False,
    ) -> int | None:
        """Place a group of pieces in a room; returns the wall side used (0..3) or None on failure.

        Modes: ``wall`` (back against a wall), ``corner`` (against a wall, near its end),
        ``center`` (anywhere), ``mount`` (on a wall at ``height``, off the floor).
        """
        bounds = [p.parts.b.vertex_bounds() for p in pieces]
        glo = np.min(
            [
                transformed_box(p.local, lo, hi)[0]
                for p, (lo, hi) in zip(pieces, bounds, strict=True)
            ],
            axis=0,
        )
        ghi = np.max(
            [
                transformed_box(p.local, lo, hi)[1]
                for p, (lo, hi) in zip(pieces, bounds, strict=True)
            ],
            axis=0,
        )
        ix0, iz0, ix1, iz1 = self.interiors[room]
        rng = self.rng
        gap = 0.012
        for t in range(tries):
            if mode == "center":
                yaw = float(rng.uniform(0, 360)) if free_yaw else 90.0 * int(rng.integers(4))
                rot = fu.rot_y(yaw)
                lo, hi = transformed_box(fu.affine(rot), glo, ghi)
                ax0, ax1 = ix0 - lo[0] + 0.3, ix1 - hi[0] - 0.3
                az0, az1 = iz0 - lo[2] + 0.3, iz1 - hi[2] - 0.3
                if ax0 > ax1 or az0 > az1:
                    ax0, ax1 = ix0 - lo[0], ix1 - hi[0]
                    az0, az1 = iz0 - lo[2], iz1 - hi[2]
                    if ax0 > ax1 or az0 > az1:
                        return None
                if t < tries // 3:  # first try near the room centre
                    cx, cz = (ax0 + ax1) / 2, (az0 + az1) / 2
                    px = float(np.clip(cx + rng.normal(0, 0.25 * (ax1 - ax0) + 1e-3), ax0, ax1))
                    pz = float(np.clip(cz + rng.normal(0, 0.25 * (az1 - az0) + 1e-3), az0, az1))
                else:
                    px, pz = float(rng.uniform(ax0, ax1)), float(rng.uniform(az0, az1))
                s = -1
            else:
                s = int(rng.integers(4)) if side is None or (t >= tries // 2) else side
                yaw = (0.0, 180.0, 90.0, -90.0)[s]  # sides: 0 = z0 wall, 1 = z1, 2 = x0, 3 = x1
                rot = fu.rot_y(yaw)
                lo, hi = transformed_box(fu.affine(rot), glo, ghi)
                along_x = s in (0, 1)
                a0 = (ix0 - lo[0]) if along_x else (iz0 - lo[2])
                a1 = (ix1 - hi[0]) if along_x else (iz1 - hi[2])
                if a0 > a1:
                    continue
                if mode == "corner" and rng.random() < 0.85:
                    u = a0 + gap if rng.random() < 0.5 else a1 - gap
                else:
                    u = float(rng.uniform(a0, a1))
                if s == 0:
                    px, pz = u, iz0 + gap - lo[2]
                elif s == 1:
                    px, pz = u, iz1 - gap - hi[2]
                elif s == 2:
                    px, pz = ix0 + gap - lo[0], u
                else:
                    px, pz = ix1 - gap - hi[0], u
            m = fu.affine(rot, (px, height, pz))
            world = self._world_boxes(pieces, bounds, m)
            grid = self._ok(pieces, world, room)
            if grid is None:
                continue
            self.inflated = grid
            for p, (wlo, whi) in zip(pieces, world, strict=True):
                self.boxes.append((wlo, whi, p.flat))
                iid = self.builder.add_instance(p.category, region=room)
                self.builder.add_builder(p.parts.b, iid, matrix=m @ p.local)
                self.counts[p.category] = self.counts.get(p.category, 0) + 1
                if p.look is not None:
                    self.looks.setdefault(p.category, set()).add(p.look)
            return s
        return None

    def fresh(self, category: str, sample: Callable[[], P]) -> P:
        """Sample parameters until their discrete look is new for the category."""
        seen = self.looks.get(category, set())
        p = sample()
        for _ in range(8):
            if look_of(p) not in seen:
                break
            p = sample()
        return p


def look_of(p: DataclassInstance) -> tuple[object, ...]:
    """The discrete signature of a parameter record (styles and materials, not sizes or seeds)."""
    out: list[object] = [type(p).__name__]
    for f in dataclasses.fields(p):
        v = getattr(p, f.name)
        if f.name in ("seed", "screen_mat") or isinstance(v, float):
            continue
        out.append(v)
    return tuple(out)


def single_piece(
    parts: fu.Parts,
    category: str,
    look: tuple[object, ...] | None = None,
    *,
    on_floor: bool = True,
    flat: bool = False,
) -> Piece:
    """A group of one piece in its own frame."""
    return Piece(parts, category, np.eye(4), on_floor=on_floor, flat=flat, look=look)
