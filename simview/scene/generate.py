"""Procedural homes: SimView's embedded default world.

``generate_home(seed)`` builds a single-floor home of 3-6 rooms (walls with door openings,
floors, ceilings) furnished with the six InstanceImageNav goal categories (``bed``, ``chair``,
``couch``, ``tv``, ``toilet``, ``plant``) and distractors (table, cabinet, lamp, shelf, rug,
refrigerator, sink, bathtub, picture). Furniture is built from parametrised parts
(:mod:`simview.scene.furniture`) with procedural textures (:mod:`simview.scene.textures`).

Coordinates: right-handed, metres, y up, floor at y = 0. The home occupies x, z >= 0.
Only ``numpy.random.default_rng`` drives the randomness: the same seed gives identical arrays.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from simview.errors import SimViewError
from simview.scene import furniture as fu
from simview.scene import textures as tx
from simview.scene.builder import MeshBuilder
from simview.scene.types import Scene

log = logging.getLogger(__name__)

_DEFAULT_MIN_GOALS = (
    ("bed", 1),
    ("chair", 3),
    ("couch", 3),
    ("tv", 3),
    ("toilet", 1),
    ("plant", 3),
)


@dataclass(frozen=True)
class HomeConfig:
    """Parameters of a generated home.

    Attributes:
        min_rooms: fewest rooms (>= 3: living room, bedroom, bathroom are always present).
        max_rooms: most rooms (<= 6).
        min_area: smallest floor area in m² (footprint to the outer walls' centre lines).
        max_area: largest floor area in m².
        wall_height: floor-to-ceiling height in metres.
        door_height: height of door openings in metres (clear height is 5 cm less: the frame).
        door_width: (min, max) width of door openings in metres (clear width is 8 cm less).
        min_goal_counts: (category, minimum instances) the home must contain.
        texture_size: side in pixels of the large textures (fabrics use half).
        max_attempts: layouts tried before giving up.
    """

    min_rooms: int = 3
    max_rooms: int = 6
    min_area: float = 60.0
    max_area: float = 130.0
    wall_height: float = 2.6
    door_height: float = 2.1
    door_width: tuple[float, float] = (1.0, 1.2)
    min_goal_counts: tuple[tuple[str, int], ...] = _DEFAULT_MIN_GOALS
    texture_size: int = 256
    max_attempts: int = 60

    def __post_init__(self) -> None:
        """Reject impossible configurations."""
        if not 3 <= self.min_rooms <= self.max_rooms <= 6:
            raise SimViewError(
                "rooms must satisfy 3 <= min_rooms <= max_rooms <= 6, "
                f"got {self.min_rooms}..{self.max_rooms}"
            )
        if not 20.0 <= self.min_area <= self.max_area <= 300.0:
            raise SimViewError(
                f"floor area range {self.min_area}..{self.max_area} m² "
                "must lie in 20..300 and be ordered"
            )
        if not 2.2 <= self.door_height + 0.1 <= self.wall_height <= 5.0:
            raise SimViewError(
                "wall_height must be in [door_height + 0.1, 5] m and door_height >= 2.1 m"
            )
        if not 0.9 <= self.door_width[0] <= self.door_width[1] <= 2.0:
            raise SimViewError(f"door_width {self.door_width} must be ordered within 0.9..2.0 m")
        if not 32 <= self.texture_size <= 1024:
            raise SimViewError(f"texture_size must be in 32..1024 px, got {self.texture_size}")
        if self.max_attempts < 1:
            raise SimViewError("max_attempts must be >= 1")


@dataclass(frozen=True)
class Room:
    """One room: its cell rectangle (to the wall centre lines) and its kind."""

    index: int
    kind: str
    x0: float
    z0: float
    x1: float
    z1: float

    @property
    def area(self) -> float:
        """Floor area in m² to the wall centre lines."""
        return (self.x1 - self.x0) * (self.z1 - self.z0)


@dataclass(frozen=True)
class Door:
    """A door opening in the wall line ``axis`` = c (``"x"``: the line x = c, opening along z)."""

    axis: str
    c: float
    a: float
    b: float
    rooms: tuple[int, int]


@dataclass
class _WallLine:
    axis: str  # "x": line x = c spanning z in [lo, hi]; "z": line z = c spanning x
    c: float
    lo: float
    hi: float
    thickness: float
    openings: list[tuple[float, float]] = field(default_factory=list)


class _GenerationFailed(Exception):
    pass


# --------------------------------------------------------------------------- layout

_MIN_SIDE = 2.3


def _layout(
    rng: np.random.Generator, cfg: HomeConfig
) -> tuple[
    float, float, list[tuple[float, float, float, float]], list[tuple[str, float, float, float]]
]:
    area = rng.uniform(cfg.min_area, cfg.max_area)
    aspect = rng.uniform(1.0, 1.6)
    w = math.sqrt(area * aspect)
    d = area / w
    if rng.random() < 0.5:
        w, d = d, w
    w, d = round(w, 2), round(d, 2)
    # about one room per 20-25 m², within the configured range
    n_rooms = int(np.clip(int(area / 21.0) + int(rng.integers(0, 2)), cfg.min_rooms, cfg.max_rooms))
    rects = [(0.0, 0.0, w, d)]
    cuts: list[tuple[str, float, float, float]] = []
    while len(rects) < n_rooms:
        order = sorted(
            range(len(rects)),
            key=lambda i: -(rects[i][2] - rects[i][0]) * (rects[i][3] - rects[i][1]),
        )
        done = False
        for i in order:
            x0, z0, x1, z1 = rects[i]
            sx, sz = x1 - x0, z1 - z0
            axis = "x" if sx >= sz else "z"
            if 0.8 < sx / sz < 1.25 and rng.random() < 0.5:
                axis = "z" if axis == "x" else "x"
            span = sx if axis == "x" else sz
            if span < 2 * _MIN_SIDE:
                axis = "z" if axis == "x" else "x"
                span = sx if axis == "x" else sz
                if span < 2 * _MIN_SIDE:
                    continue
            lo = max(_MIN_SIDE / span, 0.3)
            f = rng.uniform(lo, 1 - lo)
            if len(rects) == n_rooms - 1:  # the last split cuts off a small room (the bathroom)
                f = rng.uniform(_MIN_SIDE, _MIN_SIDE + 0.6) / span
                if rng.random() < 0.5:
                    f = 1 - f
            if axis == "x":
                c = round(x0 + f * sx, 2)
                rects[i : i + 1] = [(x0, z0, c, z1), (c, z0, x1, z1)]
                cuts.append(("x", c, z0, z1))
            else:
                c = round(z0 + f * sz, 2)
                rects[i : i + 1] = [(x0, z0, x1, c), (x0, c, x1, z1)]
                cuts.append(("z", c, x0, x1))
            done = True
            break
        if not done:
            raise _GenerationFailed("cannot split further")
    return w, d, rects, cuts


def _assign_kinds(
    rng: np.random.Generator, rects: list[tuple[float, float, float, float]]
) -> list[str]:
    areas = [(r[2] - r[0]) * (r[3] - r[1]) for r in rects]
    order = sorted(range(len(rects)), key=lambda i: (areas[i], i))
    kinds = [""] * len(rects)
    kinds[order[-1]] = "living"
    kinds[order[0]] = "bathroom"
    rest = order[1:-1]
    extra = ["bedroom", "kitchen", "study", "hall"]
    pool = ["bedroom", "kitchen"] + [str(k) for k in rng.permutation(extra[2:])] + ["bedroom"]
    # the largest remaining rooms get the bedroom, then kitchen / study / hall in random order
    for j, i in enumerate(reversed(rest)):
        kinds[i] = pool[j] if j < len(pool) else "bedroom"
    # a hall is only a hall when it is narrow; otherwise make it a study
    for i in rest:
        x0, z0, x1, z1 = rects[i]
        if kinds[i] == "hall" and min(x1 - x0, z1 - z0) > 3.2:
            kinds[i] = "study" if "study" not in kinds else "bedroom"
    return kinds


def _doors(
    rng: np.random.Generator,
    cfg: HomeConfig,
    rects: list[tuple[float, float, float, float]],
    kinds: list[str],
    cuts: list[tuple[str, float, float, float]],
) -> list[Door]:
    doors: list[Door] = []
    n_doors = [0] * len(rects)
    for axis, c, lo, hi in cuts:
        cands = []
        for i, ri in enumerate(rects):
            for j, rj in enumerate(rects):
                if axis == "x" and abs(ri[2] - c) < 1e-6 and abs(rj[0] - c) < 1e-6:
                    a, b = max(ri[1], rj[1], lo), min(ri[3], rj[3], hi)
                elif axis == "z" and abs(ri[3] - c) < 1e-6 and abs(rj[1] - c) < 1e-6:
                    a, b = max(ri[0], rj[0], lo), min(ri[2], rj[2], hi)
                else:
                    continue
                if b - a >= cfg.door_width[1] + 0.7:
                    wgt = 1.0
                    for k in (i, j):
                        if kinds[k] == "bathroom":
                            wgt *= 0.02 if n_doors[k] else 0.3
                        if kinds[k] in ("living", "hall"):
                            wgt *= 3.0
                    cands.append((wgt, i, j, a, b))
        if not cands:
            raise _GenerationFailed("no wall long enough for a door")
        wts = np.array([cd[0] for cd in cands])
        _, i, j, a, b = cands[int(rng.choice(len(cands), p=wts / wts.sum()))]
        dw = rng.uniform(*cfg.door_width)
        mid = rng.uniform(a + 0.35 + dw / 2, b - 0.35 - dw / 2)
        doors.append(Door(axis, c, round(mid - dw / 2, 3), round(mid + dw / 2, 3), (i, j)))
        n_doors[i] += 1
        n_doors[j] += 1
    return doors


# --------------------------------------------------------------------------- placement


@dataclass
class _Piece:
    parts: fu.Parts
    category: str
    local: np.ndarray  # (4, 4) piece -> group frame
    on_floor: bool = True  # an obstacle on the floor (False: on top of another piece, or on a wall)
    flat: bool = False  # a rug: others may stand on it
    look: tuple[object, ...] | None = None


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _aabb(m: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = _corners(lo, hi) @ m[:3, :3].T + m[:3, 3]
    return c.min(0), c.max(0)


class _Home:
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
        self.rng, self.cfg, self.b, self.pal = rng, cfg, builder, pal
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
        self, pieces: list[_Piece], bounds: list[tuple[np.ndarray, np.ndarray]], m: np.ndarray
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        return [_aabb(m @ p.local, lo, hi) for p, (lo, hi) in zip(pieces, bounds, strict=True)]

    def _ok(
        self, pieces: list[_Piece], world: list[tuple[np.ndarray, np.ndarray]], room: int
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
        pieces: list[_Piece],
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
            [_aabb(p.local, lo, hi)[0] for p, (lo, hi) in zip(pieces, bounds, strict=True)], axis=0
        )
        ghi = np.max(
            [_aabb(p.local, lo, hi)[1] for p, (lo, hi) in zip(pieces, bounds, strict=True)], axis=0
        )
        ix0, iz0, ix1, iz1 = self.interiors[room]
        rng = self.rng
        gap = 0.012
        for t in range(tries):
            if mode == "center":
                yaw = float(rng.uniform(0, 360)) if free_yaw else 90.0 * int(rng.integers(4))
                rot = fu.rot_y(yaw)
                lo, hi = _aabb(fu.affine(rot), glo, ghi)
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
                lo, hi = _aabb(fu.affine(rot), glo, ghi)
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
                iid = self.b.add_instance(p.category, region=room)
                self.b.add_builder(p.parts.b, iid, matrix=m @ p.local)
                self.counts[p.category] = self.counts.get(p.category, 0) + 1
                if p.look is not None:
                    self.looks.setdefault(p.category, set()).add(p.look)
            return s
        return None

    def fresh(self, category: str, sample: Callable[[], object]) -> object:
        """Sample parameters until their discrete look is new for the category."""
        seen = self.looks.get(category, set())
        p = sample()
        for _ in range(8):
            if _look(p) not in seen:
                break
            p = sample()
        return p


def _look(p: object) -> tuple[object, ...]:
    """The discrete signature of a parameter record (styles and materials, not sizes or seeds)."""
    out: list[object] = [type(p).__name__]
    for f in dataclasses.fields(p):  # type: ignore[arg-type]
        v = getattr(p, f.name)
        if f.name in ("seed", "screen_mat") or isinstance(v, float):
            continue
        out.append(v)
    return tuple(out)


def _one(
    parts: fu.Parts,
    category: str,
    look: tuple[object, ...] | None = None,
    *,
    on_floor: bool = True,
    flat: bool = False,
) -> _Piece:
    return _Piece(parts, category, np.eye(4), on_floor=on_floor, flat=flat, look=look)


# --------------------------------------------------------------------------- item factories


class _Factory:
    """Builds the groups of pieces each room asks for."""

    def __init__(self, home: _Home) -> None:
        self.h = home
        self.rng = home.rng
        self.pal = home.pal

    def chair(self, kind: str) -> list[_Piece]:
        p = self.h.fresh("chair", lambda: fu.sample_chair(self.rng, self.pal, kind))
        return [_one(fu.build_chair(p, self.pal), "chair", _look(p))]  # type: ignore[arg-type]

    def couch(self, small: bool = False) -> list[_Piece]:
        p = self.h.fresh("couch", lambda: fu.sample_couch(self.rng, self.pal, small))
        return [_one(fu.build_couch(p, self.pal), "couch", _look(p))]  # type: ignore[arg-type]

    def plant(self, small: bool = False) -> list[_Piece]:
        p = self.h.fresh("plant", lambda: fu.sample_plant(self.rng, self.pal, small))
        return [_one(fu.build_plant(p, self.pal), "plant", _look(p))]  # type: ignore[arg-type]

    def tv(self, wall: bool, max_w: float = 1.4) -> list[_Piece]:
        p = self.h.fresh("tv", lambda: fu.sample_tv(self.rng, self.pal, wall, max_w))
        return [_one(fu.build_tv(p, self.pal), "tv", _look(p), on_floor=not wall)]  # type: ignore[arg-type]

    def toilet(self) -> list[_Piece]:
        p = self.h.fresh("toilet", lambda: fu.sample_toilet(self.rng, self.pal))
        return [_one(fu.build_toilet(p, self.pal), "toilet", _look(p))]  # type: ignore[arg-type]

    def bed(self, max_width: float, n_stands: int) -> list[_Piece]:
        p: fu.BedParams = self.h.fresh("bed", lambda: fu.sample_bed(self.rng, self.pal, max_width))  # type: ignore[assignment]
        bed = fu.build_bed(p, self.pal)
        blo, bhi = bed.b.vertex_bounds()
        pieces = [_one(bed, "bed", _look(p))]
        ns = fu.sample_cabinet(self.rng, self.pal, "nightstand")
        for k in range(n_stands):
            sx = (-1, 1)[k]
            stand = fu.build_cabinet(ns, self.pal)
            slo, shi = stand.b.vertex_bounds()
            x = (bhi[0] + 0.05 - slo[0]) if sx > 0 else (blo[0] - 0.05 - shi[0])
            local = fu.affine(None, (x, 0.0, blo[2] - slo[2]))
            pieces.append(_Piece(stand, "cabinet", local))
            if self.rng.random() < 0.75:
                lp = fu.sample_lamp(self.rng, self.pal, "table")
                lamp = fu.build_lamp(lp, self.pal)
                pieces.append(
                    _Piece(
                        lamp,
                        "lamp",
                        local @ fu.affine(None, (0, ns.h + 0.001, -0.02)),
                        on_floor=False,
                    )
                )
        return pieces

    def on_top(
        self, base: fu.Parts, base_cat: str, top_h: float, extras: list[tuple[list[_Piece], float]]
    ) -> list[_Piece]:
        """A base piece with pieces standing on it at x offsets (fractions of its half width).

        An extra that would overlap one already on the base (along x) is left out.
        """
        lo, hi = base.b.vertex_bounds()
        pieces = [_one(base, base_cat)]
        taken: list[tuple[float, float]] = []
        for group, frac in extras:
            for p in group:
                plo, phi = p.parts.b.vertex_bounds()
                half = max(0.0, (hi[0] - lo[0]) / 2 - (phi[0] - plo[0]) / 2 - 0.02)
                z = (lo[2] + hi[2]) / 2 - (plo[2] + phi[2]) / 2
                x = (lo[0] + hi[0]) / 2 - (plo[0] + phi[0]) / 2 + frac * half
                span = (x + plo[0] - 0.02, x + phi[0] + 0.02)
                if any(span[0] < b and span[1] > a for a, b in taken):
                    continue
                taken.append(span)
                p.local = fu.affine(None, (x, top_h + 0.001, z)) @ p.local
                p.on_floor = False
                pieces.append(p)
        return pieces

    def cabinet(self, kind: str, w: float | None = None) -> tuple[fu.Parts, fu.CabinetParams]:
        p = fu.sample_cabinet(self.rng, self.pal, kind, w)
        return fu.build_cabinet(p, self.pal), p

    def tv_unit(self, max_w: float) -> list[_Piece]:
        cab, cp = self.cabinet("sideboard", min(max_w, float(self.rng.uniform(1.2, 1.8))))
        tv = self.tv(False, max_w=min(1.4, cp.w * 0.9))
        extras = [(tv, float(self.rng.uniform(-0.2, 0.2)))]
        if self.rng.random() < 0.4 and cp.w > 1.3:
            extras.append((self.plant(small=True), 1.0 if self.rng.random() < 0.5 else -1.0))
        return self.on_top(cab, "cabinet", cp.h, extras)

    def dining(self, n_chairs: int, max_len: float) -> list[_Piece]:
        length = min(max_len, 0.7 + 0.6 * ((n_chairs + 1) // 2) + float(self.rng.uniform(0, 0.3)))
        tp = fu.sample_table(self.rng, self.pal, "dining", w=max(length, 0.9))
        table = fu.build_table(tp, self.pal)
        pieces = [_one(table, "table")]
        base: fu.ChairParams = self.h.fresh(
            "chair", lambda: fu.sample_chair(self.rng, self.pal, "dining")
        )  # type: ignore[assignment]
        fabrics = [int(i) for i in self.rng.permutation(self.pal.n("fabric"))]
        seats: list[tuple[float, float]] = []
        if tp.round_top:
            seats = [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)][: min(n_chairs, 4)]
        else:
            per_side = (n_chairs + 1) // 2
            for k in range(n_chairs):
                side = 1.0 if k % 2 == 0 else -1.0
                slot = k // 2
                xs = np.linspace(-tp.w / 2, tp.w / 2, per_side + 2)[1:-1]
                seats.append((float(xs[slot % len(xs)]), side))
        for k, (x, side) in enumerate(seats):
            fab = self.pal.get("fabric", fabrics[k % len(fabrics)])
            cp = dataclasses.replace(
                base,
                seat_mat=fab,
                back_mat=fab if base.back == "upholstered" else base.back_mat,
                cushion=base.cushion,
            )
            chair = fu.build_chair(cp, self.pal)
            clo, chi = chair.b.vertex_bounds()
            if tp.round_top and side == 0.0:
                sx = int(x)
                local = fu.affine(fu.rot_y(-90 * sx), (sx * (tp.w / 2 + 0.05 + chi[2]), 0, 0))
            elif tp.round_top:
                local = fu.affine(
                    fu.rot_y(0 if side < 0 else 180), (0, 0, side * (tp.w / 2 + 0.05 + chi[2]))
                )
            else:
                local = fu.affine(
                    fu.rot_y(0 if side < 0 else 180), (x, 0, side * (tp.d / 2 + 0.05 + chi[2]))
                )
            pieces.append(_Piece(chair, "chair", local, look=_look(cp)))
        if self.rng.random() < 0.45:
            for p in self.plant(small=True):
                p.local = (
                    fu.affine(None, (float(self.rng.uniform(-0.2, 0.2)) * tp.w, tp.h + 0.001, 0))
                    @ p.local
                )
                p.on_floor = False
                pieces.append(p)
        return pieces

    def desk(self) -> list[_Piece]:
        tp = fu.sample_table(self.rng, self.pal, "desk")
        desk = fu.build_table(tp, self.pal)
        pieces = [_one(desk, "table")]
        chair = self.chair("office" if self.rng.random() < 0.7 else "dining")[0]
        clo, chi = chair.parts.b.vertex_bounds()
        chair.local = fu.affine(
            fu.rot_y(180 + float(self.rng.uniform(-20, 20))),
            (float(self.rng.uniform(-0.15, 0.15)), 0, tp.d / 2 + 0.12 + chi[2]),
        )
        pieces.append(chair)
        if self.rng.random() < 0.6:
            lamp = fu.build_lamp(fu.sample_lamp(self.rng, self.pal, "table"), self.pal)
            pieces.append(
                _Piece(
                    lamp,
                    "lamp",
                    fu.affine(None, (tp.w / 2 - 0.15, tp.h + 0.001, -tp.d / 2 + 0.15)),
                    on_floor=False,
                )
            )
        return pieces

    def counter(self, w: float) -> list[_Piece]:
        cab, cp = self.cabinet("counter", w)
        sink = fu.build_sink(
            0.6, 0.5, self.pal.get("metal", 3), self.pal.get("metal", 0), self.pal, vessel=False
        )
        frac = -0.6 if cp.hob else float(self.rng.uniform(-0.5, 0.5))
        return self.on_top(cab, "cabinet", cp.h, [([_one(sink, "sink")], frac)])

    def vanity(self) -> list[_Piece]:
        cab, cp = self.cabinet("vanity")
        sink = fu.build_sink(
            min(0.5, cp.w * 0.8),
            cp.d * 0.9,
            self.pal.get("ceramic", 0),
            self.pal.get("metal", 3),
            self.pal,
            vessel=self.rng.random() < 0.5,
        )
        return self.on_top(cab, "cabinet", cp.h, [([_one(sink, "sink")], 0.0)])

    def simple(self, category: str, parts: fu.Parts) -> list[_Piece]:
        return [_one(parts, category)]

    def rug(self, w: float, d: float) -> list[_Piece]:
        cols = self.rng.uniform(40, 220, (int(self.rng.integers(2, 5)), 3))

        def img(r: np.random.Generator) -> np.ndarray:
            return tx.rug(r, cols, 256, 192)

        mat = self.pal.unique("rug", img)
        return [_one(fu.build_rug(w, d, mat, self.pal), "rug", flat=True)]

    def picture(self) -> list[_Piece]:
        w, hh = float(self.rng.uniform(0.35, 1.0)), float(self.rng.uniform(0.3, 0.8))

        def img(r: np.random.Generator) -> np.ndarray:
            return tx.painting(r, 128, 128)

        art = self.pal.unique("painting", img)
        frame = (
            self.pal.get("wood", int(self.rng.integers(6)))
            if self.rng.random() < 0.6
            else self.pal.get("paint", int(self.rng.integers(2)))
        )
        return [_one(fu.build_picture(w, hh, frame, art, self.pal), "picture", on_floor=False)]

    def lamp(self, kind: str) -> list[_Piece]:
        return [_one(fu.build_lamp(fu.sample_lamp(self.rng, self.pal, kind), self.pal), "lamp")]

    def shelf(self, short: bool = False) -> list[_Piece]:
        return [_one(fu.build_shelf(fu.sample_shelf(self.rng, self.pal, short), self.pal), "shelf")]

    def table(self, kind: str, extras: bool = True) -> list[_Piece]:
        tp = fu.sample_table(self.rng, self.pal, kind)
        t = fu.build_table(tp, self.pal)
        pieces = [_one(t, "table")]
        if extras and kind == "side":
            if self.rng.random() < 0.5:
                pieces += self.on_top(t, "table", tp.h, [(self.lamp("table"), 0.0)])[1:]
            elif self.rng.random() < 0.6:
                pieces += self.on_top(t, "table", tp.h, [(self.plant(small=True), 0.0)])[1:]
        return pieces

    def fridge(self) -> list[_Piece]:
        body = (
            self.pal.get("metal", 0)
            if self.rng.random() < 0.5
            else self.pal.get("paint", int(self.rng.choice([0, 1, 2])))
        )
        f = fu.build_fridge(
            float(self.rng.uniform(0.6, 0.8)),
            0.66,
            float(self.rng.uniform(1.7, 1.95)),
            body,
            self.pal.get("metal", 3),
            self.pal,
        )
        return [_one(f, "refrigerator")]

    def bathtub(self, w: float) -> list[_Piece]:
        return [
            _one(
                fu.build_bathtub(
                    w,
                    float(self.rng.uniform(0.7, 0.8)),
                    float(self.rng.uniform(0.5, 0.58)),
                    self.pal.get("ceramic", 0),
                    self.pal,
                ),
                "bathtub",
            )
        ]


# --------------------------------------------------------------------------- programmes

_Item = tuple[str, Callable[[], list[_Piece]], str, dict[str, object]]


def _programme(
    rng: np.random.Generator, fac: _Factory, room: Room, interior: tuple[float, float, float, float]
) -> tuple[list[_Item], list[_Item]]:
    """(required, optional) items of a room: (tag, factory, mode, placement kwargs)."""
    ix0, iz0, ix1, iz1 = interior
    w, d = ix1 - ix0, iz1 - iz0
    short, long_ = min(w, d), max(w, d)
    area = w * d
    req: list[_Item] = []
    opt: list[_Item] = []
    r = rng.random
    k = room.kind
    if k == "living":
        if r() < 0.75:
            opt.append(("rug", lambda: fac.rug(min(2.6, w * 0.5), min(1.9, d * 0.5)), "center", {}))
        if r() < 0.6:
            req.append(
                ("tv", lambda: fac.tv_unit(min(1.8, long_ * 0.45)), "wall", {"tag_side": "tv"})
            )
        else:
            req.append(
                (
                    "tv",
                    lambda: fac.tv(True),
                    "mount",
                    {"height": float(rng.uniform(0.8, 1.1)), "tag_side": "tv"},
                )
            )
            if r() < 0.6:
                opt.append(
                    (
                        "cab",
                        lambda: fac.simple("cabinet", fac.cabinet("sideboard")[0]),
                        "wall",
                        {"side": "tv"},
                    )
                )
        req.append(("couch", lambda: fac.couch(), "wall", {"side": "opposite_tv"}))
        if r() < 0.55:
            opt.append(("couch", lambda: fac.couch(small=True), "wall", {}))
        opt.append(("table", lambda: fac.table("coffee"), "center", {}))
        for _ in range(int(rng.integers(0, 3))):
            opt.append(("chair", lambda: fac.chair("armchair"), "center", {"free_yaw": True}))
        for _ in range(int(rng.integers(1, 3))):
            opt.append(("plant", lambda: fac.plant(), "corner", {}))
        if r() < 0.6:
            opt.append(("lamp", lambda: fac.lamp("floor"), "corner", {}))
        if r() < 0.5:
            opt.append(("shelf", lambda: fac.shelf(), "wall", {}))
        if r() < 0.5:
            opt.append(("table", lambda: fac.table("side"), "corner", {}))
        for _ in range(int(rng.integers(1, 3))):
            opt.append(
                (
                    "picture",
                    lambda: fac.picture(),
                    "mount",
                    {"height": float(rng.uniform(1.2, 1.6))},
                )
            )
    elif k == "kitchen":
        req.append(
            ("counter", lambda: fac.counter(min(2.8, long_ - 1.0)), "wall", {"long_wall": True})
        )
        opt.append(("fridge", lambda: fac.fridge(), "corner", {}))
        n_chairs = 2 if area < 10 else int(rng.integers(2, 5))
        req.append(
            ("dining", lambda: fac.dining(n_chairs, max(0.9, min(1.8, long_ - 2.2))), "center", {})
        )
        if r() < 0.3:
            opt.append(("plant", lambda: fac.plant(), "corner", {}))
        if r() < 0.25:
            opt.append(
                ("tv", lambda: fac.tv(True, 0.8), "mount", {"height": float(rng.uniform(1.2, 1.4))})
            )
        if r() < 0.2:
            opt.append(("shelf", lambda: fac.shelf(short=True), "wall", {}))
        if r() < 0.5:
            opt.append(
                (
                    "picture",
                    lambda: fac.picture(),
                    "mount",
                    {"height": float(rng.uniform(1.3, 1.6))},
                )
            )
    elif k == "bedroom":
        req.append(
            ("bed", lambda: fac.bed(min(1.8, short - 1.4), int(rng.integers(0, 3))), "wall", {})
        )
        if r() < 0.7:
            opt.append(
                ("wardrobe", lambda: fac.simple("cabinet", fac.cabinet("wardrobe")[0]), "wall", {})
            )
        if r() < 0.5:
            opt.append(("dresser", lambda: _dresser(fac, rng), "wall", {}))
        elif r() < 0.4:
            opt.append(
                ("tv", lambda: fac.tv(True, 1.1), "mount", {"height": float(rng.uniform(1.0, 1.3))})
            )
        if r() < 0.5:
            opt.append(
                ("chair", lambda: fac.chair("armchair" if r() < 0.5 else "dining"), "corner", {})
            )
        if r() < 0.6:
            opt.append(("plant", lambda: fac.plant(), "corner", {}))
        if r() < 0.4:
            opt.append(
                ("rug", lambda: fac.rug(min(2.0, w * 0.45), min(1.4, d * 0.45)), "center", {})
            )
        if r() < 0.6:
            opt.append(
                (
                    "picture",
                    lambda: fac.picture(),
                    "mount",
                    {"height": float(rng.uniform(1.3, 1.6))},
                )
            )
        if area > 14 and r() < 0.25:
            opt.append(("couch", lambda: fac.couch(small=True), "wall", {}))
    elif k == "bathroom":
        req.append(("toilet", lambda: fac.toilet(), "wall", {}))
        opt.append(("vanity", lambda: fac.vanity(), "wall", {}))
        if long_ > 2.6 and r() < 0.6:
            opt.append(("bathtub", lambda: fac.bathtub(min(1.75, long_ - 0.9)), "corner", {}))
        if r() < 0.4:
            opt.append(("plant", lambda: fac.plant(small=r() < 0.5), "corner", {}))
        if r() < 0.3:
            opt.append(("shelf", lambda: fac.shelf(short=True), "wall", {}))
        if r() < 0.5:
            opt.append(("rug", lambda: fac.rug(0.8, 0.5), "center", {}))
    elif k == "study":
        req.append(("desk", lambda: fac.desk(), "wall", {}))
        for _ in range(int(rng.integers(1, 3))):
            opt.append(("shelf", lambda: fac.shelf(), "wall", {}))
        if r() < 0.4:
            opt.append(("couch", lambda: fac.couch(small=True), "wall", {}))
        if r() < 0.4:
            opt.append(
                ("tv", lambda: fac.tv(True, 1.1), "mount", {"height": float(rng.uniform(1.0, 1.3))})
            )
        if r() < 0.7:
            opt.append(("plant", lambda: fac.plant(), "corner", {}))
        if r() < 0.4:
            opt.append(("chair", lambda: fac.chair("armchair"), "corner", {}))
        if r() < 0.4:
            opt.append(("lamp", lambda: fac.lamp("floor"), "corner", {}))
        if r() < 0.4:
            opt.append(
                ("rug", lambda: fac.rug(min(1.8, w * 0.45), min(1.3, d * 0.45)), "center", {})
            )
        if r() < 0.5:
            opt.append(
                (
                    "picture",
                    lambda: fac.picture(),
                    "mount",
                    {"height": float(rng.uniform(1.3, 1.6))},
                )
            )
    else:  # hall
        if r() < 0.7:
            opt.append(("console", lambda: _console(fac, rng), "wall", {}))
        if r() < 0.6:
            opt.append(("plant", lambda: fac.plant(), "corner", {}))
        if r() < 0.3:
            opt.append(("shelf", lambda: fac.shelf(short=True), "wall", {}))
        if r() < 0.3:
            opt.append(("chair", lambda: fac.chair("dining"), "wall", {}))
        if r() < 0.5:
            opt.append(
                ("rug", lambda: fac.rug(min(2.2, long_ * 0.5), min(0.8, short * 0.4)), "center", {})
            )
        for _ in range(int(rng.integers(1, 3))):
            opt.append(
                (
                    "picture",
                    lambda: fac.picture(),
                    "mount",
                    {"height": float(rng.uniform(1.3, 1.6))},
                )
            )
    return req, opt


def _dresser(fac: _Factory, rng: np.random.Generator) -> list[_Piece]:
    cab, cp = fac.cabinet("dresser")
    extras: list[tuple[list[_Piece], float]] = []
    if rng.random() < 0.5:
        extras.append((fac.tv(False, max_w=min(0.9, cp.w * 0.8)), 0.0))
    elif rng.random() < 0.5:
        extras.append((fac.lamp("table"), 0.8))
    return fac.on_top(cab, "cabinet", cp.h, extras)


def _console(fac: _Factory, rng: np.random.Generator) -> list[_Piece]:
    cab, cp = fac.cabinet("console")
    extras: list[tuple[list[_Piece], float]] = []
    if rng.random() < 0.5:
        extras.append((fac.lamp("table"), -0.7))
    if rng.random() < 0.6:
        extras.append((fac.plant(small=True), 0.7))
    return fac.on_top(cab, "cabinet", cp.h, extras)


#: Where to add one more of a goal category when a home falls short (room kinds, in order).
_TOPUP = {
    "couch": ("living", "study", "bedroom", "hall"),
    "tv": ("bedroom", "study", "kitchen", "living", "hall"),
    "chair": ("living", "study", "bedroom", "hall", "kitchen"),
    "plant": ("hall", "bedroom", "kitchen", "living", "study", "bathroom"),
    "bed": ("bedroom", "study"),
    "toilet": ("bathroom",),
}


def _topup_item(rng: np.random.Generator, fac: _Factory, cat: str, kind: str) -> _Item:
    if cat == "couch":
        return ("couch", lambda: fac.couch(small=kind != "living"), "wall", {})
    if cat == "tv":
        return ("tv", lambda: fac.tv(True, 1.0), "mount", {"height": float(rng.uniform(1.0, 1.3))})
    if cat == "chair":
        return (
            "chair",
            lambda: fac.chair("armchair" if kind in ("living", "study") else "dining"),
            "corner",
            {},
        )
    if cat == "plant":
        return ("plant", lambda: fac.plant(), "corner", {})
    if cat == "bed":
        return ("bed", lambda: fac.bed(1.4, 0), "wall", {})
    return ("toilet", lambda: fac.toilet(), "wall", {})


# --------------------------------------------------------------------------- structure


def _build_structure(
    home: _Home,
    rooms: list[Room],
    doors: list[Door],
    cuts: list[tuple[str, float, float, float]],
    width: float,
    depth: float,
) -> None:
    cfg, b, pal, rng = home.cfg, home.b, home.pal, home.rng
    H, DH = cfg.wall_height, cfg.door_height
    ext, intr = 0.2, 0.1
    lines = [
        _WallLine("z", 0.0, -ext / 2, width + ext / 2, ext),
        _WallLine("z", depth, -ext / 2, width + ext / 2, ext),
        _WallLine("x", 0.0, -ext / 2, depth + ext / 2, ext),
        _WallLine("x", width, -ext / 2, depth + ext / 2, ext),
    ]
    # one interior line per cut; _doors made exactly one door per cut, in cut order
    for dr, (axis, c, lo, hi) in zip(doors, cuts, strict=True):
        lines.append(_WallLine(axis, c, lo, hi, intr, [(dr.a, dr.b)]))
    wall_mats = [pal.get("wall", i) for i in range(pal.n("wall"))]
    main_wall = int(rng.integers(len(wall_mats)))

    def region_at(x: float, z: float) -> int:
        for rm in rooms:
            if rm.x0 - 1e-6 <= x <= rm.x1 + 1e-6 and rm.z0 - 1e-6 <= z <= rm.z1 + 1e-6:
                return rm.index
        return -1

    for li, line in enumerate(lines):
        t = line.thickness
        mat = (
            wall_mats[main_wall]
            if li < 4 or rng.random() < 0.6
            else wall_mats[int(rng.integers(len(wall_mats)))]
        )
        openings = sorted(line.openings)
        pos = line.lo
        segs: list[tuple[float, float, float, float]] = []  # (a, b, y0, y1)
        for a, bb in openings:
            segs.append((pos, a, 0.0, H))
            segs.append((a, bb, DH, H))
            pos = bb
        segs.append((pos, line.hi, 0.0, H))
        for a, bb, y0, y1 in segs:
            if bb - a < 1e-3:
                continue
            mid = (a + bb) / 2
            if line.axis == "x":
                centre, size = (line.c, (y0 + y1) / 2, mid), (t, y1 - y0, bb - a)
                reg = region_at(
                    line.c - 0.01 if line.c > 0 else 0.01, min(max(mid, 0.01), depth - 0.01)
                )
                fx0, fz0, fx1, fz1 = line.c - t / 2, a, line.c + t / 2, bb
            else:
                centre, size = (mid, (y0 + y1) / 2, line.c), (bb - a, y1 - y0, t)
                reg = region_at(
                    min(max(mid, 0.01), width - 0.01), line.c - 0.01 if line.c > 0 else 0.01
                )
                fx0, fz0, fx1, fz1 = a, line.c - t / 2, bb, line.c + t / 2
            iid = b.add_instance("wall", region=reg)
            b.add_box(centre, size, iid, mat, uv_scale=pal.scale(mat))
            if y0 == 0.0:
                home.add_static(fx0, fz0, fx1, fz1)
    # door frames (jambs + head) and keep-out zones in front of each opening
    frame_mat = pal.get("paint", 0) if rng.random() < 0.6 else pal.get("wood", int(rng.integers(6)))
    for dr in doors:
        iid = b.add_instance("door", region=dr.rooms[0])
        jt, depth_f = 0.04, intr + 0.03
        for e, sgn in ((dr.a, 1), (dr.b, -1)):
            u = e + sgn * jt / 2
            if dr.axis == "x":
                b.add_box((dr.c, (DH - 0.05) / 2, u), (depth_f, DH - 0.05, jt), iid, frame_mat)
                home.add_static(dr.c - depth_f / 2, u - jt / 2, dr.c + depth_f / 2, u + jt / 2)
            else:
                b.add_box((u, (DH - 0.05) / 2, dr.c), (jt, DH - 0.05, depth_f), iid, frame_mat)
                home.add_static(u - jt / 2, dr.c - depth_f / 2, u + jt / 2, dr.c + depth_f / 2)
        if dr.axis == "x":
            b.add_box(
                (dr.c, DH - 0.025, (dr.a + dr.b) / 2), (depth_f, 0.05, dr.b - dr.a), iid, frame_mat
            )
            home.add_keepout(dr.c - 1.0, dr.a - 0.15, dr.c + 1.0, dr.b + 0.15)
        else:
            b.add_box(
                ((dr.a + dr.b) / 2, DH - 0.025, dr.c), (dr.b - dr.a, 0.05, depth_f), iid, frame_mat
            )
            home.add_keepout(dr.a - 0.15, dr.c - 1.0, dr.b + 0.15, dr.c + 1.0)
    # floors and ceilings, one instance each per room
    ceil_mat = pal.plain("ceiling", (242, 242, 238)) if rng.random() < 0.0 else pal.get("paint", 0)
    for rm in rooms:
        if rm.kind in ("bathroom", "kitchen"):
            fm = pal.get("tile", rm.index)
        elif rm.kind == "bedroom" and rng.random() < 0.4:
            fm = pal.get("carpet", rm.index)
        else:
            fm = pal.get("floorwood", 0 if rm.kind in ("living", "hall") else rm.index)
        cx, cz = (rm.x0 + rm.x1) / 2, (rm.z0 + rm.z1) / 2
        size = (rm.x1 - rm.x0, 0.05, rm.z1 - rm.z0)
        fid = b.add_instance("floor", region=rm.index)
        b.add_box((cx, -0.025, cz), size, fid, fm, uv_scale=pal.scale(fm))
        cid = b.add_instance("ceiling", region=rm.index)
        b.add_box((cx, H + 0.025, cz), size, cid, ceil_mat, uv_scale=2.0)


# --------------------------------------------------------------------------- main entry


def generate_home(seed: int, cfg: HomeConfig | None = None) -> Scene:
    """Generate a furnished single-floor home.

    Args:
        seed: the home's seed; the same seed (and config) gives identical arrays.
        cfg: parameters (defaults: 3-6 rooms, 60-130 m², at least 1 bed, 1 toilet and
            3 each of chair, couch, tv, plant).

    Returns:
        :class:`Scene` named ``home-{seed:04d}``: metres, y up, floor at y = 0; one instance per
        wall piece, door frame, room floor and room ceiling (region = room index) and per
        furniture object. ``meta`` holds ``seed``, ``rooms`` (kind and rectangle per room),
        ``doors`` and ``floor_area`` (m²).

    Raises:
        SimViewError: when the seed is negative or no layout satisfies the config.
    """
    if int(seed) < 0:
        raise SimViewError(f"seed must be >= 0, got {seed}")
    cfg = cfg or HomeConfig()
    mins = dict(cfg.min_goal_counts)
    for attempt in range(cfg.max_attempts):
        rng = np.random.default_rng([int(seed), attempt])
        try:
            scene = _attempt(rng, int(seed), cfg, mins)
        except _GenerationFailed as e:
            log.debug("home %d attempt %d failed: %s", seed, attempt, e)
            continue
        log.info(
            "home %d: attempt %d, %d triangles, %d instances",
            seed,
            attempt,
            len(scene.faces),
            len(scene.instances),
        )
        return scene
    raise SimViewError(
        f"no home layout for seed {seed} satisfied the config after {cfg.max_attempts} "
        "attempts; relax HomeConfig (fewer goal objects or a larger area)"
    )


def _attempt(rng: np.random.Generator, seed: int, cfg: HomeConfig, mins: dict[str, int]) -> Scene:
    width, depth, rects, cuts = _layout(rng, cfg)
    kinds = _assign_kinds(rng, rects)
    doors = _doors(rng, cfg, rects, kinds, cuts)
    rooms = [Room(i, kinds[i], *rects[i]) for i in range(len(rects))]
    interiors = []
    for rm in rooms:

        def half(v: float, edge: float) -> float:
            return 0.1 if abs(v - edge) < 1e-6 else 0.05

        interiors.append(
            (
                rm.x0 + half(rm.x0, 0.0),
                rm.z0 + half(rm.z0, 0.0),
                rm.x1 - half(rm.x1, width),
                rm.z1 - half(rm.z1, depth),
            )
        )
    b = MeshBuilder(f"home-{seed:04d}")
    pal = fu.Palette(b, rng, seed, cfg.texture_size)
    home = _Home(rng, cfg, b, pal, rooms, interiors, width, depth)
    _build_structure(home, rooms, doors, cuts, width, depth)
    if not home.connected():
        raise _GenerationFailed("rooms are not connected")
    fac = _Factory(home)
    progs = [_programme(rng, fac, rm, interiors[rm.index]) for rm in rooms]
    # top up goal categories the programmes fall short of (counted by tag)
    planned: dict[str, int] = {}
    for req, opt in progs:
        for tag, *_ in req + opt:
            planned[tag] = planned.get(tag, 0) + 1
    planned["chair"] = (
        planned.get("chair", 0) + 2 * planned.get("dining", 0) + planned.get("desk", 0)
    )
    planned["tv"] = planned.get("tv", 0)
    by_kind: dict[str, list[int]] = {}
    for rm in rooms:
        by_kind.setdefault(rm.kind, []).append(rm.index)
    for cat in ("bed", "toilet", "couch", "tv", "chair", "plant"):
        need = mins.get(cat, 0) - planned.get(cat, 0)
        targets = [i for kind in _TOPUP[cat] for i in by_kind.get(kind, [])]
        if not targets:
            continue
        for k in range(max(0, need)):
            room = targets[k % len(targets)]
            progs[room][0].append(_topup_item(rng, fac, cat, rooms[room].kind))
    # place: per room, required first (in order), then optional; wall-mounted items last
    for rm in rooms:
        req, opt = progs[rm.index]
        sides: dict[str, int] = {}
        for is_req, items in (
            (True, req),
            (False, [i for i in opt if i[2] != "mount"] + [i for i in opt if i[2] == "mount"]),
        ):
            for tag, make, mode, kw in items:
                side = kw.get("side")
                s_pref: int | None = None
                if side == "tv" and "tv" in sides:
                    s_pref = sides["tv"]
                elif side == "opposite_tv" and "tv" in sides:
                    s_pref = (1, 0, 3, 2)[sides["tv"]]
                elif kw.get("long_wall"):
                    ix0, iz0, ix1, iz1 = interiors[rm.index]
                    s_pref = (
                        int(rng.integers(2)) if ix1 - ix0 >= iz1 - iz0 else 2 + int(rng.integers(2))
                    )
                got = None
                for _ in range(3 if is_req else 1):
                    pieces = make()
                    got = home.place(
                        pieces,
                        rm.index,
                        mode,
                        side=s_pref,
                        height=float(kw.get("height", 0.0)),  # type: ignore[arg-type]
                        free_yaw=bool(kw.get("free_yaw", False)),
                        tries=80 if is_req else 40,
                    )
                    if got is not None:
                        break
                if got is not None and "tag_side" in kw:
                    sides[str(kw["tag_side"])] = got
                if got is None and is_req and tag in ("bed", "toilet"):
                    raise _GenerationFailed(f"could not place {tag} in {rm.kind}")
    for cat, n in mins.items():
        if home.counts.get(cat, 0) < n:
            # one more chance: add to any eligible room
            for i in [i for kind in _TOPUP.get(cat, ()) for i in by_kind.get(kind, [])] * 2:
                if home.counts.get(cat, 0) >= n:
                    break
                tag, make, mode, kw = _topup_item(rng, fac, cat, rooms[i].kind)
                home.place(make(), i, mode, height=float(kw.get("height", 0.0)), tries=60)  # type: ignore[arg-type]
            if home.counts.get(cat, 0) < n:
                raise _GenerationFailed(f"only {home.counts.get(cat, 0)} {cat} placed, need {n}")
    scene = b.build()
    scene.meta.update(
        {
            "seed": seed,
            "generator": "simview.scene.generate/1",
            "floor_area": float(sum(rm.area for rm in rooms)),
            "rooms": [
                {"index": rm.index, "kind": rm.kind, "rect": [rm.x0, rm.z0, rm.x1, rm.z1]}
                for rm in rooms
            ],
            "doors": [
                {"axis": d.axis, "c": d.c, "a": d.a, "b": d.b, "rooms": list(d.rooms)}
                for d in doors
            ],
        }
    )
    return scene
