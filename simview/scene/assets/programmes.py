"""Room programmes for homes furnished from the Sweet Home 3D libraries, as data.

The same :class:`~simview.scene.programmes.Slot` rows and engine as the procedural homes, with
rows whose pieces come from :class:`~simview.scene.assets.pieces.Sh3dPieceFactory`: the TV goes
on a wall first and the seating group (sofa, coffee table, armchairs) against the wall facing
it; the kitchen has a counter, a refrigerator and a dining table with four to six chairs of one
model; a bedroom a bed with a pair of nightstands and a wardrobe; a bathroom a toilet and a
washbasin.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from simview.scene.assets.pieces import Sh3dPieceFactory
from simview.scene.pieces import PieceFactory
from simview.scene.placement import Piece
from simview.scene.programmes import Furnishing, Make, RoomShape, Slot, TopUp


def _sh3d(make: Callable[[Sh3dPieceFactory, RoomShape], list[Piece]]) -> Make:
    """A row's maker that needs the library factory."""

    def run(f: PieceFactory, r: RoomShape) -> list[Piece]:
        if not isinstance(f, Sh3dPieceFactory):
            raise TypeError("a Sweet Home 3D programme needs a Sh3dPieceFactory")
        return make(f, r)

    return run


def _dining_chairs(rng: np.random.Generator, room: RoomShape) -> int:
    return 4 if room.area < 12 else int(rng.integers(4, 7))


_PICTURE_HEIGHT = (1.3, 1.6)

#: What each kind of room holds, in the order the generator draws and places them.
SH3D_PROGRAMMES: dict[str, tuple[Slot, ...]] = {
    "living": (
        Slot(
            "tv",
            lambda f, r: f.tv_unit(min(1.8, r.long * 0.45)),
            "wall",
            required=True,
            prefer_side="long_wall",
            remember_side="tv",
        ),
        Slot(
            "couch",
            _sh3d(lambda f, r: f.seating(r.w, r.d)),
            "wall",
            required=True,
            prefer_side="opposite_tv",
        ),
        Slot("plant", lambda f, r: f.plant(), "corner", copies=(1, 3)),
        Slot("lamp", lambda f, r: f.lamp("floor"), "corner", chance=0.7),
        Slot("shelf", lambda f, r: f.shelf(), "wall", chance=0.6),
        Slot("table", lambda f, r: f.table("side"), "corner", chance=0.5),
        Slot("chair", lambda f, r: f.chair("armchair"), "corner", chance=0.4),
        Slot("picture", lambda f, r: f.picture(), "mount", copies=(1, 3), height=(1.2, 1.6)),
    ),
    "kitchen": (
        Slot(
            "counter",
            lambda f, r: f.counter(min(3.2, r.long - 1.0)),
            "wall",
            required=True,
            prefer_side="long_wall",
        ),
        Slot("fridge", lambda f, r: f.fridge(), "corner", required=True),
        Slot(
            "dining",
            lambda f, r: f.dining(r.drawn, max(0.9, min(1.9, r.long - 2.0))),
            "center",
            required=True,
            draw=_dining_chairs,
        ),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.4),
        Slot("tv", lambda f, r: f.tv(True, 1.1), "mount", chance=0.25, height=(1.2, 1.4)),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.5, height=_PICTURE_HEIGHT),
    ),
    "bedroom": (
        Slot(
            "bed",
            lambda f, r: f.bed(min(2.0, r.short - 1.3), 2 if f.rng.random() < 0.8 else 0),
            "wall",
            required=True,
        ),
        Slot("wardrobe", _sh3d(lambda f, r: f.wardrobe()), "wall", chance=0.8),
        Slot(
            "dresser",
            lambda f, r: f.dresser(),
            "wall",
            chance=0.5,
            otherwise=(
                Slot("tv", lambda f, r: f.tv(True, 1.1), "mount", chance=0.4, height=(1.0, 1.3)),
            ),
        ),
        Slot("chair", lambda f, r: f.chair("armchair"), "corner", chance=0.5),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.6),
        Slot("lamp", lambda f, r: f.lamp("floor"), "corner", chance=0.3),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.6, height=_PICTURE_HEIGHT),
    ),
    "bathroom": (
        Slot("toilet", lambda f, r: f.toilet(), "wall", required=True),
        Slot("vanity", lambda f, r: f.vanity(), "wall", required=True),
        Slot(
            "bathtub",
            lambda f, r: f.bathtub(min(1.8, r.long - 0.9)),
            "corner",
            chance=0.6,
            when=lambda r: r.long > 2.6,
        ),
        Slot("plant", lambda f, r: f.plant(small=True), "corner", chance=0.4),
        Slot("rug", lambda f, r: f.rug(0.8, 0.5), "center", chance=0.5),
    ),
    "study": (
        Slot("desk", lambda f, r: f.desk(), "wall", required=True),
        Slot("shelf", lambda f, r: f.shelf(), "wall", copies=(1, 3)),
        Slot("couch", lambda f, r: f.couch(small=True), "wall", chance=0.4),
        Slot("tv", lambda f, r: f.tv(True, 1.1), "mount", chance=0.3, height=(1.0, 1.3)),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.7),
        Slot("chair", lambda f, r: f.chair("armchair"), "corner", chance=0.4),
        Slot("lamp", lambda f, r: f.lamp("floor"), "corner", chance=0.4),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.5, height=_PICTURE_HEIGHT),
    ),
    "hall": (
        Slot("console", lambda f, r: f.console(), "wall", chance=0.7),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.7),
        Slot("shelf", lambda f, r: f.shelf(short=True), "wall", chance=0.3),
        Slot("chair", lambda f, r: f.chair("dining"), "wall", chance=0.3),
        Slot(
            "rug",
            lambda f, r: f.rug(min(2.2, r.long * 0.5), min(1.5, r.short * 0.5)),
            "center",
            chance=0.4,
        ),
        Slot("picture", lambda f, r: f.picture(), "mount", copies=(1, 3), height=_PICTURE_HEIGHT),
    ),
}

#: Goal category -> how to add one more to a home that falls short.
SH3D_TOP_UPS: dict[str, TopUp] = {
    "bed": TopUp(("bedroom", "study"), Slot("bed", lambda f, r: f.bed(1.2, 0), "wall")),
    "toilet": TopUp(("bathroom",), Slot("toilet", lambda f, r: f.toilet(), "wall")),
    "couch": TopUp(
        ("living", "study", "bedroom", "hall"),
        Slot("couch", lambda f, r: f.couch(small=r.kind != "living"), "wall"),
    ),
    "tv": TopUp(
        ("bedroom", "study", "kitchen", "living", "hall"),
        Slot("tv", lambda f, r: f.tv_unit(min(1.4, r.long * 0.4)), "wall"),
    ),
    "chair": TopUp(
        ("living", "study", "bedroom", "hall", "kitchen"),
        Slot(
            "chair",
            lambda f, r: f.chair("armchair" if r.kind in ("living", "study") else "dining"),
            "corner",
        ),
    ),
    "plant": TopUp(
        ("hall", "bedroom", "kitchen", "living", "study", "bathroom"),
        Slot("plant", lambda f, r: f.plant(), "corner"),
    ),
}

#: The library homes' furnishing.
SH3D = Furnishing(SH3D_PROGRAMMES, SH3D_TOP_UPS)
