"""Builders of seating: chairs (dining, office, armchair, stool) and couches."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simview.scene.furniture.palette import Palette
from simview.scene.furniture.primitives import Parts, affine, rot_x, rot_z
from simview.scene.furniture.sampling import (
    pick_metal,
    pick_one,
    pick_upholstery,
    pick_wood,
    uniform_float,
)

# --------------------------------------------------------------------------- chair


@dataclass(frozen=True)
class ChairParams:
    """A chair: dining/office/armchair with legs, seat, backrest and optional arms."""

    kind: str  # dining | office | armchair
    seat_w: float
    seat_d: float
    seat_h: float
    seat_t: float
    legs: str  # square | round | tapered | pedestal | sled
    leg_t: float
    back: str  # solid | slats | rails | upholstered
    back_h: float
    back_tilt: float
    n_slats: int
    arms: str  # none | wood | block
    arm_w: float
    stretchers: bool
    cushion: bool
    frame_mat: int
    seat_mat: int
    back_mat: int


def sample_chair(rng: np.random.Generator, pal: Palette, kind: str) -> ChairParams:
    """Draw a chair of one kind (``dining``, ``office`` or ``armchair``)."""
    wood = rng.random() < 0.6
    frame = pick_wood(rng, pal) if wood else pick_metal(rng, pal)
    up = pick_upholstery(rng, pal)
    if kind == "armchair":
        return ChairParams(
            kind,
            uniform_float(rng, 0.52, 0.72),
            uniform_float(rng, 0.6, 0.75),
            uniform_float(rng, 0.4, 0.46),
            uniform_float(rng, 0.1, 0.16),
            pick_one(rng, ["square", "round", "tapered"]),
            uniform_float(rng, 0.04, 0.06),
            "upholstered",
            uniform_float(rng, 0.4, 0.62),
            uniform_float(rng, 6, 14),
            0,
            pick_one(rng, ["block", "wood", "block"]),
            uniform_float(rng, 0.08, 0.2),
            False,
            True,
            pick_wood(rng, pal),
            up,
            up,
        )
    if kind == "office":
        back = pick_one(rng, ["upholstered", "solid", "rails"], [0.5, 0.3, 0.2])
        return ChairParams(
            kind,
            uniform_float(rng, 0.44, 0.52),
            uniform_float(rng, 0.42, 0.5),
            uniform_float(rng, 0.44, 0.5),
            uniform_float(rng, 0.06, 0.09),
            "pedestal",
            0.03,
            back,
            uniform_float(rng, 0.38, 0.6),
            uniform_float(rng, 4, 12),
            3,
            pick_one(rng, ["none", "wood"], [0.4, 0.6]),
            0.05,
            False,
            rng.random() < 0.5,
            pick_metal(rng, pal),
            up,
            up if rng.random() < 0.7 else pick_upholstery(rng, pal),
        )
    back = pick_one(rng, ["solid", "slats", "rails", "upholstered"])
    legs = pick_one(rng, ["square", "round", "tapered", "sled"], [0.3, 0.25, 0.3, 0.15])
    if legs == "sled":
        frame = pick_metal(rng, pal)
    seat = up if rng.random() < 0.6 else frame
    return ChairParams(
        "dining",
        uniform_float(rng, 0.4, 0.5),
        uniform_float(rng, 0.4, 0.48),
        uniform_float(rng, 0.44, 0.48),
        uniform_float(rng, 0.03, 0.06),
        legs,
        uniform_float(rng, 0.025, 0.045),
        back,
        uniform_float(rng, 0.35, 0.55),
        uniform_float(rng, 2, 12),
        int(rng.integers(2, 6)),
        "wood" if rng.random() < 0.15 else "none",
        0.05,
        rng.random() < 0.35,
        seat is up and rng.random() < 0.5,
        frame,
        seat,
        seat if back == "upholstered" else (frame if rng.random() < 0.7 else seat),
    )


def build_chair(p: ChairParams, pal: Palette) -> Parts:
    """Chair mesh: legs (or pedestal/sled), seat, backrest, arms."""
    o = Parts(pal)
    sw, sd, sh, st, lt = p.seat_w, p.seat_d, p.seat_h, p.seat_t, p.leg_t
    if p.kind == "armchair":
        aw = p.arm_w if p.arms == "block" else 0.05
        w = sw + 2 * aw
        leg_h = 0.1
        base_top = sh - st
        for sx in (-1, 1):
            for sz in (-1, 1):
                x, z = sx * (w / 2 - 0.05), sz * (sd / 2 - 0.05)
                if p.legs == "square":
                    o.box((x, leg_h / 2, z), (lt, leg_h, lt), p.frame_mat)
                else:
                    o.cyl((x, leg_h / 2, z), lt * 0.35, leg_h, p.frame_mat, rt=lt * 0.5, seg=10)
        o.box((0, (leg_h + base_top) / 2, 0), (w, base_top - leg_h, sd), p.seat_mat)
        o.box((0, sh - st / 2, 0.04), (sw - 0.01, st, sd - 0.16), p.seat_mat)
        bt = 0.16
        back = o.sub()
        back.box(
            (0, p.back_h / 2 + 0.08, 0),
            (w if p.arms == "block" else sw + 0.04, p.back_h + 0.16, bt),
            p.back_mat,
        )
        o.add(back, affine(rot_x(-p.back_tilt), (0, base_top - 0.08, -sd / 2 + bt / 2)))
        arm_h = sh + _arm_rise(p)
        for sx in (-1, 1):
            if p.arms == "block":
                o.box(
                    (sx * (w / 2 - aw / 2), (leg_h + arm_h) / 2, 0),
                    (aw, arm_h - leg_h, sd),
                    p.seat_mat,
                )
            else:
                o.box((sx * (w / 2 - 0.025), arm_h, 0.02), (0.06, 0.035, sd * 0.9), p.frame_mat)
                o.box(
                    (sx * (w / 2 - 0.025), (base_top + arm_h) / 2, sd * 0.38),
                    (0.04, arm_h - base_top, 0.04),
                    p.frame_mat,
                )
        return o
    hgt = sh - st
    inset = 0.02
    if p.legs in ("square", "round", "tapered"):
        for sx in (-1, 1):
            for sz in (-1, 1):
                x, z = sx * (sw / 2 - lt / 2 - inset), sz * (sd / 2 - lt / 2 - inset)
                if p.legs == "square":
                    o.box((x, hgt / 2, z), (lt, hgt, lt), p.frame_mat)
                elif p.legs == "round":
                    o.cyl((x, hgt / 2, z), lt / 2, hgt, p.frame_mat, seg=10)
                else:
                    o.cyl((x, hgt / 2, z), lt * 0.28, hgt, p.frame_mat, rt=lt * 0.55, seg=10)
        if p.stretchers:
            ys = hgt * 0.3
            for sx in (-1, 1):
                o.box(
                    (sx * (sw / 2 - lt / 2 - inset), ys, 0),
                    (lt * 0.5, lt * 0.5, sd - 2 * inset - lt),
                    p.frame_mat,
                )
            o.box((0, ys * 1.3, 0), (sw - 2 * inset - lt, lt * 0.5, lt * 0.5), p.frame_mat)
    elif p.legs == "pedestal":
        o.cyl((0, (0.1 + hgt) / 2, 0), 0.025, hgt - 0.1, p.frame_mat, seg=10)
        o.cyl((0, 0.09, 0), 0.04, 0.05, p.frame_mat, seg=10)
        for k in range(5):
            a = 2 * math.pi * k / 5
            end = (0.3 * math.cos(a), 0.055, 0.3 * math.sin(a))
            o.tube((0, 0.08, 0), end, 0.022, 0.015, p.frame_mat, seg=6)
            o.sph((end[0], 0.025, end[2]), 0.025, pal.plain("caster", (30, 30, 30)), rings=4, seg=6)
    else:  # sled
        r = 0.011
        for sx in (-1, 1):
            x = sx * (sw / 2 - 0.03)
            o.tube((x, r, -sd / 2 + 0.02), (x, r, sd / 2 - 0.02), r, r, p.frame_mat, seg=6)
            o.tube((x, r, sd / 2 - 0.02), (x, hgt, sd / 2 - 0.06), r, r, p.frame_mat, seg=6)
            o.tube((x, r, -sd / 2 + 0.02), (x, hgt, -sd / 2 + 0.06), r, r, p.frame_mat, seg=6)
            o.tube(
                (x, hgt - r, sd / 2 - 0.06), (x, hgt - r, -sd / 2 + 0.06), r, r, p.frame_mat, seg=6
            )
    o.box((0, sh - st / 2, 0), (sw, st, sd), p.seat_mat)
    if p.cushion:
        o.box((0, sh + 0.02, 0.01), (sw - 0.03, 0.04, sd - 0.05), p.seat_mat)
    # backrest in its own frame, pivoting about the seat's back edge
    back = o.sub()
    bh = p.back_h
    if p.back in ("solid", "upholstered"):
        t = 0.02 if p.back == "solid" else 0.07
        wfrac = 1.0 if p.back == "upholstered" else 0.92
        if p.legs in ("square", "round", "tapered") and p.back == "solid":
            for sx in (-1, 1):
                back.box((sx * (sw / 2 - lt / 2 - inset), bh / 2, 0), (lt, bh, lt), p.frame_mat)
            back.box((0, bh * 0.62, 0), (sw - 2 * inset, bh * 0.55, t), p.back_mat)
        else:
            back.box((0, bh / 2 + 0.04, 0), (sw * wfrac, bh - 0.04, t), p.back_mat)
            if p.legs == "pedestal":
                back.box((0, 0.06, -0.01), (0.06, 0.14, 0.02), p.frame_mat)
    else:
        post = lt if p.legs in ("square", "round", "tapered") else 0.022
        for sx in (-1, 1):
            back.box((sx * (sw / 2 - post / 2 - inset), bh / 2, 0), (post, bh, post), p.frame_mat)
        inner = sw - 2 * inset - 2 * post
        back.box((0, bh - 0.04, 0), (inner, 0.07, 0.022), p.back_mat)
        if p.back == "slats":
            n = p.n_slats
            sl_w = inner / (2 * n + 1)
            for k in range(n):
                x = -inner / 2 + sl_w * (2 * k + 1.5)
                back.box((x, (bh - 0.08) / 2 + 0.02, 0), (sl_w, bh - 0.1, 0.015), p.back_mat)
        else:
            for k in range(max(1, p.n_slats - 2)):
                back.box((0, bh * (0.3 + 0.2 * k), 0), (inner, 0.05, 0.02), p.back_mat)
    o.add(back, affine(rot_x(-p.back_tilt), (0, sh, -sd / 2 + 0.02)))
    if p.arms == "wood":
        arm_h = sh + _arm_rise(p)
        for sx in (-1, 1):
            o.box((sx * (sw / 2 + 0.015), arm_h, -0.02), (0.045, 0.03, sd * 0.8), p.frame_mat)
            o.box(
                (sx * (sw / 2 + 0.015), (sh + arm_h) / 2, sd * 0.3),
                (0.03, arm_h - sh, 0.03),
                p.frame_mat,
            )
    return o


def _arm_rise(p: ChairParams) -> float:
    return 0.2 + 0.04 * (p.arm_w - 0.05)


# --------------------------------------------------------------------------- couch


@dataclass(frozen=True)
class CouchParams:
    """A couch: base, seat cushions, back (cushions or solid), arms, legs, optional chaise."""

    n_seats: int
    seat_w: float
    depth: float
    seat_h: float
    leg_h: float
    legs: str  # peg | block | tapered | none
    arms: str  # box | roll | track | none
    arm_w: float
    arm_h: float
    back_h: float
    back: str  # cushions | solid | channel
    bench: bool
    chaise: str  # none | left | right
    n_pillows: int
    fabric: int
    pillow_mat: int
    leg_mat: int


def sample_couch(rng: np.random.Generator, pal: Palette, small: bool = False) -> CouchParams:
    """Draw a couch (``small``: a two-seater)."""
    n = 2 if small or rng.random() < 0.45 else 3
    return CouchParams(
        n,
        uniform_float(rng, 0.56, 0.72),
        uniform_float(rng, 0.82, 0.98),
        uniform_float(rng, 0.4, 0.47),
        uniform_float(rng, 0.04, 0.16),
        pick_one(rng, ["peg", "block", "tapered", "none"], [0.3, 0.25, 0.3, 0.15]),
        pick_one(rng, ["box", "roll", "track", "none"], [0.35, 0.25, 0.3, 0.1]),
        uniform_float(rng, 0.1, 0.24),
        uniform_float(rng, 0.55, 0.68),
        uniform_float(rng, 0.75, 0.95),
        pick_one(rng, ["cushions", "solid", "channel"], [0.5, 0.25, 0.25]),
        rng.random() < 0.3,
        pick_one(rng, ["none", "left", "right"], [0.7, 0.15, 0.15]) if n == 3 else "none",
        int(rng.integers(0, 4)),
        pick_upholstery(rng, pal, 0.2),
        pal.get("fabric", int(rng.integers(pal.n("fabric")))),
        pick_wood(rng, pal) if rng.random() < 0.7 else pick_metal(rng, pal),
    )


def build_couch(p: CouchParams, pal: Palette) -> Parts:
    """Couch mesh (front +z)."""
    o = Parts(pal)
    aw = 0.0 if p.arms == "none" else (0.09 if p.arms == "track" else p.arm_w)
    inner = p.n_seats * p.seat_w
    w = inner + 2 * aw
    d = p.depth
    lh = p.leg_h if p.legs != "none" else 0.0
    ct = 0.14
    base_top = p.seat_h - ct
    bt = 0.18
    # legs
    if p.legs != "none":
        xs = [-w / 2 + 0.06, w / 2 - 0.06] + ([0.0] if p.n_seats == 3 else [])
        for x in xs:
            for z in (-d / 2 + 0.06, d / 2 - 0.06):
                if p.legs == "block":
                    o.box((x, lh / 2, z), (0.06, lh, 0.06), p.leg_mat)
                elif p.legs == "tapered":
                    o.cyl((x, lh / 2, z), 0.014, lh, p.leg_mat, rt=0.025, seg=8)
                else:
                    o.cyl((x, lh / 2, z), 0.025, lh, p.leg_mat, seg=8)
    chaise_extra = 0.65
    o.box((0, (lh + base_top) / 2, 0), (w, base_top - lh, d), p.fabric)
    # seat cushions
    cd = d - bt - 0.03
    cz = -d / 2 + bt + cd / 2 + 0.01
    if p.bench:
        o.box((0, base_top + ct / 2, cz), (inner - 0.01, ct, cd), p.fabric)
    else:
        for k in range(p.n_seats):
            x = -inner / 2 + p.seat_w * (k + 0.5)
            o.box((x, base_top + ct / 2, cz), (p.seat_w - 0.012, ct, cd), p.fabric)
    if p.chaise != "none":
        sx = -1 if p.chaise == "left" else 1
        x = sx * (inner / 2 - p.seat_w / 2)
        z = d / 2 + chaise_extra / 2
        o.box(
            (x + sx * aw / 2, (lh + base_top) / 2, z),
            (p.seat_w + aw, base_top - lh, chaise_extra),
            p.fabric,
        )
        o.box(
            (x, base_top + ct / 2, z - 0.01), (p.seat_w - 0.012, ct, chaise_extra + 0.02), p.fabric
        )
        if p.legs != "none":
            o.box(
                (x + sx * aw / 2, lh / 2, d / 2 + chaise_extra - 0.06), (0.05, lh, 0.05), p.leg_mat
            )
    # back
    o.box(
        (0, (base_top + p.back_h) / 2, -d / 2 + bt / 2),
        (inner + 2 * aw, p.back_h - base_top, bt),
        p.fabric,
    )
    if p.back == "cushions":
        cush = o.sub()
        for k in range(p.n_seats):
            x = -inner / 2 + p.seat_w * (k + 0.5)
            cush.box((x, 0.22, 0.07), (p.seat_w - 0.015, 0.44, 0.14), p.fabric)
        o.add(cush, affine(rot_x(-12), (0, p.seat_h, -d / 2 + bt)))
    elif p.back == "channel":
        for k in range(p.n_seats * 3):
            x = -inner / 2 + inner / (p.n_seats * 3) * (k + 0.5)
            o.box(
                (x, (p.seat_h + p.back_h) / 2 - 0.02, -d / 2 + bt + 0.02),
                (inner / (p.n_seats * 3) - 0.02, p.back_h - p.seat_h - 0.06, 0.04),
                p.fabric,
            )
    # arms
    for sx in (-1, 1):
        if aw == 0:
            continue
        x = sx * (w / 2 - aw / 2)
        if p.arms == "roll":
            r = aw * 0.65
            o.box((x, (lh + p.arm_h - r) / 2, 0), (aw, p.arm_h - r - lh, d), p.fabric)
            o.tube((x, p.arm_h - r, -d / 2), (x, p.arm_h - r, d / 2), r, r, p.fabric, seg=12)
        else:
            o.box((x, (lh + p.arm_h) / 2, 0), (aw, p.arm_h - lh, d), p.fabric)
    # throw pillows lean on the back near the arms
    for k in range(p.n_pillows):
        side = -1 if k % 2 == 0 else 1
        x = side * (inner / 2 - 0.26 - 0.3 * (k // 2))
        pil = o.sub()
        pil.sph((0, 0, 0), (0.2, 0.19, 0.065), p.pillow_mat, rings=6, seg=10)
        o.add(pil, affine(rot_x(-15) @ rot_z(8 * side), (x, p.seat_h + 0.2, -d / 2 + bt + 0.17)))
    return o
