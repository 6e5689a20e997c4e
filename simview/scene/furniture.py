"""Parametrised furniture for the procedural homes: materials palette, part builders, samplers.

Every object is built in its own local frame: metres, y up, origin on the floor at the centre of
its footprint, width along x, depth along z, **front facing +z** (the back goes against a wall).
A ``sample_*`` function draws a frozen parameter record from a generator; a ``build_*`` function
turns the record into :class:`Parts` deterministically, so two objects can share a shape and
differ only in fabric (``dataclasses.replace`` one material) or share a fabric and differ in shape.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from simview.scene import textures as tx
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material

# --------------------------------------------------------------------------- palette

_WOODS = [  # (light, dark)
    ((205, 165, 115), (150, 105, 62)),  # oak
    ((125, 84, 52), (72, 46, 28)),  # walnut
    ((170, 95, 58), (112, 56, 32)),  # cherry
    ((228, 196, 148), (182, 142, 92)),  # pine
    ((70, 52, 42), (34, 25, 20)),  # ebony stain
    ((226, 216, 200), (188, 174, 154)),  # white-washed
    ((232, 204, 164), (196, 160, 116)),  # maple
    ((150, 105, 65), (98, 66, 38)),  # teak
]
_FABRIC_COLORS = [
    (128, 130, 134),  # grey
    (62, 64, 70),  # charcoal
    (196, 180, 152),  # beige
    (46, 62, 104),  # navy
    (38, 112, 118),  # teal
    (200, 152, 44),  # mustard
    (102, 110, 58),  # olive
    (160, 78, 48),  # rust
    (210, 160, 160),  # blush
    (232, 224, 206),  # cream
    (40, 88, 60),  # forest
    (118, 36, 48),  # burgundy
    (136, 166, 196),  # light blue
    (92, 70, 110),  # plum
]
_WEAVES = ["plain", "twill", "herringbone", "velvet", "boucle", "stripe", "check"]
_PAINTS = [
    (238, 238, 234),  # white
    (36, 36, 38),  # black
    (150, 152, 150),  # grey
    (146, 168, 140),  # sage
    (44, 58, 92),  # navy
    (212, 170, 70),  # ochre
    (172, 60, 50),  # red
    (224, 210, 186),  # sand
]
_METALS = [(176, 178, 182), (48, 48, 52), (196, 156, 84), (210, 212, 216)]
_WALLS = [
    (236, 232, 222),
    (226, 220, 204),
    (214, 222, 226),
    (222, 210, 198),
    (205, 216, 200),
    (236, 226, 214),
    (200, 206, 214),
]
_LEATHERS = [(92, 56, 34), (34, 30, 30), (160, 110, 70), (120, 40, 34)]
_CERAMICS = [(240, 240, 236), (230, 226, 214), (210, 214, 218)]
_POTS = [  # (kind, colour)
    ("terracotta", (176, 92, 60)),
    ("ceramic", (232, 232, 228)),
    ("ceramic", (40, 42, 46)),
    ("ceramic", (70, 110, 140)),
    ("wicker", (180, 145, 96)),
    ("ceramic", (190, 120, 90)),
    ("metal", (170, 172, 176)),
]
_LEAVES = [(58, 110, 40), (38, 84, 34), (86, 130, 48), (48, 96, 64), (100, 118, 52)]
_TILES = [
    ((232, 232, 228), (170, 170, 168), None),
    ((190, 204, 210), (150, 156, 158), None),
    ((222, 216, 204), (168, 160, 150), (70, 70, 74)),
    ((120, 128, 130), (80, 84, 86), None),
    ((214, 196, 170), (150, 136, 118), None),
]
_CARPETS = [(140, 136, 128), (96, 104, 120), (176, 160, 140), (120, 92, 84)]
_MARBLES = [
    ((236, 236, 232), (120, 124, 130)),
    ((56, 56, 60), (170, 170, 172)),
    ((214, 200, 180), (150, 120, 96)),
]


def _key_seed(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(key.encode())])


def _jit(rng: np.random.Generator, col: tuple[int, int, int], amount: float = 12.0) -> np.ndarray:
    return np.clip(np.asarray(col, np.float64) + rng.normal(0, amount, 3), 0, 255)


@dataclass(frozen=True)
class MatSpec:
    """Recipe of one material: which texture function, its colours and the texture repeat."""

    family: str
    colors: tuple[tuple[float, ...], ...]
    variant: str = ""
    uv_scale: float = 1.0


class Palette:
    """The materials of one home, created lazily on first use.

    Each family (``wood``, ``fabric``, ``paint``...) has a few entries whose colours are drawn
    from the home's generator at construction; a texture is made from its own generator keyed by
    (home seed, material key), so it does not depend on the order of use.

    Args:
        builder: the home's mesh builder (materials are registered in it).
        rng: the home's generator (used here only to draw the colour recipes).
        seed: the home seed (keys each texture's own generator).
        tex_size: side of the large textures in pixels (fabrics use half).
    """

    FAMILY_SIZES = {
        "wood": 6,
        "fabric": 12,
        "leather": 3,
        "paint": 7,
        "metal": 4,
        "wall": 5,
        "floorwood": 2,
        "tile": 3,
        "carpet": 2,
        "ceramic": 2,
        "pot": 6,
        "leaf": 4,
        "marble": 2,
        "book": 6,
    }

    def __init__(
        self, builder: MeshBuilder, rng: np.random.Generator, seed: int, tex_size: int = 256
    ) -> None:
        self._b = builder
        self._seed = int(seed)
        self.tex_size = int(tex_size)
        self._index: dict[str, int] = {}
        self._scale: dict[int, float] = {}
        self.specs: dict[str, list[MatSpec]] = {}
        s = self.specs

        def pick(n: int, pool: int) -> list[int]:
            return (
                [int(i) for i in rng.permutation(pool)[:n]]
                if n <= pool
                else [int(i) for i in rng.integers(0, pool, n)]
            )

        s["wood"] = [
            MatSpec(
                "wood",
                (tuple(_jit(rng, _WOODS[i][0], 8)), tuple(_jit(rng, _WOODS[i][1], 8))),
                uv_scale=0.8,
            )
            for i in pick(6, len(_WOODS))
        ]
        fab = pick(12, len(_FABRIC_COLORS))
        s["fabric"] = []
        for k, i in enumerate(fab):
            weave = (
                _WEAVES[int(rng.integers(len(_WEAVES)))]
                if k >= 4
                else ["plain", "twill", "velvet", "boucle"][k]
            )
            acc = _FABRIC_COLORS[fab[(k + 3) % len(fab)]]
            s["fabric"].append(
                MatSpec(
                    "fabric",
                    (tuple(_jit(rng, _FABRIC_COLORS[i], 10)), tuple(_jit(rng, acc, 6))),
                    weave,
                    0.3,
                )
            )
        s["leather"] = [
            MatSpec("leather", (tuple(_jit(rng, _LEATHERS[i], 8)),), uv_scale=0.4)
            for i in pick(3, 4)
        ]
        s["paint"] = [
            MatSpec("paint", (tuple(_jit(rng, _PAINTS[i], 5)),), uv_scale=1.0) for i in range(7)
        ]
        s["metal"] = [
            MatSpec("metal", (tuple(_jit(rng, _METALS[i], 4)),), uv_scale=0.5) for i in range(4)
        ]
        s["wall"] = [
            MatSpec("wall", (tuple(_jit(rng, _WALLS[i], 4)),), uv_scale=1.5)
            for i in pick(5, len(_WALLS))
        ]
        s["floorwood"] = [
            MatSpec(
                "planks",
                (tuple(_jit(rng, _WOODS[i][0], 8)), tuple(_jit(rng, _WOODS[i][1], 8))),
                uv_scale=1.6,
            )
            for i in pick(2, len(_WOODS))
        ]
        s["tile"] = [
            MatSpec(
                "tile",
                tuple(tuple(float(v) for v in c) for c in _TILES[i] if c is not None),
                "check" if _TILES[i][2] is not None else str(int(rng.choice([2, 3, 4]))),
                uv_scale=float(rng.uniform(0.6, 1.2)),
            )
            for i in pick(3, len(_TILES))
        ]
        s["carpet"] = [
            MatSpec("carpet", (tuple(_jit(rng, _CARPETS[i], 8)),), uv_scale=0.5) for i in pick(2, 4)
        ]
        s["ceramic"] = [MatSpec("ceramic", (_CERAMICS[i],), uv_scale=1.0) for i in pick(2, 3)]
        s["pot"] = [
            MatSpec("pot", (tuple(_jit(rng, _POTS[i][1], 6)),), _POTS[i][0], uv_scale=0.4)
            for i in pick(6, len(_POTS))
        ]
        s["leaf"] = [
            MatSpec(
                "leaf",
                (tuple(_jit(rng, _LEAVES[i], 6)),),
                "var" if rng.random() < 0.3 else "",
                0.25,
            )
            for i in pick(4, len(_LEAVES))
        ]
        s["marble"] = [
            MatSpec(
                "marble",
                (tuple(float(v) for v in _MARBLES[i][0]), tuple(float(v) for v in _MARBLES[i][1])),
                uv_scale=1.2,
            )
            for i in pick(2, 3)
        ]
        s["book"] = [
            MatSpec("paint", (tuple(float(v) for v in rng.uniform(30, 220, 3)),), uv_scale=0.3)
            for _ in range(6)
        ]
        self._unique = 0

    def n(self, family: str) -> int:
        """How many entries a family has."""
        return len(self.specs[family])

    def get(self, family: str, index: int) -> int:
        """Material index of entry ``index`` (mod the family size) of a family."""
        idx = int(index) % len(self.specs[family])
        key = f"{family}/{idx}"
        if key not in self._index:
            spec = self.specs[family][idx]
            tex = self._texture(spec, _key_seed(self._seed, key))
            m = self._b.add_material(
                Material(color=tex.reshape(-1, 3).mean(0).astype(np.uint8), texture=tex, name=key)
            )
            self._index[key] = m
            self._scale[m] = spec.uv_scale
        return self._index[key]

    def unique(self, kind: str, image: Callable[[np.random.Generator], np.ndarray]) -> int:
        """A one-off material (tv screen, painting, rug) whose image is mapped once (UV 0..1)."""
        key = f"{kind}/u{self._unique}"
        self._unique += 1
        tex = image(_key_seed(self._seed, key))
        m = self._b.add_material(
            Material(color=tex.reshape(-1, 3).mean(0).astype(np.uint8), texture=tex, name=key)
        )
        self._scale[m] = 1.0
        return m

    def plain(self, name: str, color: tuple[int, int, int]) -> int:
        """An untextured material (used for tiny parts such as screens' glow or handles)."""
        key = f"plain/{name}"
        if key not in self._index:
            m = self._b.add_material(Material(color=np.asarray(color, np.uint8), name=key))
            self._index[key] = m
            self._scale[m] = 1.0
        return self._index[key]

    def scale(self, material: int) -> float:
        """Texture repeat in metres of a material."""
        return self._scale.get(material, 1.0)

    def _texture(self, spec: MatSpec, rng: np.random.Generator) -> np.ndarray:
        big, small = self.tex_size, max(32, self.tex_size // 2)
        c = spec.colors
        f = spec.family
        if f == "wood":
            return tx.wood(rng, c[0], c[1], big)
        if f == "planks":
            return tx.planks(rng, c[0], c[1], big)
        if f == "fabric":
            return tx.fabric(rng, c[0], small, spec.variant, c[1])
        if f == "leather":
            return tx.leather(rng, c[0], small)
        if f == "paint":
            return tx.paint(rng, c[0], 64)
        if f == "metal":
            return tx.metal(rng, c[0], small)
        if f == "wall":
            return tx.plaster(rng, c[0], small)
        if f == "tile":
            if spec.variant == "check":
                return tx.tile(rng, c[0], c[1], big, n=4, second=c[2])
            return tx.tile(rng, c[0], c[1], big, n=int(spec.variant))
        if f == "carpet":
            return tx.carpet(rng, c[0], small)
        if f == "ceramic":
            return tx.ceramic(rng, c[0], 64)
        if f == "pot":
            if spec.variant == "terracotta":
                return tx.terracotta(rng, c[0], small)
            if spec.variant == "wicker":
                return tx.wicker(rng, c[0], small)
            if spec.variant == "metal":
                return tx.metal(rng, c[0], small)
            return tx.ceramic(rng, c[0], 64)
        if f == "leaf":
            return tx.leaves(rng, c[0], small, variegated=spec.variant == "var")
        if f == "marble":
            return tx.marble(rng, c[0], c[1], big)
        raise ValueError(f"unknown material family {f}")


# --------------------------------------------------------------------------- parts


def rot_x(deg: float) -> np.ndarray:
    """(3, 3) rotation about +x (positive tips +y towards +z)."""
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def rot_y(deg: float) -> np.ndarray:
    """(3, 3) rotation about +y (positive turns +z towards +x), as MeshBuilder.add_box's yaw."""
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rot_z(deg: float) -> np.ndarray:
    """(3, 3) rotation about +z (positive tips +x towards +y)."""
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def affine(
    rot: np.ndarray | None = None, t: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """(4, 4) matrix x -> rot @ x + t."""
    m = np.eye(4)
    if rot is not None:
        m[:3, :3] = rot
    m[:3, 3] = np.asarray(t, np.float64)
    return m


class Parts:
    """A local mesh of one object (placeholder instance id 1; materials from a palette)."""

    def __init__(self, pal: Palette) -> None:
        self.pal = pal
        self.b = MeshBuilder("part")

    def box(
        self,
        c: tuple[float, float, float],
        s: tuple[float, float, float],
        m: int,
        *,
        yaw: float = 0.0,
        skip: tuple[str, ...] = (),
    ) -> None:
        """Box centred at c with size s (metres)."""
        self.b.add_box(c, s, 1, m, uv_scale=self.pal.scale(m), yaw_deg=yaw, skip=skip)

    def cyl(
        self,
        c: tuple[float, float, float],
        r: float,
        h: float,
        m: int,
        *,
        rt: float | None = None,
        seg: int = 16,
    ) -> None:
        """Vertical (tapered) cylinder centred at c (mid-height)."""
        self.b.add_cylinder(c, r, h, 1, m, segments=seg, uv_scale=self.pal.scale(m), radius_top=rt)

    def sph(
        self,
        c: tuple[float, float, float] | np.ndarray,
        r: float | tuple[float, float, float],
        m: int,
        *,
        rings: int = 8,
        seg: int = 12,
    ) -> None:
        """Sphere or axis-aligned ellipsoid."""
        self.b.add_sphere(c, r, 1, m, rings=rings, segments=seg, uv_scale=self.pal.scale(m))

    def tube(
        self,
        p0: tuple[float, float, float] | np.ndarray,
        p1: tuple[float, float, float] | np.ndarray,
        r0: float,
        r1: float,
        m: int,
        *,
        seg: int = 10,
    ) -> None:
        """Cylinder or cone along any axis."""
        self.b.add_tube(p0, p1, r0, r1, 1, m, segments=seg, uv_scale=self.pal.scale(m))

    def quad(self, corners: np.ndarray, m: int, uvs: np.ndarray | None = None) -> None:
        """Planar quad (explicit UVs map an image once)."""
        self.b.add_quad(corners, 1, m, uvs=uvs, uv_scale=self.pal.scale(m))

    def add(self, other: Parts, matrix: np.ndarray) -> None:
        """Append another local mesh moved by a (4, 4) matrix."""
        self.b.add_builder(other.b, 1, matrix=matrix)

    def sub(self) -> Parts:
        """A fresh local mesh sharing the palette."""
        return Parts(self.pal)


def _u(rng: np.random.Generator, a: float, b: float) -> float:
    return float(rng.uniform(a, b))


def _choice(
    rng: np.random.Generator, options: list[str] | tuple[str, ...], p: list[float] | None = None
) -> str:
    return str(options[int(rng.choice(len(options), p=p))])


def _upholstery(rng: np.random.Generator, pal: Palette, leather_p: float = 0.2) -> int:
    if rng.random() < leather_p:
        return pal.get("leather", int(rng.integers(pal.n("leather"))))
    return pal.get("fabric", int(rng.integers(pal.n("fabric"))))


def _wood(rng: np.random.Generator, pal: Palette) -> int:
    return pal.get("wood", int(rng.integers(pal.n("wood"))))


def _metal(rng: np.random.Generator, pal: Palette) -> int:
    return pal.get("metal", int(rng.integers(pal.n("metal"))))


def _paint(rng: np.random.Generator, pal: Palette) -> int:
    return pal.get("paint", int(rng.integers(pal.n("paint"))))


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
    frame = _wood(rng, pal) if wood else _metal(rng, pal)
    up = _upholstery(rng, pal)
    if kind == "armchair":
        return ChairParams(
            kind,
            _u(rng, 0.52, 0.72),
            _u(rng, 0.6, 0.75),
            _u(rng, 0.4, 0.46),
            _u(rng, 0.1, 0.16),
            _choice(rng, ["square", "round", "tapered"]),
            _u(rng, 0.04, 0.06),
            "upholstered",
            _u(rng, 0.4, 0.62),
            _u(rng, 6, 14),
            0,
            _choice(rng, ["block", "wood", "block"]),
            _u(rng, 0.08, 0.2),
            False,
            True,
            _wood(rng, pal),
            up,
            up,
        )
    if kind == "office":
        back = _choice(rng, ["upholstered", "solid", "rails"], [0.5, 0.3, 0.2])
        return ChairParams(
            kind,
            _u(rng, 0.44, 0.52),
            _u(rng, 0.42, 0.5),
            _u(rng, 0.44, 0.5),
            _u(rng, 0.06, 0.09),
            "pedestal",
            0.03,
            back,
            _u(rng, 0.38, 0.6),
            _u(rng, 4, 12),
            3,
            _choice(rng, ["none", "wood"], [0.4, 0.6]),
            0.05,
            False,
            rng.random() < 0.5,
            _metal(rng, pal),
            up,
            up if rng.random() < 0.7 else _upholstery(rng, pal),
        )
    back = _choice(rng, ["solid", "slats", "rails", "upholstered"])
    legs = _choice(rng, ["square", "round", "tapered", "sled"], [0.3, 0.25, 0.3, 0.15])
    if legs == "sled":
        frame = _metal(rng, pal)
    seat = up if rng.random() < 0.6 else frame
    return ChairParams(
        "dining",
        _u(rng, 0.4, 0.5),
        _u(rng, 0.4, 0.48),
        _u(rng, 0.44, 0.48),
        _u(rng, 0.03, 0.06),
        legs,
        _u(rng, 0.025, 0.045),
        back,
        _u(rng, 0.35, 0.55),
        _u(rng, 2, 12),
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
        _u(rng, 0.56, 0.72),
        _u(rng, 0.82, 0.98),
        _u(rng, 0.4, 0.47),
        _u(rng, 0.04, 0.16),
        _choice(rng, ["peg", "block", "tapered", "none"], [0.3, 0.25, 0.3, 0.15]),
        _choice(rng, ["box", "roll", "track", "none"], [0.35, 0.25, 0.3, 0.1]),
        _u(rng, 0.1, 0.24),
        _u(rng, 0.55, 0.68),
        _u(rng, 0.75, 0.95),
        _choice(rng, ["cushions", "solid", "channel"], [0.5, 0.25, 0.25]),
        rng.random() < 0.3,
        _choice(rng, ["none", "left", "right"], [0.7, 0.15, 0.15]) if n == 3 else "none",
        int(rng.integers(0, 4)),
        _upholstery(rng, pal, 0.2),
        pal.get("fabric", int(rng.integers(pal.n("fabric")))),
        _wood(rng, pal) if rng.random() < 0.7 else _metal(rng, pal),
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
    """Draw a bed no wider than ``max_width`` metres."""
    widths = [w for w in (0.9, 1.2, 1.4, 1.6, 1.8) if w <= max_width] or [0.9]
    width = float(widths[int(rng.integers(len(widths)))]) + _u(rng, 0, 0.04)
    wood_frame = rng.random() < 0.6
    frame = _wood(rng, pal) if wood_frame else _upholstery(rng, pal, 0.2)
    head = _choice(rng, ["panel", "upholstered", "slats", "none"], [0.3, 0.35, 0.25, 0.1])
    return BedParams(
        width,
        _u(rng, 2.0, 2.12),
        _u(rng, 0.22, 0.36),
        rng.random() < 0.5,
        _u(rng, 0.16, 0.26),
        head,
        _u(rng, 0.85, 1.3),
        rng.random() < 0.3,
        _u(rng, 0.55, 0.8),
        1 if width < 1.1 else int(rng.integers(2, 5)),
        frame,
        _upholstery(rng, pal, 0.1) if head == "upholstered" else frame,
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
    body = _choice(rng, ["black", "black", "silver", "white", "grey"])
    bm = {
        "black": pal.plain("tv-black", (22, 22, 24)),
        "silver": pal.get("metal", 0),
        "white": pal.get("paint", 0),
        "grey": pal.get("paint", 2),
    }[body]
    sw = _u(rng, 0.55, max(0.6, max_w))
    aspect = 16 / 9 if rng.random() < 0.85 else 4 / 3

    def img(r: np.random.Generator) -> np.ndarray:
        return tx.screen(r, 256, int(256 / aspect))

    return TvParams(
        sw,
        aspect,
        _u(rng, 0.008, 0.04),
        _u(rng, 0.03, 0.07),
        "none" if wall else _choice(rng, ["pedestal", "feet"]),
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
    tank = "none" if mount == "wall" else _choice(rng, ["box", "slim"])
    cer = pal.get("ceramic", int(rng.integers(pal.n("ceramic"))))
    seat = (
        cer
        if rng.random() < 0.6
        else (_wood(rng, pal) if rng.random() < 0.5 else pal.get("paint", 1))
    )
    return ToiletParams(
        _u(rng, 0.17, 0.21),
        _u(rng, 0.5, 0.62),
        _u(rng, 0.38, 0.43),
        mount,
        tank,
        _u(rng, 0.34, 0.46),
        _u(rng, 0.3, 0.42),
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
    foliage = _choice(
        rng,
        ["bush", "fronds", "tree", "sword"],
        [0.3, 0.3, 0.2, 0.2] if not small else [0.45, 0.35, 0.0, 0.2],
    )
    if small:
        height, pot_r = _u(rng, 0.25, 0.45), _u(rng, 0.07, 0.11)
    else:
        height = _u(rng, 1.2, 1.8) if foliage == "tree" else _u(rng, 0.55, 1.2)
        pot_r = _u(rng, 0.13, 0.24)
    return PlantParams(
        _choice(rng, ["taper", "cylinder", "bowl", "cube"]),
        pot_r,
        pot_r * _u(rng, 1.0, 1.8) if not small else pot_r * 1.3,
        foliage,
        height,
        int(rng.integers(14, 30)),
        _u(rng, 0.7, 1.3),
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
        ww, dd, hh = w or _u(rng, 1.2, 1.8), d or _u(rng, 0.8, 1.0), _u(rng, 0.73, 0.77)
    elif kind == "coffee":
        ww, dd, hh = w or _u(rng, 0.8, 1.2), d or _u(rng, 0.45, 0.65), _u(rng, 0.36, 0.46)
    elif kind == "desk":
        ww, dd, hh = w or _u(rng, 1.0, 1.5), d or _u(rng, 0.55, 0.7), _u(rng, 0.72, 0.76)
    else:
        ww = w or _u(rng, 0.4, 0.55)
        dd, hh = d or ww, _u(rng, 0.5, 0.62)
    round_top = kind in ("side", "coffee", "dining") and rng.random() < 0.25
    if round_top:
        dd = ww = min(ww, 1.1) if kind == "dining" else ww
    legs = _choice(rng, ["four", "pedestal", "trestle", "panel"], [0.55, 0.2, 0.1, 0.15])
    if round_top and legs in ("trestle", "panel"):
        legs = "pedestal"
    top = (
        _wood(rng, pal)
        if rng.random() < 0.75
        else (pal.get("marble", int(rng.integers(2))) if rng.random() < 0.5 else _paint(rng, pal))
    )
    leg = (
        top if rng.random() < 0.5 else (_metal(rng, pal) if rng.random() < 0.6 else _wood(rng, pal))
    )
    return TableParams(kind, ww, dd, hh, _u(rng, 0.025, 0.05), round_top, legs, top, leg)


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
    ww = w or _u(rng, dims[0], dims[1])
    body = _wood(rng, pal) if rng.random() < 0.6 else _paint(rng, pal)
    front = (
        body
        if rng.random() < 0.6
        else (_paint(rng, pal) if rng.random() < 0.5 else _wood(rng, pal))
    )
    cols = max(1, int(round(ww / _u(rng, 0.4, 0.6))))
    rows = {
        "nightstand": int(rng.integers(1, 3)),
        "dresser": int(rng.integers(3, 5)),
        "wardrobe": 1,
    }.get(kind, int(rng.integers(1, 3)))
    top = body
    if kind in ("counter", "vanity") or rng.random() < 0.2:
        top = pal.get("marble", int(rng.integers(2))) if rng.random() < 0.7 else _wood(rng, pal)
    return CabinetParams(
        kind,
        ww,
        _u(rng, dims[2], dims[3]),
        _u(rng, dims[4], dims[5]),
        cols,
        rows,
        _choice(rng, ["bar", "knob", "none"], [0.5, 0.35, 0.15]),
        kind not in ("counter", "vanity", "wardrobe") and rng.random() < 0.5,
        body,
        front,
        top,
        _metal(rng, pal),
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
    h = _u(rng, 0.8, 1.1) if short else _u(rng, 1.4, 2.0)
    mat = _wood(rng, pal) if rng.random() < 0.7 else _paint(rng, pal)
    return ShelfParams(
        _u(rng, 0.6, 1.2),
        _u(rng, 0.26, 0.36),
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
    h = _u(rng, 1.4, 1.75) if kind == "floor" else _u(rng, 0.35, 0.6)
    sr1 = _u(rng, 0.1, 0.2) if kind == "floor" else _u(rng, 0.07, 0.13)
    shade = (
        pal.get("fabric", int(rng.integers(pal.n("fabric"))))
        if rng.random() < 0.5
        else pal.get("paint", int(rng.integers(2)))
    )
    body = (
        _metal(rng, pal)
        if rng.random() < 0.5
        else (pal.get("ceramic", 0) if kind == "table" else _wood(rng, pal))
    )
    return LampParams(
        kind,
        h,
        _u(rng, 0.1, 0.16) if kind == "floor" else _u(rng, 0.05, 0.08),
        sr1 * _u(rng, 0.6, 1.0),
        sr1,
        _u(rng, 0.18, 0.3) if kind == "floor" else _u(rng, 0.12, 0.2),
        "pole" if kind == "floor" else _choice(rng, ["urn", "cylinder", "pole"]),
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
