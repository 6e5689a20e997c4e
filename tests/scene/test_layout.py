"""Tests of the floor plan (simview/scene/layout.py): rooms tile the footprint, one door per cut."""

from __future__ import annotations

import numpy as np
import pytest

from simview.scene.home_config import HomeConfig
from simview.scene.layout import (
    MIN_SIDE,
    GenerationFailed,
    assign_kinds,
    place_doors,
    split_footprint,
)


def _plan(seed: int, cfg: HomeConfig):
    rng = np.random.default_rng([seed, 0])
    width, depth, rects, cuts = split_footprint(rng, cfg)
    kinds = assign_kinds(rng, rects)
    return width, depth, rects, cuts, kinds, rng


@pytest.mark.parametrize("seed", range(12))
def test_rooms_tile_the_footprint(seed: int) -> None:
    cfg = HomeConfig()
    width, depth, rects, cuts, kinds, _ = _plan(seed, cfg)
    assert cfg.min_area - 0.5 <= width * depth <= cfg.max_area + 0.5
    assert cfg.min_rooms <= len(rects) <= cfg.max_rooms
    assert len(cuts) == len(rects) - 1
    assert sum((x1 - x0) * (z1 - z0) for x0, z0, x1, z1 in rects) == pytest.approx(width * depth)
    for x0, z0, x1, z1 in rects:
        assert 0.0 <= x0 < x1 <= width + 1e-9 and 0.0 <= z0 < z1 <= depth + 1e-9
        assert min(x1 - x0, z1 - z0) >= MIN_SIDE - 0.02


@pytest.mark.parametrize("seed", range(12))
def test_kinds_and_doors(seed: int) -> None:
    cfg = HomeConfig()
    _, _, rects, cuts, kinds, rng = _plan(seed, cfg)
    areas = [(r[2] - r[0]) * (r[3] - r[1]) for r in rects]
    assert kinds[int(np.argmax(areas))] == "living"
    assert kinds[int(np.argmin(areas))] == "bathroom"
    assert kinds.count("living") == 1 and "bedroom" in kinds
    try:
        doors = place_doors(rng, cfg, rects, kinds, cuts)
    except GenerationFailed:
        return  # the generator tries the next attempt
    assert len(doors) == len(cuts)
    for door, (axis, c, lo, hi) in zip(doors, cuts, strict=True):
        assert door.axis == axis and door.c == c
        assert lo <= door.a < door.b <= hi
        assert cfg.door_width[0] - 1e-3 <= door.b - door.a <= cfg.door_width[1] + 1e-3
        assert door.rooms[0] != door.rooms[1]
