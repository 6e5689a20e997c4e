"""Tests of the room programmes table and its engine (simview/scene/programmes.py)."""

from __future__ import annotations

import numpy as np
import pytest

from simview.scene.programmes import (
    MODES,
    PROGRAMMES,
    TOP_UPS,
    RoomShape,
    Slot,
    plan_room,
    plan_slot,
    top_up_item,
)
from simview.scene.types import GOAL_CATEGORIES

KINDS = ("living", "kitchen", "bedroom", "bathroom", "study", "hall")


class _Recorder:
    """A stand-in factory: records which call a slot's make asked for."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)
        self.calls: list[str] = []

    def __getattr__(self, name: str):
        def call(*args, **kwargs):
            self.calls.append(name)
            return [name]

        return call


def _walk(slots: tuple[Slot, ...]):
    for s in slots:
        yield s
        yield from _walk(s.otherwise)


def test_every_room_kind_has_a_programme_with_valid_rows() -> None:
    assert set(PROGRAMMES) == set(KINDS)
    for kind, slots in PROGRAMMES.items():
        for s in _walk(slots):
            assert s.mode in MODES, (kind, s.tag)
            assert s.chance is None or 0.0 < s.chance < 1.0
            assert s.copies is None or 0 <= s.copies[0] < s.copies[1]
            assert (s.height is not None) == (s.mode == "mount"), (kind, s.tag)
            assert s.prefer_side in (None, "tv", "opposite_tv", "long_wall")


def test_the_required_goal_pieces_of_each_kind() -> None:
    def required(kind: str) -> set[str]:
        return {s.tag for s in _walk(PROGRAMMES[kind]) if s.required}

    assert {"bed"} <= required("bedroom")
    assert {"toilet"} <= required("bathroom")
    assert {"tv", "couch"} <= required("living")
    assert {"counter", "dining"} <= required("kitchen")


def test_top_ups_cover_every_goal_category() -> None:
    assert set(TOP_UPS) == set(GOAL_CATEGORIES)
    for cat, top in TOP_UPS.items():
        assert top.slot.tag == cat
        assert set(top.room_kinds) <= set(KINDS)
        assert top.slot.chance is None and top.slot.copies is None


def test_a_bad_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="mode"):
        Slot("x", lambda f, r: [], "ceiling")


ROOM = RoomShape("living", 4.0, 3.0)


def _plan(slot: Slot, seed: int = 0):
    return plan_slot(slot, np.random.default_rng(seed), _Recorder(), ROOM)


def test_chance_draws_once_and_writes_otherwise_when_it_fails() -> None:
    other = Slot("b", lambda f, r: f.other(), "wall")
    slot = Slot("a", lambda f, r: f.first(), "wall", chance=0.5, otherwise=(other,))
    for seed in range(20):
        u = np.random.default_rng(seed).random()
        req, opt = _plan(slot, seed)
        assert req == [] and [i.tag for i in opt] == (["a"] if u < 0.5 else ["b"])


def test_when_is_checked_before_any_draw() -> None:
    rng = np.random.default_rng(1)
    slot = Slot("a", lambda f, r: [], "wall", chance=0.5, when=lambda r: r.area > 100)
    assert plan_slot(slot, rng, _Recorder(), ROOM) == ([], [])
    assert rng.random() == np.random.default_rng(1).random()  # nothing was drawn


def test_copies_heights_and_draws_follow_the_documented_order() -> None:
    slot = Slot(
        "p",
        lambda f, r: [r.drawn],
        "mount",
        copies=(1, 4),
        height=(1.0, 2.0),
        draw=lambda rng, r: int(rng.integers(10, 20)),
    )
    ref = np.random.default_rng(3)
    drawn = int(ref.integers(10, 20))
    n = int(ref.integers(1, 4))
    heights = [float(ref.uniform(1.0, 2.0)) for _ in range(n)]
    req, opt = _plan(slot, 3)
    assert req == [] and len(opt) == n
    assert [i.placement.height for i in opt] == heights
    assert all(i.make() == [drawn] for i in opt)


def test_make_is_called_only_when_placing() -> None:
    factory = _Recorder()
    req, opt = plan_room(np.random.default_rng(0), factory, RoomShape("bathroom", 2.0, 2.4))
    assert factory.calls == []
    assert [i.tag for i in req] == ["toilet"]
    assert "vanity" in [i.tag for i in opt]
    assert "bathtub" not in [i.tag for i in opt]  # the room's long side is under 2.6 m
    req[0].make()
    assert factory.calls == ["toilet"]


@pytest.mark.parametrize("kind", KINDS)
def test_same_seed_same_plan(kind: str) -> None:
    room = RoomShape(kind, 4.2, 3.4)

    def plan(seed: int):
        req, opt = plan_room(np.random.default_rng(seed), _Recorder(), room)
        return [(i.tag, i.placement) for i in req], [(i.tag, i.placement) for i in opt]

    assert plan(5) == plan(5)


def test_top_up_item_depends_on_the_room_kind() -> None:
    factory = _Recorder()
    rng = np.random.default_rng(0)
    item = top_up_item("tv", rng, factory, RoomShape("bedroom", 3.0, 3.0))
    assert item.placement.mode == "mount" and 1.0 <= item.placement.height <= 1.3
    assert top_up_item("couch", rng, factory, RoomShape("living", 5, 4)).tag == "couch"
