"""Builders of the other goal objects: beds, TVs, toilets and plants."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simview.scene import textures as tx
from simview.scene.furniture.palette import Palette
from simview.scene.furniture.primitives import Parts, affine, rot_x, rot_y
from simview.scene.furniture.sampling import (
    pick_one,
    pick_upholstery,
    pick_wood,
    uniform_float,
)

# --------------------------------------------------------------------------- bed


@dataclass(frozen=True)
class BedParams:
    """A bed: frame, mattress, blanket, pillows, headboard, optional footboard."""

    width: float
    length: float
    frame_h: float
    legs: bool
    mattress_t: float
    headboard: str  # panel | upholstered | slats | none
    head_h: float
    footboard: bool
    cover: float  # blanket coverage fraction from the foot
    n_pillows: int
    frame_mat: int
    head_mat: int
    sheet_mat: int
    blanket_mat: int
    pillow_mat: int


def sample_bed(rng: np.random.Generator, pal: Palette, max_width: float = 1.8) -> BedParams:
    """Draw a bed of a standard width up to ``max_width`` metres (plus up to 4 cm)."""
    widths = [w for w in (0.9, 1.2, 1.4, 1.6, 1.8) if w <= max_width] or [0.9]
    width = float(widths[int(rng.integers(len(widths)))]) + uniform_float(rng, 0, 0.04)
    wood_frame = rng.random() < 0.6
    frame = pick_wood(rng, pal) if wood_frame else pick_upholstery(rng, pal, 0.2)
    head = pick_one(rng, ["panel", "upholstered", "slats", "none"], [0.3, 0.35, 0.25, 0.1])
    return BedParams(
        width,
        uniform_float(rng, 2.0, 2.12),
        uniform_float(rng, 0.22, 0.36),
        rng.random() < 0.5,
        uniform_float(rng, 0.16, 0.26),
        head,
        uniform_float(rng, 0.85, 1.3),
        rng.random() < 0.3,
        uniform_float(rng, 0.55, 0.8),
        1 if width < 1.1 else int(rng.integers(2, 5)),
        frame,
        pick_upholstery(rng, pal, 0.1) if head == "upholstered" else frame,
        pal.get("paint", 0)
        if rng.random() < 0.5
        else pal.get("fabric", int(rng.integers(pal.n("fabric")))),
        pal.get("fabric", int(rng.integers(pal.n("fabric")))),
        pal.get("fabric", int(rng.integers(pal.n("fabric")))),
    )


def build_bed(p: BedParams, pal: Palette) -> Parts:
    """Bed mesh; the head is at the back (-z)."""
    o = Parts(pal)
    w, ln = p.width, p.length
    lh = 0.12 if p.legs else 0.0
    if p.legs:
        for sx in (-1, 1):
            for sz in (-1, 1):
                o.box(
                    (sx * (w / 2 - 0.04), lh / 2, sz * (ln / 2 - 0.04)),
                    (0.06, lh, 0.06),
                    p.frame_mat,
                )
    o.box((0, (lh + p.frame_h) / 2, 0.0), (w, p.frame_h - lh, ln), p.frame_mat)
    mt = p.frame_h + p.mattress_t
    o.box((0, (p.frame_h + mt) / 2, 0.01), (w - 0.04, p.mattress_t, ln - 0.06), p.sheet_mat)
    cov = ln * p.cover
    o.box((0, mt + 0.02, ln / 2 - cov / 2), (w + 0.02, 0.04, cov), p.blanket_mat)
    o.box((0, mt - 0.1, ln / 2 + 0.005 - 0.0), (w + 0.02, 0.2, 0.01), p.blanket_mat)
    for sx in (-1, 1):
        o.box((sx * (w / 2 + 0.005), mt - 0.1, ln / 2 - cov / 2), (0.01, 0.2, cov), p.blanket_mat)
    pw = (w - 0.1) / p.n_pillows if p.n_pillows <= 2 else (w - 0.1) / 2
    for k in range(p.n_pillows):
        row = k // 2
        col = k % 2 if p.n_pillows > 1 else 0.5
        x = -w / 2 + 0.05 + pw * (col + 0.5) if p.n_pillows > 1 else 0.0
        z = -ln / 2 + 0.28 + 0.12 * row
        o.sph(
            (x, mt + 0.07 + 0.03 * row, z),
            (pw / 2 - 0.02, 0.07, 0.2),
            p.pillow_mat if row == 0 else p.blanket_mat,
            rings=6,
            seg=12,
        )
    hz = -ln / 2 - 0.03
    if p.headboard == "panel":
        o.box((0, p.head_h / 2, hz), (w + 0.06, p.head_h, 0.05), p.head_mat)
    elif p.headboard == "upholstered":
        o.box((0, p.head_h / 2, hz), (w + 0.1, p.head_h, 0.08), p.head_mat)
        for k in range(5):
            x = -w / 2 + w / 5 * (k + 0.5)
            o.box(
                (x, p.frame_h + (p.head_h - p.frame_h) / 2 + 0.05, hz + 0.045),
                (w / 5 - 0.03, p.head_h - p.frame_h - 0.15, 0.02),
                p.head_mat,
            )
    elif p.headboard == "slats":
        for sx in (-1, 1):
            o.box((sx * (w / 2 + 0.0), p.head_h / 2, hz), (0.06, p.head_h, 0.06), p.frame_mat)
        o.box((0, p.head_h - 0.04, hz), (w, 0.08, 0.05), p.frame_mat)
        n = int(round(w / 0.16))
        for k in range(n):
            x = -w / 2 + w / n * (k + 0.5)
            o.box(
                (x, (p.frame_h + p.head_h) / 2, hz),
                (0.05, p.head_h - p.frame_h - 0.05, 0.025),
                p.frame_mat,
            )
    if p.footboard:
        o.box(
            (0, (p.frame_h + 0.2) / 2 + 0.1, ln / 2 + 0.03),
            (w + 0.06, p.frame_h + 0.2, 0.05),
            p.head_mat,
        )
    return o


# --------------------------------------------------------------------------- tv


@dataclass(frozen=True)
class TvParams:
    """A television: panel with bezel, screen image, stand (pedestal, feet) or none (wall)."""

    screen_w: float
    aspect: float
    bezel: float
    depth: float
    stand: str  # pedestal | feet | none
    back_bulge: bool
    body_mat: int
    screen_mat: int


def sample_tv(rng: np.random.Generator, pal: Palette, wall: bool, max_w: float = 1.4) -> TvParams:
    """Draw a TV (``wall``: no stand)."""
    body = pick_one(rng, ["black", "black", "silver", "white", "grey"])
    bm = {
        "black": pal.plain("tv-black", (22, 22, 24)),
        "silver": pal.get("metal", 0),
        "white": pal.get("paint", 0),
        "grey": pal.get("paint", 2),
    }[body]
    sw = uniform_float(rng, 0.55, max(0.6, max_w))
    aspect = 16 / 9 if rng.random() < 0.85 else 4 / 3

    def img(r: np.random.Generator) -> np.ndarray:
        return tx.screen(r, 256, int(256 / aspect))

    return TvParams(
        sw,
        aspect,
        uniform_float(rng, 0.008, 0.04),
        uniform_float(rng, 0.03, 0.07),
        "none" if wall else pick_one(rng, ["pedestal", "feet"]),
        rng.random() < 0.3,
        bm,
        pal.unique("screen", img),
    )


def build_tv(p: TvParams, pal: Palette) -> Parts:
    """TV mesh; origin under the panel's bottom centre (stand base on y=0 when present)."""
    o = Parts(pal)
    sh = p.screen_w / p.aspect
    pw, ph = p.screen_w + 2 * p.bezel, sh + 2 * p.bezel
    y0 = 0.0
    if p.stand == "pedestal":
        o.box((0, 0.01, 0), (min(0.4, pw * 0.4), 0.02, 0.22), p.body_mat)
        o.box((0, 0.06, -0.02), (0.06, 0.1, 0.03), p.body_mat)
        y0 = 0.07
    elif p.stand == "feet":
        for sx in (-1, 1):
            foot = o.sub()
            foot.box((0, 0.04, 0), (0.04, 0.08, 0.2), p.body_mat)
            o.add(foot, affine(rot_y(sx * 20), (sx * pw * 0.38, 0, 0)))
        y0 = 0.05
    o.box((0, y0 + ph / 2, 0), (pw, ph, p.depth), p.body_mat)
    if p.back_bulge:
        o.box((0, y0 + ph / 2, -p.depth / 2 - 0.03), (pw * 0.6, ph * 0.6, 0.06), p.body_mat)
    z = p.depth / 2 + 0.002
    x0, x1 = -p.screen_w / 2, p.screen_w / 2
    ya, yb = y0 + p.bezel, y0 + p.bezel + sh
    corners = np.array([(x0, yb, z), (x1, yb, z), (x1, ya, z), (x0, ya, z)])
    o.quad(corners, p.screen_mat, uvs=np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float64))
    return o


