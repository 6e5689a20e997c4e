"""Builders of the distractor furniture (not goal categories).

Tables, cabinets, shelves, lamps, rugs, pictures, fridges, sinks and bathtubs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simview.scene.furniture.palette import Palette
from simview.scene.furniture.primitives import Parts
from simview.scene.furniture.sampling import (
    pick_metal,
    pick_one,
    pick_paint,
    pick_wood,
    uniform_float,
)

# --------------------------------------------------------------------------- distractors


@dataclass(frozen=True)
class TableParams:
    """A table: top (rect or round), legs (four, pedestal, trestle, panel)."""

    kind: str  # dining | coffee | desk | side
    w: float
    d: float
    h: float
    top_t: float
    round_top: bool
    legs: str  # four | pedestal | trestle | panel
    top_mat: int
    leg_mat: int


def sample_table(
    rng: np.random.Generator,
    pal: Palette,
    kind: str,
    w: float | None = None,
    d: float | None = None,
) -> TableParams:
    """Draw a table of one kind; ``w``/``d`` force the top size."""
    if kind == "dining":
        ww, dd, hh = (
            w or uniform_float(rng, 1.2, 1.8),
            d or uniform_float(rng, 0.8, 1.0),
            uniform_float(rng, 0.73, 0.77),
        )
    elif kind == "coffee":
        ww, dd, hh = (
            w or uniform_float(rng, 0.8, 1.2),
            d or uniform_float(rng, 0.45, 0.65),
            uniform_float(rng, 0.36, 0.46),
        )
    elif kind == "desk":
        ww, dd, hh = (
            w or uniform_float(rng, 1.0, 1.5),
            d or uniform_float(rng, 0.55, 0.7),
            uniform_float(rng, 0.72, 0.76),
        )
    else:
        ww = w or uniform_float(rng, 0.4, 0.55)
        dd, hh = d or ww, uniform_float(rng, 0.5, 0.62)
    round_top = kind in ("side", "coffee", "dining") and rng.random() < 0.25
    if round_top:
        dd = ww = min(ww, 1.1) if kind == "dining" else ww
    legs = pick_one(rng, ["four", "pedestal", "trestle", "panel"], [0.55, 0.2, 0.1, 0.15])
    if round_top and legs in ("trestle", "panel"):
        legs = "pedestal"
    top = (
        pick_wood(rng, pal)
        if rng.random() < 0.75
        else (
            pal.get("marble", int(rng.integers(2))) if rng.random() < 0.5 else pick_paint(rng, pal)
        )
    )
    leg = (
        top
        if rng.random() < 0.5
        else (pick_metal(rng, pal) if rng.random() < 0.6 else pick_wood(rng, pal))
    )
    return TableParams(kind, ww, dd, hh, uniform_float(rng, 0.025, 0.05), round_top, legs, top, leg)


def build_table(p: TableParams, pal: Palette) -> Parts:
    """Table mesh."""
    o = Parts(pal)
    y = p.h - p.top_t / 2
    if p.round_top:
        o.cyl((0, y, 0), p.w / 2, p.top_t, p.top_mat, seg=28)
    else:
        o.box((0, y, 0), (p.w, p.top_t, p.d), p.top_mat)
    lh = p.h - p.top_t
    if p.legs == "four":
        lt = 0.045 if p.kind != "side" else 0.035
        ix = p.w / 2 - 0.06 if not p.round_top else p.w * 0.3
        iz = p.d / 2 - 0.06 if not p.round_top else p.w * 0.3
        for sx in (-1, 1):
            for sz in (-1, 1):
                o.box((sx * ix, lh / 2, sz * iz), (lt, lh, lt), p.leg_mat)
        if p.kind in ("coffee", "side"):
            o.box((0, 0.12, 0), (2 * ix, 0.02, 2 * iz), p.top_mat)  # lower shelf
    elif p.legs == "pedestal":
        o.cyl((0, lh / 2, 0), 0.05, lh, p.leg_mat, seg=12)
        o.cyl((0, 0.02, 0), min(p.w, p.d) * 0.3, 0.04, p.leg_mat, seg=20)
    elif p.legs == "trestle":
        for sx in (-1, 1):
            x = sx * (p.w / 2 - 0.15)
            o.box((x, lh / 2, 0), (0.06, lh, 0.08), p.leg_mat)
            o.box((x, 0.03, 0), (0.08, 0.06, p.d - 0.1), p.leg_mat)
        o.box((0, lh * 0.35, 0), (p.w - 0.3, 0.06, 0.04), p.leg_mat)
    else:
        for sx in (-1, 1):
            o.box((sx * (p.w / 2 - 0.015), lh / 2, 0), (0.03, lh, p.d - 0.02), p.leg_mat)
        if p.kind == "desk":
            o.box((0, lh * 0.6, -p.d / 2 + 0.04), (p.w - 0.06, lh * 0.4, 0.015), p.leg_mat)
    return o


@dataclass(frozen=True)
class CabinetParams:
    """A cabinet: body, a grid of door/drawer fronts, handles, legs or plinth, optional top."""

    kind: str  # sideboard | nightstand | dresser | wardrobe | vanity | counter | console
    w: float
    d: float
    h: float
    cols: int
    rows: int
    handle: str  # bar | knob | none
    legs: bool
    body_mat: int
    front_mat: int
    top_mat: int
    handle_mat: int
    hob: bool


def sample_cabinet(
    rng: np.random.Generator, pal: Palette, kind: str, w: float | None = None
) -> CabinetParams:
    """Draw a cabinet of one kind; ``w`` forces its width."""
    dims = {
        "sideboard": (1.2, 1.8, 0.4, 0.5, 0.45, 0.7),
        "nightstand": (0.4, 0.55, 0.35, 0.45, 0.45, 0.6),
        "dresser": (0.8, 1.3, 0.45, 0.55, 0.75, 0.95),
        "wardrobe": (0.9, 1.6, 0.55, 0.62, 1.9, 2.2),
        "vanity": (0.6, 1.0, 0.45, 0.52, 0.78, 0.85),
        "counter": (1.6, 2.8, 0.6, 0.62, 0.88, 0.92),
        "console": (0.8, 1.2, 0.3, 0.4, 0.75, 0.85),
    }[kind]
    ww = w or uniform_float(rng, dims[0], dims[1])
    body = pick_wood(rng, pal) if rng.random() < 0.6 else pick_paint(rng, pal)
    front = (
        body
        if rng.random() < 0.6
        else (pick_paint(rng, pal) if rng.random() < 0.5 else pick_wood(rng, pal))
    )
    cols = max(1, int(round(ww / uniform_float(rng, 0.4, 0.6))))
    rows = {
        "nightstand": int(rng.integers(1, 3)),
        "dresser": int(rng.integers(3, 5)),
        "wardrobe": 1,
    }.get(kind, int(rng.integers(1, 3)))
    top = body
    if kind in ("counter", "vanity") or rng.random() < 0.2:
        top = pal.get("marble", int(rng.integers(2))) if rng.random() < 0.7 else pick_wood(rng, pal)
    return CabinetParams(
        kind,
        ww,
        uniform_float(rng, dims[2], dims[3]),
        uniform_float(rng, dims[4], dims[5]),
        cols,
        rows,
        pick_one(rng, ["bar", "knob", "none"], [0.5, 0.35, 0.15]),
        kind not in ("counter", "vanity", "wardrobe") and rng.random() < 0.5,
        body,
        front,
        top,
        pick_metal(rng, pal),
        kind == "counter" and rng.random() < 0.6,
    )


def build_cabinet(p: CabinetParams, pal: Palette) -> Parts:
    """Cabinet mesh (front +z)."""
    o = Parts(pal)
    lh = 0.12 if p.legs else 0.06
    top_t = 0.03
    if p.legs:
        for sx in (-1, 1):
            for sz in (-1, 1):
                o.cyl(
                    (sx * (p.w / 2 - 0.04), lh / 2, sz * (p.d / 2 - 0.04)),
                    0.015,
                    lh,
                    p.handle_mat,
                    rt=0.02,
                    seg=8,
                )
    else:
        o.box((0, lh / 2, -0.03), (p.w - 0.04, lh, p.d - 0.06), pal.plain("plinth", (40, 38, 36)))
    body_h = p.h - lh - top_t
    o.box((0, lh + body_h / 2, 0), (p.w, body_h, p.d), p.body_mat)
    o.box((0, p.h - top_t / 2, 0.01), (p.w + 0.01, top_t, p.d + 0.02), p.top_mat)
    gap = 0.006
    fw, fh = p.w / p.cols, body_h / p.rows
    for i in range(p.cols):
        for j in range(p.rows):
            x = -p.w / 2 + fw * (i + 0.5)
            y = lh + fh * (j + 0.5)
            o.box((x, y, p.d / 2 + 0.009), (fw - gap, fh - gap, 0.018), p.front_mat)
            if p.handle == "none":
                continue
            if p.rows > 1 or p.kind in ("nightstand",):
                hy, hx = y + fh * 0.25, x
            else:
                hy = y + fh * (0.3 if p.kind != "wardrobe" else 0.0)
                hx = x + (fw / 2 - 0.05) * (1 if i % 2 == 0 else -1)
            if p.handle == "bar":
                if p.rows > 1:
                    o.box(
                        (hx, hy, p.d / 2 + 0.03), (min(0.16, fw * 0.5), 0.015, 0.015), p.handle_mat
                    )
                else:
                    o.box(
                        (hx, hy, p.d / 2 + 0.03), (0.015, min(0.16, fh * 0.4), 0.015), p.handle_mat
                    )
            else:
                o.sph((hx, hy, p.d / 2 + 0.03), 0.014, p.handle_mat, rings=4, seg=8)
    if p.hob:
        o.box((p.w * 0.25, p.h + 0.004, 0.0), (0.58, 0.008, 0.5), pal.plain("hob", (18, 18, 20)))
        for dx in (-0.14, 0.14):
            for dz in (-0.12, 0.12):
                o.cyl(
                    (p.w * 0.25 + dx, p.h + 0.009, dz),
                    0.08,
                    0.002,
                    pal.plain("ring", (60, 60, 64)),
                    seg=16,
                )
    return o


@dataclass(frozen=True)
class ShelfParams:
    """A bookcase: sides, shelves, back, books and boxes."""

    w: float
    d: float
    h: float
    n_shelves: int
    back: bool
    mat: int
    seed: int


def sample_shelf(rng: np.random.Generator, pal: Palette, short: bool = False) -> ShelfParams:
    """Draw a bookcase."""
    h = uniform_float(rng, 0.8, 1.1) if short else uniform_float(rng, 1.4, 2.0)
    mat = pick_wood(rng, pal) if rng.random() < 0.7 else pick_paint(rng, pal)
    return ShelfParams(
        uniform_float(rng, 0.6, 1.2),
        uniform_float(rng, 0.26, 0.36),
        h,
        max(2, int(h / 0.36)),
        rng.random() < 0.6,
        mat,
        int(rng.integers(1 << 30)),
    )


def build_shelf(p: ShelfParams, pal: Palette) -> Parts:
    """Bookcase mesh with books on every shelf."""
    o = Parts(pal)
    rng = np.random.default_rng(p.seed)
    t = 0.02
    for sx in (-1, 1):
        o.box((sx * (p.w / 2 - t / 2), p.h / 2, 0), (t, p.h, p.d), p.mat)
    if p.back:
        o.box((0, p.h / 2, -p.d / 2 + 0.005), (p.w - 2 * t, p.h, 0.01), p.mat)
    gap = (p.h - t) / p.n_shelves
    for k in range(p.n_shelves + 1):
        o.box(
            (0, k * gap + t / 2 if k < p.n_shelves else p.h - t / 2, 0),
            (p.w - 2 * t, t, p.d),
            p.mat,
        )
    inner = p.w - 2 * t - 0.01
    for k in range(p.n_shelves):
        y = k * gap + t
        x = -inner / 2
        if k == 0 and rng.random() < 0.4:
            continue
        while True:
            bw = rng.uniform(0.018, 0.05)
            if x + bw > inner / 2:
                break
            if rng.random() < 0.08:
                x += rng.uniform(0.05, 0.2)
                continue
            bh = min(gap - t - 0.02, rng.uniform(0.15, 0.3))
            bd = rng.uniform(0.15, min(p.d - 0.03, 0.26))
            m = pal.get("book", int(rng.integers(pal.n("book"))))
            o.box((x + bw / 2, y + bh / 2, p.d / 2 - bd / 2 - 0.01), (bw, bh, bd), m)
            x += bw + 0.001
    return o


@dataclass(frozen=True)
class LampParams:
    """A lamp: base, pole or body, and a conical shade."""

    kind: str  # floor | table
    height: float
    base_r: float
    shade_r0: float
    shade_r1: float
    shade_h: float
    body: str  # pole | urn | cylinder
    body_mat: int
    shade_mat: int


def sample_lamp(rng: np.random.Generator, pal: Palette, kind: str) -> LampParams:
    """Draw a floor or table lamp."""
    h = uniform_float(rng, 1.4, 1.75) if kind == "floor" else uniform_float(rng, 0.35, 0.6)
    sr1 = uniform_float(rng, 0.1, 0.2) if kind == "floor" else uniform_float(rng, 0.07, 0.13)
    shade = (
        pal.get("fabric", int(rng.integers(pal.n("fabric"))))
        if rng.random() < 0.5
        else pal.get("paint", int(rng.integers(2)))
    )
    body = (
        pick_metal(rng, pal)
        if rng.random() < 0.5
        else (pal.get("ceramic", 0) if kind == "table" else pick_wood(rng, pal))
    )
    return LampParams(
        kind,
        h,
        uniform_float(rng, 0.1, 0.16) if kind == "floor" else uniform_float(rng, 0.05, 0.08),
        sr1 * uniform_float(rng, 0.6, 1.0),
        sr1,
        uniform_float(rng, 0.18, 0.3) if kind == "floor" else uniform_float(rng, 0.12, 0.2),
        "pole" if kind == "floor" else pick_one(rng, ["urn", "cylinder", "pole"]),
        body,
        shade,
    )


def build_lamp(p: LampParams, pal: Palette) -> Parts:
    """Lamp mesh."""
    o = Parts(pal)
    o.cyl((0, 0.012, 0), p.base_r, 0.024, p.body_mat, seg=16)
    top = p.height - p.shade_h
    if p.body == "pole":
        o.cyl((0, top / 2, 0), 0.012, top, p.body_mat, seg=8)
    elif p.body == "urn":
        o.sph(
            (0, top * 0.45, 0),
            (p.base_r * 1.2, top * 0.4, p.base_r * 1.2),
            p.body_mat,
            rings=8,
            seg=14,
        )
        o.cyl((0, top * 0.9, 0), 0.01, top * 0.2, p.body_mat, seg=6)
    else:
        o.cyl((0, top * 0.4, 0), p.base_r * 0.8, top * 0.8, p.body_mat, seg=14)
        o.cyl((0, top * 0.9, 0), 0.01, top * 0.2, p.body_mat, seg=6)
    o.cyl((0, top + p.shade_h / 2, 0), p.shade_r1, p.shade_h, p.shade_mat, rt=p.shade_r0, seg=20)
    return o


def build_rug(w: float, d: float, mat: int, pal: Palette) -> Parts:
    """A flat rug (1 cm thick) with its image mapped once on top."""
    o = Parts(pal)
    t = 0.01
    o.box((0, t / 2, 0), (w, t, d), mat, skip=("+y",))
    y = t + 0.0005
    corners = np.array(
        [(-w / 2, y, -d / 2), (w / 2, y, -d / 2), (w / 2, y, d / 2), (-w / 2, y, d / 2)]
    )
    o.quad(corners, mat, uvs=np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64))
    return o


def build_picture(w: float, h: float, frame_mat: int, art_mat: int, pal: Palette) -> Parts:
    """A framed picture hanging on a wall: origin at its bottom centre, against the wall (-z)."""
    o = Parts(pal)
    fr, dep = 0.03, 0.03
    for sx in (-1, 1):
        o.box((sx * (w / 2 - fr / 2), h / 2, dep / 2), (fr, h, dep), frame_mat)
    for sy in (0, 1):
        o.box((0, fr / 2 + sy * (h - fr), dep / 2), (w - 2 * fr, fr, dep), frame_mat)
    o.box((0, h / 2, 0.005), (w - 2 * fr, h - 2 * fr, 0.01), pal.plain("backing", (230, 228, 220)))
    z = 0.0105
    x0, x1, y0, y1 = -w / 2 + fr, w / 2 - fr, fr, h - fr
    o.quad(
        np.array([(x0, y1, z), (x1, y1, z), (x1, y0, z), (x0, y0, z)]),
        art_mat,
        uvs=np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64),
    )
    return o


def build_fridge(w: float, d: float, h: float, body: int, handle: int, pal: Palette) -> Parts:
    """Refrigerator: tall body, two doors, bar handles."""
    o = Parts(pal)
    o.box((0, h / 2, 0), (w, h, d), body)
    split = h * 0.62
    o.box((0, split / 2 + 0.01, d / 2 + 0.01), (w - 0.01, split - 0.02, 0.02), body)
    o.box((0, (split + h) / 2, d / 2 + 0.01), (w - 0.01, h - split - 0.02, 0.02), body)
    o.box(
        (0, split, d / 2 + 0.021), (w - 0.01, 0.006, 0.002), pal.plain("fridge-gap", (40, 40, 40))
    )
    for y0, y1 in ((split - 0.5, split - 0.1), (split + 0.08, split + 0.4)):
        o.box((w / 2 - 0.06, (y0 + y1) / 2, d / 2 + 0.045), (0.02, y1 - y0, 0.02), handle)
    return o


def build_sink(w: float, d: float, ceramic: int, tap: int, pal: Palette, vessel: bool) -> Parts:
    """A sink standing on a counter or vanity: basin (vessel bowl or rim), faucet."""
    o = Parts(pal)
    if vessel:
        o.cyl((0, 0.07, 0.03), min(w, d) * 0.28, 0.14, ceramic, rt=min(w, d) * 0.38, seg=20)
        o.cyl(
            (0, 0.138, 0.03),
            min(w, d) * 0.33,
            0.004,
            pal.plain("basin-water", (180, 186, 190)),
            seg=20,
        )
    else:
        bw, bd, t = w * 0.8, d * 0.7, 0.02
        for sx in (-1, 1):
            o.box((sx * (bw / 2 - t / 2), 0.02, 0.02), (t, 0.04, bd), ceramic)
        for sz in (-1, 1):
            o.box((0, 0.02, 0.02 + sz * (bd / 2 - t / 2)), (bw, 0.04, t), ceramic)
        o.box(
            (0, 0.003, 0.02), (bw - 2 * t, 0.006, bd - 2 * t), pal.plain("basin", (150, 154, 158))
        )
    zt = -d / 2 + 0.05
    o.cyl((0, 0.12, zt), 0.015, 0.24, tap, seg=8)
    o.tube((0, 0.235, zt), (0, 0.235, zt + 0.15), 0.012, 0.012, tap, seg=8)
    o.cyl((0.05, 0.02, zt), 0.012, 0.04, tap, seg=8)
    return o


def build_bathtub(w: float, d: float, h: float, ceramic: int, pal: Palette) -> Parts:
    """Hollow bathtub: four rim walls and a bottom."""
    o = Parts(pal)
    t = 0.07
    for sx in (-1, 1):
        o.box((sx * (w / 2 - t / 2), h / 2, 0), (t, h, d), ceramic)
    for sz in (-1, 1):
        o.box((0, h / 2, sz * (d / 2 - t / 2)), (w - 2 * t, h, t), ceramic)
    o.box((0, 0.08, 0), (w - 2 * t, 0.16, d - 2 * t), ceramic)
    o.cyl((-w / 2 + 0.12, h + 0.08, -d / 2 + 0.04), 0.015, 0.16, pal.get("metal", 3), seg=8)
    return o
