"""The floor plan of a generated home: rooms cut from a rectangle, their kinds, and doors.

The footprint (``x, z >= 0``) is split by straight cuts into 3-6 rectangles; the largest is the
living room, the smallest the bathroom, the rest bedroom / kitchen / study / hall. Each cut gets
exactly one door, so the rooms form a tree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simview.scene.home_config import HomeConfig


class GenerationFailed(Exception):
    """This attempt at a home failed (layout, connectivity, a required piece); try the next."""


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


#: Shortest side of a room in metres.
MIN_SIDE = 2.3


def split_footprint(
    rng: np.random.Generator, cfg: HomeConfig, footprint: tuple[float, float] | None = None
) -> tuple[
    float, float, list[tuple[float, float, float, float]], list[tuple[str, float, float, float]]
]:
    """Split the footprint into room rectangles.

    Args:
        rng: the attempt's generator.
        cfg: the home's parameters.
        footprint: ``(width, depth)`` to split (an upper storey over the one below); drawn from
            ``cfg``'s area range when None.

    Returns:
        ``(width, depth)`` of the footprint, the rooms' ``(x0, z0, x1, z1)`` and the cuts
        ``(axis, c, lo, hi)`` that made them.
    """
    if footprint is None:
        area = rng.uniform(cfg.min_area, cfg.max_area)
        aspect = rng.uniform(1.0, 1.6)
        w = math.sqrt(area * aspect)
        d = area / w
        if rng.random() < 0.5:
            w, d = d, w
        w, d = round(w, 2), round(d, 2)
    else:
        w, d = footprint
        area = w * d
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
            if span < 2 * MIN_SIDE:
                axis = "z" if axis == "x" else "x"
                span = sx if axis == "x" else sz
                if span < 2 * MIN_SIDE:
                    continue
            lo = max(MIN_SIDE / span, 0.3)
            f = rng.uniform(lo, 1 - lo)
            if len(rects) == n_rooms - 1:  # the last split cuts off a small room (the bathroom)
                f = rng.uniform(MIN_SIDE, MIN_SIDE + 0.6) / span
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
            raise GenerationFailed("cannot split further")
    return w, d, rects, cuts


def assign_kinds(
    rng: np.random.Generator, rects: list[tuple[float, float, float, float]]
) -> list[str]:
    """Room kind per rectangle: the largest is the living room, the smallest the bathroom."""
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


def place_doors(
    rng: np.random.Generator,
    cfg: HomeConfig,
    rects: list[tuple[float, float, float, float]],
    kinds: list[str],
    cuts: list[tuple[str, float, float, float]],
) -> list[Door]:
    """One door per cut, in cut order, between two rooms the cut separates."""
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
            raise GenerationFailed("no wall long enough for a door")
        wts = np.array([cd[0] for cd in cands])
        _, i, j, a, b = cands[int(rng.choice(len(cands), p=wts / wts.sum()))]
        dw = rng.uniform(*cfg.door_width)
        mid = rng.uniform(a + 0.35 + dw / 2, b - 0.35 - dw / 2)
        doors.append(Door(axis, c, round(mid - dw / 2, 3), round(mid + dw / 2, 3), (i, j)))
        n_doors[i] += 1
        n_doors[j] += 1
    return doors