# --------------------------------------------------------------------------- toilet


@dataclass(frozen=True)
class ToiletParams:
    """A toilet: bowl, pedestal (or wall-hung), tank (box, slim or none), seat and lid."""

    bowl_r: float
    bowl_len: float
    bowl_h: float
    mount: str  # floor | wall
    tank: str  # box | slim | none
    tank_w: float
    tank_h: float
    lid_open: bool
    ceramic: int
    seat_mat: int


def sample_toilet(rng: np.random.Generator, pal: Palette) -> ToiletParams:
    """Draw a toilet."""
    mount = "wall" if rng.random() < 0.3 else "floor"
    tank = "none" if mount == "wall" else pick_one(rng, ["box", "slim"])
    cer = pal.get("ceramic", int(rng.integers(pal.n("ceramic"))))
    seat = (
        cer
        if rng.random() < 0.6
        else (pick_wood(rng, pal) if rng.random() < 0.5 else pal.get("paint", 1))
    )
    return ToiletParams(
        uniform_float(rng, 0.17, 0.21),
        uniform_float(rng, 0.5, 0.62),
        uniform_float(rng, 0.38, 0.43),
        mount,
        tank,
        uniform_float(rng, 0.34, 0.46),
        uniform_float(rng, 0.3, 0.42),
        rng.random() < 0.35,
        cer,
        seat,
    )


