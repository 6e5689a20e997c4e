"""The materials of one home: wood, fabric, paint, metal, ... families with procedural textures.

:class:`Palette` draws each family's colour recipes from the home's generator and makes each
texture lazily from its own generator keyed by (home seed, material key), so a material does not
depend on the order in which the builders ask for it.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from simview.scene import textures as tx
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material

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
