"""Tests of the furniture builders (seating, goal_objects, distractors in simview/scene/furniture).

Every object is built in its own frame: on the floor (lowest vertex at y = 0), centred on its
footprint, at the size its parameters ask for; the same generator seed gives the same mesh.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pytest

from simview.scene import furniture as fu
from simview.scene.builder import MeshBuilder

SEEDS = range(8)


@pytest.fixture(scope="module")
def pal() -> fu.Palette:
    return fu.Palette(MeshBuilder("t"), np.random.default_rng(0), 0, 32)


def _bounds(parts: fu.Parts) -> tuple[np.ndarray, np.ndarray]:
    return parts.b.vertex_bounds()


def _on_floor_and_centred(parts: fu.Parts, tol: float = 1e-4, floating: bool = False) -> np.ndarray:
    lo, hi = _bounds(parts)
    if floating:  # hung on a wall: clear of the floor
        assert 0.0 < lo[1] < 0.6
    else:
        assert lo[1] == pytest.approx(0.0, abs=tol), "the object must stand on the floor"
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    return hi - lo


# name -> (sample(rng, pal), build) for every sampled builder
SAMPLED: dict[str, tuple[Callable, Callable]] = {
    "chair-dining": (lambda r, p: fu.sample_chair(r, p, "dining"), fu.build_chair),
    "chair-office": (lambda r, p: fu.sample_chair(r, p, "office"), fu.build_chair),
    "chair-armchair": (lambda r, p: fu.sample_chair(r, p, "armchair"), fu.build_chair),
    "couch": (lambda r, p: fu.sample_couch(r, p), fu.build_couch),
    "couch-small": (lambda r, p: fu.sample_couch(r, p, True), fu.build_couch),
    "bed": (lambda r, p: fu.sample_bed(r, p, 1.6), fu.build_bed),
    "tv-stand": (lambda r, p: fu.sample_tv(r, p, False), fu.build_tv),
    "tv-wall": (lambda r, p: fu.sample_tv(r, p, True), fu.build_tv),
    "toilet": (lambda r, p: fu.sample_toilet(r, p), fu.build_toilet),
    "plant": (lambda r, p: fu.sample_plant(r, p), fu.build_plant),
    "plant-small": (lambda r, p: fu.sample_plant(r, p, True), fu.build_plant),
    "table-dining": (lambda r, p: fu.sample_table(r, p, "dining"), fu.build_table),
    "cabinet-wardrobe": (lambda r, p: fu.sample_cabinet(r, p, "wardrobe"), fu.build_cabinet),
    "shelf": (lambda r, p: fu.sample_shelf(r, p), fu.build_shelf),
    "lamp-floor": (lambda r, p: fu.sample_lamp(r, p, "floor"), fu.build_lamp),
    "lamp-table": (lambda r, p: fu.sample_lamp(r, p, "table"), fu.build_lamp),
}


@pytest.mark.parametrize("name", sorted(SAMPLED))
def test_sampled_pieces_stand_on_the_floor_and_are_deterministic(name: str, pal) -> None:
    sample, build = SAMPLED[name]
    for seed in SEEDS:
        p = sample(np.random.default_rng(seed), pal)
        again = sample(np.random.default_rng(seed), pal)
        if isinstance(p, fu.TvParams):  # each TV gets a screen image of its own
            again = dataclasses.replace(again, screen_mat=p.screen_mat)
        assert again == p  # same seed, same parameters
        a, b = build(p, pal), build(p, pal)
        np.testing.assert_array_equal(a.b.build().vertices, b.b.build().vertices)
        wall_hung = isinstance(p, fu.ToiletParams) and p.mount == "wall"
        size = _on_floor_and_centred(a, floating=wall_hung)
        assert np.all(size > 0.02) and np.all(size < 3.0), (name, size)


def test_other_seeds_give_other_pieces(pal) -> None:
    looks = {fu.sample_chair(np.random.default_rng(s), pal, "dining") for s in SEEDS}
    assert len(looks) > 1


@pytest.mark.parametrize("kind", ["dining", "coffee", "desk", "side"])
def test_table_bounds_are_its_size(kind: str, pal) -> None:
    for seed in SEEDS:
        p = fu.sample_table(np.random.default_rng(seed), pal, kind)
        t = fu.build_table(p, pal)
        size = _on_floor_and_centred(t)
        np.testing.assert_allclose(size, [p.w, p.h, p.d], atol=1e-5)
        lo, hi = _bounds(t)
        np.testing.assert_allclose((lo + hi)[[0, 2]] / 2, [0.0, 0.0], atol=1e-5)


def test_sample_table_keeps_a_requested_width(pal) -> None:
    p = fu.sample_table(np.random.default_rng(0), pal, "dining", w=1.7)
    assert p.w == pytest.approx(1.7) or p.round_top


@pytest.mark.parametrize(
    "kind", ["sideboard", "nightstand", "dresser", "wardrobe", "vanity", "counter", "console"]
)
def test_cabinet_bounds_are_its_size(kind: str, pal) -> None:
    for seed in SEEDS:
        p = fu.sample_cabinet(np.random.default_rng(seed), pal, kind)
        size = _on_floor_and_centred(fu.build_cabinet(p, pal))
        # the top overhangs a little (a counter's worktop stands a little higher); handles
        # stand proud of the front
        assert p.h - 1e-5 <= size[1] <= p.h + 0.02
        assert p.w - 1e-5 <= size[0] <= p.w + 0.03
        assert p.d - 1e-5 <= size[2] <= p.d + 0.08


def test_shelf_lamp_and_bed_sizes(pal) -> None:
    for seed in SEEDS:
        s = fu.sample_shelf(np.random.default_rng(seed), pal)
        np.testing.assert_allclose(
            _on_floor_and_centred(fu.build_shelf(s, pal)), [s.w, s.h, s.d], atol=1e-5
        )
        lp = fu.sample_lamp(np.random.default_rng(seed), pal, "floor")
        assert _on_floor_and_centred(fu.build_lamp(lp, pal))[1] == pytest.approx(lp.height)
        b = fu.sample_bed(np.random.default_rng(seed), pal, 1.6)
        assert b.width <= 1.6 + 0.04 + 1e-9  # a standard width plus up to 4 cm
        size = _on_floor_and_centred(fu.build_bed(b, pal))
        assert b.width - 1e-5 <= size[0] <= b.width + 0.12  # the headboard overhangs
        assert b.length - 1e-5 <= size[2] <= b.length + 0.15  # head- and footboard


def test_tv_respects_its_maximum_width(pal) -> None:
    for seed in SEEDS:
        for wall in (False, True):
            p = fu.sample_tv(np.random.default_rng(seed), pal, wall, max_w=0.9)
            assert p.screen_w <= 0.9 + 1e-9
            size = _on_floor_and_centred(fu.build_tv(p, pal))
            assert size[0] <= 0.9 + 2 * p.bezel + 1e-5


def test_fixed_size_builders_match_their_arguments(pal) -> None:
    rug = fu.build_rug(2.0, 1.4, pal.get("carpet", 0), pal)
    size = _on_floor_and_centred(rug)
    np.testing.assert_allclose(size[[0, 2]], [2.0, 1.4], atol=1e-5)
    assert size[1] < 0.03  # flat
    fridge = fu.build_fridge(0.7, 0.66, 1.8, pal.get("metal", 0), pal.get("metal", 3), pal)
    size = _on_floor_and_centred(fridge)
    np.testing.assert_allclose(size[:2], [0.7, 1.8], atol=1e-5)
    assert 0.66 - 1e-5 <= size[2] <= 0.66 + 0.08  # the handle
    tub = fu.build_bathtub(1.7, 0.75, 0.55, pal.get("ceramic", 0), pal)
    size = _on_floor_and_centred(tub)
    np.testing.assert_allclose(size[[0, 2]], [1.7, 0.75], atol=1e-5)
    assert size[1] >= 0.55 - 1e-5  # the rim; the tap may stand above it
    sink = fu.build_sink(0.6, 0.5, pal.get("metal", 3), pal.get("metal", 0), pal, vessel=False)
    size = _on_floor_and_centred(sink)
    assert size[0] <= 0.6 + 1e-5 and size[2] <= 0.5 + 1e-5


def test_picture_hangs_from_its_back(pal) -> None:
    pic = fu.build_picture(0.8, 0.6, pal.get("wood", 0), pal.get("paint", 0), pal)
    lo, hi = _bounds(pic)
    np.testing.assert_allclose((hi - lo)[:2], [0.8, 0.6], atol=1e-5)
    assert lo[1] == pytest.approx(0.0, abs=1e-5)
    assert lo[2] == pytest.approx(0.0, abs=1e-5)  # back flat on the wall (z = 0), front +z
    assert 0.0 < hi[2] < 0.1