def build_toilet(p: ToiletParams, pal: Palette) -> Parts:
    """Toilet mesh; back at -z (against the wall)."""
    o = Parts(pal)
    ln = p.bowl_len
    zc = -ln / 2 + 0.16 + p.bowl_r * 0.9  # bowl centre
    td = 0.18 if p.tank == "box" else 0.13
    if p.mount == "floor":
        o.cyl(
            (0, (p.bowl_h - 0.12) / 2, zc - 0.03),
            p.bowl_r * 0.55,
            p.bowl_h - 0.12,
            p.ceramic,
            rt=p.bowl_r * 0.75,
            seg=14,
        )
    else:
        o.box(
            (0, p.bowl_h + 0.3, -ln / 2 + 0.01), (0.24, 0.16, 0.02), pal.get("paint", 0)
        )  # flush plate
        o.sph((0, p.bowl_h - 0.12, -ln / 2 + 0.12), (0.15, 0.12, 0.12), p.ceramic, rings=6, seg=12)
    o.sph((0, p.bowl_h - 0.11, zc), (p.bowl_r, 0.12, ln / 2 - 0.09), p.ceramic, rings=8, seg=16)
    o.cyl((0, p.bowl_h - 0.03, zc), p.bowl_r + 0.005, 0.04, p.ceramic, seg=16)
    seat = o.sub()
    seat.sph((0, 0, 0), (p.bowl_r + 0.01, 0.012, ln / 2 - 0.08), p.seat_mat, rings=4, seg=16)
    o.add(seat, affine(None, (0, p.bowl_h + 0.006, zc)))
    lid = o.sub()
    lid.sph((0, 0, 0), (p.bowl_r, 0.01, ln / 2 - 0.09), p.seat_mat, rings=4, seg=16)
    if p.lid_open:
        back = -ln / 2 + td + 0.02
        lid_len = ln / 2 - 0.09
        o.add(lid, affine(rot_x(-80), (0, p.bowl_h + 0.02 + lid_len, back + 0.03)))
    else:
        o.add(lid, affine(None, (0, p.bowl_h + 0.025, zc)))
    if p.tank != "none":
        tz = -ln / 2 + td / 2
        o.box((0, p.bowl_h + p.tank_h / 2 - 0.05, tz), (p.tank_w, p.tank_h, td), p.ceramic)
        o.box((0, p.bowl_h + p.tank_h - 0.04, tz), (p.tank_w + 0.02, 0.025, td + 0.02), p.ceramic)
        o.cyl((0, p.bowl_h + p.tank_h - 0.02, tz), 0.025, 0.01, pal.get("metal", 3), seg=10)
        o.box((0, (p.bowl_h - 0.05) / 2 + 0.1, tz), (0.16, p.bowl_h - 0.25, td * 0.8), p.ceramic)
    return o


