"""Room programmes: what each kind of room holds, as a table read by a small engine.

A programme is a list of :class:`Slot` rows: a piece (a factory call given the room's shape),
where it goes (``wall``, ``corner``, ``center`` or ``mount``), whether the room needs it, its
chance, how many copies, its mount height and which wall it prefers. :func:`plan_room` walks a
room's rows in order and draws, from the home's generator, exactly the numbers the rows ask for
(in row order), giving the room's required and optional :class:`PlannedItem` lists.
:data:`TOP_UPS` says where to add one more of a goal category when a home falls short.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from simview.scene.pieces import PieceFactory
from simview.scene.placement import Piece

#: Placement modes, as :meth:`~simview.scene.placement.Furnisher.place` takes them.
MODES = ("wall", "corner", "center", "mount")


@dataclass(frozen=True)
class RoomShape:
    """What a slot's piece may depend on: the room's kind and interior size.

    Attributes:
        kind: room kind (``living``, ``kitchen``, ``bedroom``, ``bathroom``, ``study``, ``hall``).
        w: interior width along x in metres.
        d: interior depth along z in metres.
        drawn: the number the slot's ``draw`` gave (e.g. dining chairs); 0 for other slots.
    """

    kind: str
    w: float
    d: float
    drawn: int = 0

    @property
    def short(self) -> float:
        """The shorter interior side in metres."""
        return min(self.w, self.d)

    @property
    def long(self) -> float:
        """The longer interior side in metres."""
        return max(self.w, self.d)

    @property
    def area(self) -> float:
        """Interior floor area in m²."""
        return self.w * self.d


#: Builds a slot's group of pieces (called when the piece is placed, so it may draw numbers).
Make = Callable[[PieceFactory, RoomShape], list[Piece]]


@dataclass(frozen=True)
class Placement:
    """How to place one planned item.

    Attributes:
        mode: ``wall`` (back against a wall), ``corner`` (against a wall near its end),
            ``center`` (anywhere) or ``mount`` (on a wall at ``height``, off the floor).
        height: mount height in metres (mode ``mount``).
        prefer_side: ``"tv"`` (the wall the TV went on), ``"opposite_tv"`` (the wall facing
            it) or ``"long_wall"`` (one of the two longer walls); None for any wall.
        remember_side: a name to remember the wall the item went on by (``"tv"``), or None.
        free_yaw: any rotation (mode ``center``), not only multiples of 90°.
    """

    mode: str
    height: float = 0.0
    prefer_side: str | None = None
    remember_side: str | None = None
    free_yaw: bool = False


@dataclass(frozen=True)
class PlannedItem:
    """One item of a room's programme, its numbers drawn.

    Attributes:
        tag: what the top-up counts it as (a category, or a set such as ``dining``).
        make: builds its pieces (a fresh sample on every call).
        placement: where it goes.
    """

    tag: str
    make: Callable[[], list[Piece]]
    placement: Placement


@dataclass(frozen=True)
class Slot:
    """One row of a room programme.

    The engine checks ``when``, then draws the ``chance``, then ``draw``, then the number of
    ``copies``, then each copy's mount ``height``; only the draws a row has are made.

    Attributes:
        tag: what the top-up counts the item as.
        make: builds the pieces.
        mode: placement mode (see :class:`Placement`).
        required: the room needs it (placed first, with more tries; a bed or toilet that does
            not fit fails the attempt).
        chance: probability that the room has it (None: always).
        when: a condition on the room's shape, checked before the chance is drawn.
        otherwise: rows written instead when the chance fails.
        copies: ``(low, high)``: ``rng.integers(low, high)`` copies (None: one).
        height: ``(low, high)`` mount height in metres, drawn per copy.
        draw: a number drawn when the programme is written, passed as ``RoomShape.drawn``.
        prefer_side: see :class:`Placement`.
        remember_side: see :class:`Placement`.
        free_yaw: see :class:`Placement`.
    """

    tag: str
    make: Make
    mode: str
    required: bool = False
    chance: float | None = None
    when: Callable[[RoomShape], bool] | None = None
    otherwise: tuple[Slot, ...] = ()
    copies: tuple[int, int] | None = None
    height: tuple[float, float] | None = None
    draw: Callable[[np.random.Generator, RoomShape], int] | None = None
    prefer_side: str | None = None
    remember_side: str | None = None
    free_yaw: bool = False

    def __post_init__(self) -> None:
        """Reject a mode the placement does not know."""
        if self.mode not in MODES:
            raise ValueError(f"slot {self.tag!r}: mode {self.mode!r} is not one of {MODES}")


def _dining_chairs(rng: np.random.Generator, room: RoomShape) -> int:
    return 2 if room.area < 10 else int(rng.integers(2, 5))


_PICTURE_HEIGHT = (1.3, 1.6)

#: What each kind of room holds, in the order the generator draws and places them.
PROGRAMMES: dict[str, tuple[Slot, ...]] = {
    "living": (
        Slot(
            "rug",
            lambda f, r: f.rug(min(2.6, r.w * 0.5), min(1.9, r.d * 0.5)),
            "center",
            chance=0.75,
        ),
        Slot(
            "tv",
            lambda f, r: f.tv_unit(min(1.8, r.long * 0.45)),
            "wall",
            required=True,
            chance=0.6,
            remember_side="tv",
            otherwise=(
                Slot(
                    "tv",
                    lambda f, r: f.tv(True),
                    "mount",
                    required=True,
                    height=(0.8, 1.1),
                    remember_side="tv",
                ),
                Slot(
                    "cab",
                    lambda f, r: f.simple("cabinet", f.cabinet("sideboard")[0]),
                    "wall",
                    chance=0.6,
                    prefer_side="tv",
                ),
            ),
        ),
        Slot("couch", lambda f, r: f.couch(), "wall", required=True, prefer_side="opposite_tv"),
        Slot("couch", lambda f, r: f.couch(small=True), "wall", chance=0.55),
        Slot("table", lambda f, r: f.table("coffee"), "center"),
        Slot("chair", lambda f, r: f.chair("armchair"), "center", copies=(0, 3), free_yaw=True),
        Slot("plant", lambda f, r: f.plant(), "corner", copies=(1, 3)),
        Slot("lamp", lambda f, r: f.lamp("floor"), "corner", chance=0.6),
        Slot("shelf", lambda f, r: f.shelf(), "wall", chance=0.5),
        Slot("table", lambda f, r: f.table("side"), "corner", chance=0.5),
        Slot("picture", lambda f, r: f.picture(), "mount", copies=(1, 3), height=(1.2, 1.6)),
    ),
    "kitchen": (
        Slot(
            "counter",
            lambda f, r: f.counter(min(2.8, r.long - 1.0)),
            "wall",
            required=True,
            prefer_side="long_wall",
        ),
        Slot("fridge", lambda f, r: f.fridge(), "corner"),
        Slot(
            "dining",
            lambda f, r: f.dining(r.drawn, max(0.9, min(1.8, r.long - 2.2))),
            "center",
            required=True,
            draw=_dining_chairs,
        ),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.3),
        Slot("tv", lambda f, r: f.tv(True, 0.8), "mount", chance=0.25, height=(1.2, 1.4)),
        Slot("shelf", lambda f, r: f.shelf(short=True), "wall", chance=0.2),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.5, height=_PICTURE_HEIGHT),
    ),
    "bedroom": (
        Slot(
            "bed",
            lambda f, r: f.bed(min(1.8, r.short - 1.4), int(f.rng.integers(0, 3))),
            "wall",
            required=True,
        ),
        Slot(
            "wardrobe",
            lambda f, r: f.simple("cabinet", f.cabinet("wardrobe")[0]),
            "wall",
            chance=0.7,
        ),
        Slot(
            "dresser",
            lambda f, r: f.dresser(),
            "wall",
            chance=0.5,
            otherwise=(
                Slot("tv", lambda f, r: f.tv(True, 1.1), "mount", chance=0.4, height=(1.0, 1.3)),
            ),
        ),
        Slot(
            "chair",
            lambda f, r: f.chair("armchair" if f.rng.random() < 0.5 else "dining"),
            "corner",
            chance=0.5,
        ),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.6),
        Slot(
            "rug",
            lambda f, r: f.rug(min(2.0, r.w * 0.45), min(1.4, r.d * 0.45)),
            "center",
            chance=0.4,
        ),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.6, height=_PICTURE_HEIGHT),
        Slot(
            "couch",
            lambda f, r: f.couch(small=True),
            "wall",
            chance=0.25,
            when=lambda r: r.area > 14,
        ),
    ),
    "bathroom": (
        Slot("toilet", lambda f, r: f.toilet(), "wall", required=True),
        Slot("vanity", lambda f, r: f.vanity(), "wall"),
        Slot(
            "bathtub",
            lambda f, r: f.bathtub(min(1.75, r.long - 0.9)),
            "corner",
            chance=0.6,
            when=lambda r: r.long > 2.6,
        ),
        Slot("plant", lambda f, r: f.plant(small=f.rng.random() < 0.5), "corner", chance=0.4),
        Slot("shelf", lambda f, r: f.shelf(short=True), "wall", chance=0.3),
        Slot("rug", lambda f, r: f.rug(0.8, 0.5), "center", chance=0.5),
    ),
    "study": (
        Slot("desk", lambda f, r: f.desk(), "wall", required=True),
        Slot("shelf", lambda f, r: f.shelf(), "wall", copies=(1, 3)),
        Slot("couch", lambda f, r: f.couch(small=True), "wall", chance=0.4),
        Slot("tv", lambda f, r: f.tv(True, 1.1), "mount", chance=0.4, height=(1.0, 1.3)),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.7),
        Slot("chair", lambda f, r: f.chair("armchair"), "corner", chance=0.4),
        Slot("lamp", lambda f, r: f.lamp("floor"), "corner", chance=0.4),
        Slot(
            "rug",
            lambda f, r: f.rug(min(1.8, r.w * 0.45), min(1.3, r.d * 0.45)),
            "center",
            chance=0.4,
        ),
        Slot("picture", lambda f, r: f.picture(), "mount", chance=0.5, height=_PICTURE_HEIGHT),
    ),
    "hall": (
        Slot("console", lambda f, r: f.console(), "wall", chance=0.7),
        Slot("plant", lambda f, r: f.plant(), "corner", chance=0.6),
        Slot("shelf", lambda f, r: f.shelf(short=True), "wall", chance=0.3),
        Slot("chair", lambda f, r: f.chair("dining"), "wall", chance=0.3),
        Slot(
            "rug",
            lambda f, r: f.rug(min(2.2, r.long * 0.5), min(0.8, r.short * 0.4)),
            "center",
            chance=0.5,
        ),
        Slot("picture", lambda f, r: f.picture(), "mount", copies=(1, 3), height=_PICTURE_HEIGHT),
    ),
}


@dataclass(frozen=True)
class TopUp:
    """Where and how to add one more of a goal category when a home falls short.

    Attributes:
        room_kinds: room kinds to add it to, in order of preference.
        slot: the item to add (placed as required).
    """

    room_kinds: tuple[str, ...]
    slot: Slot


#: Goal category -> how to top it up; categories are topped up in this order.
TOP_UPS: dict[str, TopUp] = {
    "bed": TopUp(("bedroom", "study"), Slot("bed", lambda f, r: f.bed(1.4, 0), "wall")),
    "toilet": TopUp(("bathroom",), Slot("toilet", lambda f, r: f.toilet(), "wall")),
    "couch": TopUp(
        ("living", "study", "bedroom", "hall"),
        Slot("couch", lambda f, r: f.couch(small=r.kind != "living"), "wall"),
    ),
    "tv": TopUp(
        ("bedroom", "study", "kitchen", "living", "hall"),
        Slot("tv", lambda f, r: f.tv(True, 1.0), "mount", height=(1.0, 1.3)),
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


def plan_slot(
    slot: Slot, rng: np.random.Generator, factory: PieceFactory, room: RoomShape
) -> tuple[list[PlannedItem], list[PlannedItem]]:
    """The (required, optional) items one row gives, drawing its numbers in the documented order."""
    required: list[PlannedItem] = []
    optional: list[PlannedItem] = []
    if slot.when is not None and not slot.when(room):
        return required, optional
    if slot.chance is not None and not rng.random() < slot.chance:
        for other in slot.otherwise:
            req, opt = plan_slot(other, rng, factory, room)
            required += req
            optional += opt
        return required, optional
    if slot.draw is not None:
        room = dataclasses.replace(room, drawn=slot.draw(rng, room))
    copies = 1 if slot.copies is None else int(rng.integers(*slot.copies))
    for _ in range(copies):
        height = 0.0 if slot.height is None else float(rng.uniform(*slot.height))
        item = PlannedItem(
            slot.tag,
            _bind(slot.make, factory, room),
            Placement(slot.mode, height, slot.prefer_side, slot.remember_side, slot.free_yaw),
        )
        (required if slot.required else optional).append(item)
    return required, optional


def _bind(make: Make, factory: PieceFactory, room: RoomShape) -> Callable[[], list[Piece]]:
    return lambda: make(factory, room)


def plan_room(
    rng: np.random.Generator,
    factory: PieceFactory,
    room: RoomShape,
    programmes: Mapping[str, tuple[Slot, ...]] = PROGRAMMES,
) -> tuple[list[PlannedItem], list[PlannedItem]]:
    """The (required, optional) items of a room's programme (from ``programmes``), in order."""
    required: list[PlannedItem] = []
    optional: list[PlannedItem] = []
    for slot in programmes[room.kind]:
        req, opt = plan_slot(slot, rng, factory, room)
        required += req
        optional += opt
    return required, optional


def top_up_item(
    category: str,
    rng: np.random.Generator,
    factory: PieceFactory,
    room: RoomShape,
    top_ups: Mapping[str, TopUp] = TOP_UPS,
) -> PlannedItem:
    """One more item of a goal category for a room (its numbers drawn now)."""
    req, opt = plan_slot(top_ups[category].slot, rng, factory, room)
    return (req + opt)[0]


@dataclass(frozen=True)
class Furnishing:
    """A style of furnishing: the room programmes and the top-ups of a generator.

    Attributes:
        programmes: room kind -> its rows.
        top_ups: goal category -> where and how to add one more.
    """

    programmes: Mapping[str, tuple[Slot, ...]]
    top_ups: Mapping[str, TopUp]


#: The procedural homes' furnishing.
PROCEDURAL = Furnishing(PROGRAMMES, TOP_UPS)
