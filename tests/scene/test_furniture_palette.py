"""Tests of the furniture palette (simview/scene/furniture/palette.py)."""

from __future__ import annotations

import numpy as np
import pytest

from simview.scene.builder import MeshBuilder
from simview.scene.furniture import Palette


def _palette(seed: int = 3, tex: int = 32) -> tuple[Palette, MeshBuilder]:
    b = MeshBuilder("t")
    return Palette(b, np.random.default_rng(seed), seed, tex), b


def test_every_family_has_its_size_and_colours_in_range() -> None:
    pal, _ = _palette()
    assert set(pal.specs) == set(Palette.FAMILY_SIZES)
    for family, size in Palette.FAMILY_SIZES.items():
        assert pal.n(family) == size, family
        for spec in pal.specs[family]:
            assert spec.uv_scale > 0
            for col in spec.colors:
                assert len(col) == 3
                assert all(0.0 <= c <= 255.0 for c in col), (family, col)


@pytest.mark.parametrize("family", sorted(Palette.FAMILY_SIZES))
def test_materials_are_uint8_textures_registered_once(family: str) -> None:
    pal, b = _palette()
    m = pal.get(family, 0)
    assert pal.get(family, 0) == m  # cached
    assert pal.get(family, pal.n(family)) == m  # the index wraps around the family
    mat = b.materials[m]
    assert mat.texture is not None and mat.texture.dtype == np.uint8
    assert mat.texture.ndim == 3 and mat.texture.shape[2] == 3
    assert mat.color.dtype == np.uint8 and mat.color.shape == (3,)
    assert pal.scale(m) == pal.specs[family][0].uv_scale


def test_textures_do_not_depend_on_the_order_of_use() -> None:
    a, ba = _palette(seed=5)
    b, bb = _palette(seed=5)
    keys = [("wood", 1), ("fabric", 4), ("tile", 0), ("leaf", 2)]
    ia = {k: a.get(*k) for k in keys}
    ib = {k: b.get(*k) for k in reversed(keys)}
    for k in keys:
        np.testing.assert_array_equal(ba.materials[ia[k]].texture, bb.materials[ib[k]].texture)


def test_same_seed_same_palette_other_seed_other_colours() -> None:
    a, _ = _palette(seed=1)
    b, _ = _palette(seed=1)
    c, _ = _palette(seed=2)
    assert a.specs == b.specs
    assert a.specs != c.specs


def test_unique_and_plain_materials() -> None:
    pal, b = _palette()
    u1 = pal.unique("painting", lambda r: r.integers(0, 256, (8, 8, 3)).astype(np.uint8))
    u2 = pal.unique("painting", lambda r: r.integers(0, 256, (8, 8, 3)).astype(np.uint8))
    assert u1 != u2
    assert not np.array_equal(b.materials[u1].texture, b.materials[u2].texture)
    p = pal.plain("glow", (10, 20, 30))
    assert pal.plain("glow", (10, 20, 30)) == p
    assert b.materials[p].texture is None
    np.testing.assert_array_equal(b.materials[p].color, [10, 20, 30])