# --------------------------------------------------------------------------- plant


@dataclass(frozen=True)
class PlantParams:
    """A potted plant: pot shape and material, foliage type, size, leaf material."""

    pot: str  # taper | cylinder | bowl | cube
    pot_r: float
    pot_h: float
    foliage: str  # bush | fronds | tree | sword
    height: float
    n_leaves: int
    leaf_size: float
    pot_mat: int
    leaf_mat: int
    seed: int


def sample_plant(rng: np.random.Generator, pal: Palette, small: bool = False) -> PlantParams:
    """Draw a potted plant (``small``: a table-top plant)."""
    foliage = pick_one(
        rng,
        ["bush", "fronds", "tree", "sword"],
        [0.3, 0.3, 0.2, 0.2] if not small else [0.45, 0.35, 0.0, 0.2],
    )
    if small:
        height, pot_r = uniform_float(rng, 0.25, 0.45), uniform_float(rng, 0.07, 0.11)
    else:
        height = (
            uniform_float(rng, 1.2, 1.8) if foliage == "tree" else uniform_float(rng, 0.55, 1.2)
        )
        pot_r = uniform_float(rng, 0.13, 0.24)
    return PlantParams(
        pick_one(rng, ["taper", "cylinder", "bowl", "cube"]),
        pot_r,
        pot_r * uniform_float(rng, 1.0, 1.8) if not small else pot_r * 1.3,
        foliage,
        height,
        int(rng.integers(14, 30)),
        uniform_float(rng, 0.7, 1.3),
        pal.get("pot", int(rng.integers(pal.n("pot")))),
        pal.get("leaf", int(rng.integers(pal.n("leaf")))),
        int(rng.integers(1 << 30)),
    )


def plant_radius(p: PlantParams) -> float:
    """Horizontal radius of the foliage (metres), for placement."""
    if p.foliage == "sword":
        return max(p.pot_r, 0.12 * p.height + 0.05)
    if p.foliage == "tree":
        return max(p.pot_r, 0.28 * p.height)
    return max(p.pot_r, 0.45 * p.height)


def build_plant(p: PlantParams, pal: Palette) -> Parts:
    """Potted plant mesh with many leaf blobs / fronds."""
    o = Parts(pal)
    rng = np.random.default_rng(p.seed)
    r, h = p.pot_r, p.pot_h
    if p.pot == "taper":
        o.cyl((0, h / 2, 0), r * 0.72, h, p.pot_mat, rt=r, seg=16)
    elif p.pot == "cylinder":
        o.cyl((0, h / 2, 0), r, h, p.pot_mat, seg=16)
        o.cyl((0, h - 0.01, 0), r * 1.06, 0.03, p.pot_mat, seg=16)
    elif p.pot == "bowl":
        o.cyl((0, 0.02, 0), r * 0.45, 0.04, p.pot_mat, seg=12)
        o.cyl((0, 0.04 + (h - 0.04) / 2, 0), r * 0.6, h - 0.04, p.pot_mat, rt=r * 1.05, seg=16)
    else:
        o.box((0, h / 2, 0), (2 * r * 0.9, h, 2 * r * 0.9), p.pot_mat)
    soil = pal.plain("soil", (62, 46, 34))
    o.cyl((0, h - 0.015, 0), r * 0.86, 0.02, soil, seg=14)
    top = h
    leaf = p.leaf_mat
    fh = p.height - h
    if p.foliage in ("bush", "tree"):
        if p.foliage == "tree":
            trunk_top = h + fh * 0.55
            o.tube(
                (0, h - 0.02, 0), (0.02, trunk_top, 0.01), 0.022, 0.014, pal.get("wood", 1), seg=8
            )
            cy, cr, ch = trunk_top + fh * 0.22, 0.28 * p.height, fh * 0.25
        else:
            cy, cr, ch = top + fh * 0.5, 0.45 * p.height - 0.04, fh * 0.48
        n = p.n_leaves + 10
        for _ in range(n):
            d = rng.normal(0, 1, 3)
            d /= np.linalg.norm(d) + 1e-9
            rad = rng.uniform(0.3, 1.0) ** 0.5
            c = np.array([d[0] * cr * rad, cy + d[1] * ch * rad, d[2] * cr * rad])
            c[1] = max(c[1], top + 0.04)
            s = rng.uniform(0.05, 0.11) * p.leaf_size * (0.6 + 0.4 * p.height)
            blob = o.sub()
            blob.sph((0, 0, 0), (s, s * 0.3, s * 0.6), leaf, rings=4, seg=7)
            o.add(blob, affine(rot_y(rng.uniform(0, 360)) @ rot_x(rng.uniform(-50, 50)), c))
    elif p.foliage == "fronds":
        for _ in range(p.n_leaves):
            yaw = rng.uniform(0, 360)
            tilt = rng.uniform(15, 70)
            ln = rng.uniform(0.5, 0.75) * fh * p.leaf_size
            ln = min(ln, fh / max(math.cos(math.radians(tilt)), 0.3))
            wid = ln * rng.uniform(0.12, 0.3)
            fr = o.sub()
            fr.sph((0, ln / 2, 0), (wid / 2, ln / 2, 0.008), leaf, rings=6, seg=6)
            fr.tube((0, 0, 0), (0, ln * 0.5, 0.0), 0.006, 0.004, leaf, seg=4)
            o.add(fr, affine(rot_y(yaw) @ rot_x(tilt), (0, top - 0.01, 0)))
    else:  # sword leaves
        for _ in range(p.n_leaves // 2 + 4):
            ln = fh * rng.uniform(0.55, 1.0)
            base = np.array([rng.uniform(-0.6, 0.6) * r, top - 0.01, rng.uniform(-0.6, 0.6) * r])
            lean = np.array([rng.normal(0, 0.12), 1.0, rng.normal(0, 0.12)])
            lean /= np.linalg.norm(lean)
            w0 = rng.uniform(0.02, 0.035)
            sw = o.sub()
            sw.sph((0, ln / 2, 0), (w0, ln / 2, w0 * 0.35), leaf, rings=6, seg=6)
            yaw = rng.uniform(0, 180)
            tilt = math.degrees(math.acos(lean[1]))
            o.add(sw, affine(rot_y(yaw) @ rot_x(tilt), base))
    return o
