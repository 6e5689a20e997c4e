"""Procedural homes: SimView's embedded default world.

``generate_home(seed)`` builds a single-floor home of 3-6 rooms (walls with door openings,
floors, ceilings) furnished with the six InstanceImageNav goal categories (``bed``, ``chair``,
``couch``, ``tv``, ``toilet``, ``plant``) and distractors (table, cabinet, lamp, shelf, rug,
refrigerator, sink, bathtub, picture). Furniture is built from parametrised parts
(:mod:`simview.scene.furniture`) with procedural textures (:mod:`simview.scene.textures`).

The steps, one module each: the floor plan (:mod:`.layout`), the walls, doors, floors and
ceilings (:mod:`.structure`), what each room holds (:mod:`.programmes`, a table), the groups of
pieces (:mod:`.pieces`) and where they fit (:mod:`.placement`).

With ``HomeConfig(storeys=2)`` a second storey of the same footprint, planned and furnished
like a home of its own, stands on a floor slab over the first (:func:`stack_storeys`; no stairs:
the robot explores each floor on its own). Its floor is at y = ``wall_height`` + :data:`SLAB`.

Coordinates: right-handed, metres, y up, floor at y = 0. The home occupies x, z >= 0.
Only ``numpy.random.default_rng`` drives the randomness: the same seed gives identical arrays.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any, cast

import numpy as np

from simview.errors import SimViewError
from simview.scene import furniture as fu
from simview.scene.assets.library import FurnitureLibrary, open_library
from simview.scene.assets.pieces import Sh3dPieceFactory, used_credits
from simview.scene.assets.programmes import SH3D
from simview.scene.builder import MeshBuilder, instance_color
from simview.scene.home_config import HomeConfig
from simview.scene.layout import (
    Door,
    GenerationFailed,
    Room,
    assign_kinds,
    place_doors,
    split_footprint,
)
from simview.scene.pieces import PieceFactory
from simview.scene.placement import Furnisher
from simview.scene.programmes import (
    PROCEDURAL,
    Furnishing,
    PlannedItem,
    RoomShape,
    plan_room,
    top_up_item,
)
from simview.scene.structure import build_structure
from simview.scene.types import Instance, Scene

__all__ = ["SLAB", "Door", "HomeConfig", "Room", "generate_home", "stack_storeys"]

log = logging.getLogger(__name__)

#: Goal categories topped up when the programmes plan too few, in this order.
_TOP_UP_ORDER = ("bed", "toilet", "couch", "tv", "chair", "plant")

#: Thickness in metres of the floor slab between storeys (the ceiling below + the floor above).
SLAB = 0.1


def generate_home(
    seed: int, cfg: HomeConfig | None = None, *, library: FurnitureLibrary | None = None
) -> Scene:
    """Generate a furnished home of one storey (or two, ``cfg.storeys``).

    Args:
        seed: the home's seed; the same seed (and config) gives identical arrays.
        cfg: parameters (defaults: 3-6 rooms, 60-130 m², at least 1 bed, 1 toilet and
            3 each of chair, couch, tv, plant; procedural furniture).
        library: the furniture libraries for ``cfg.furniture == "sh3d"`` (default: those under
            the assets root, :func:`~simview.scene.assets.library.open_library`).

    Returns:
        :class:`Scene` named ``home-{seed:04d}``: metres, y up, floor at y = 0; one instance per
        wall piece, door frame, room floor and room ceiling (region = room index) and per
        furniture object. ``meta`` holds ``seed``, ``rooms`` (kind and rectangle per room),
        ``doors`` and ``floor_area`` (m²). A two-storey home also has ``storeys`` (2) and
        ``floors`` (``storey``, ``floor_y`` per storey); its rooms and doors name their
        ``storey`` and the upper rooms' indices (and regions) follow the lower ones. A home
        with library furniture also has ``furniture`` (``"sh3d"``) and ``attribution`` (model,
        id, creator, library, license per model used).

    Raises:
        SimViewError: when the seed is negative, no layout satisfies the config, or
            ``cfg.furniture`` is ``"sh3d"`` and no library is there (says how to fetch it).
    """
    if int(seed) < 0:
        raise SimViewError(f"seed must be >= 0, got {seed}")
    cfg = cfg or HomeConfig()
    if cfg.furniture == "sh3d" and library is None:
        library = open_library()
    lib = library if cfg.furniture == "sh3d" else None
    lower, footprint = _storey(int(seed), cfg, 0, None, lib)
    if cfg.storeys == 1:
        return lower
    upper, _ = _storey(int(seed), cfg, 1, footprint, lib)
    return stack_storeys(lower, upper, cfg.wall_height + SLAB)


def _storey(
    seed: int,
    cfg: HomeConfig,
    storey: int,
    footprint: tuple[float, float] | None,
    library: FurnitureLibrary | None,
) -> tuple[Scene, tuple[float, float]]:
    """The first attempt at one storey that succeeds, and its footprint (width, depth)."""
    mins = dict(cfg.min_goal_counts)
    for attempt in range(cfg.max_attempts):
        key = [seed, attempt] if storey == 0 else [seed, attempt, storey]
        rng = np.random.default_rng(key)
        try:
            scene, size = _attempt(rng, seed, cfg, mins, footprint, library)
        except GenerationFailed as e:
            log.debug("home %d storey %d attempt %d failed: %s", seed, storey, attempt, e)
            continue
        log.info(
            "home %d: storey %d attempt %d, %d triangles, %d instances",
            seed,
            storey,
            attempt,
            len(scene.faces),
            len(scene.instances),
        )
        return scene, size
    raise SimViewError(
        f"no home layout for seed {seed} satisfied the config after {cfg.max_attempts} "
        "attempts; relax HomeConfig (fewer goal objects or a larger area)"
    )


def _interior(rm: Room, width: float, depth: float) -> tuple[float, float, float, float]:
    """A room's floor inside its walls (exterior walls 0.2 m thick, interior ones 0.1 m)."""

    def half(v: float, edge: float) -> float:
        return 0.1 if abs(v - edge) < 1e-6 else 0.05

    return (
        rm.x0 + half(rm.x0, 0.0),
        rm.z0 + half(rm.z0, 0.0),
        rm.x1 - half(rm.x1, width),
        rm.z1 - half(rm.z1, depth),
    )


def _shape(rm: Room, interior: tuple[float, float, float, float]) -> RoomShape:
    ix0, iz0, ix1, iz1 = interior
    return RoomShape(rm.kind, ix1 - ix0, iz1 - iz0)


def _attempt(
    rng: np.random.Generator,
    seed: int,
    cfg: HomeConfig,
    mins: dict[str, int],
    footprint: tuple[float, float] | None,
    library: FurnitureLibrary | None,
) -> tuple[Scene, tuple[float, float]]:
    width, depth, rects, cuts = split_footprint(rng, cfg, footprint)
    kinds = assign_kinds(rng, rects)
    doors = place_doors(rng, cfg, rects, kinds, cuts)
    rooms = [Room(i, kinds[i], *rects[i]) for i in range(len(rects))]
    interiors = [_interior(rm, width, depth) for rm in rooms]
    shapes = [_shape(rm, interiors[rm.index]) for rm in rooms]
    b = MeshBuilder(f"home-{seed:04d}")
    pal = fu.Palette(b, rng, seed, cfg.texture_size)
    home = Furnisher(rng, cfg, b, pal, rooms, interiors, width, depth)
    build_structure(home, rooms, doors, cuts, width, depth)
    if not home.connected():
        raise GenerationFailed("rooms are not connected")
    factory = PieceFactory(home) if library is None else Sh3dPieceFactory(home, library)
    style = PROCEDURAL if library is None else SH3D
    plans = [plan_room(rng, factory, shapes[rm.index], style.programmes) for rm in rooms]
    by_kind: dict[str, list[int]] = {}
    for rm in rooms:
        by_kind.setdefault(rm.kind, []).append(rm.index)
    _top_up_plans(rng, factory, plans, shapes, by_kind, mins, style)
    for rm in rooms:
        _furnish_room(rng, home, rm, interiors[rm.index], *plans[rm.index])
    for cat, n in mins.items():
        if home.counts.get(cat, 0) < n:
            # one more chance: add to any eligible room
            top_up = style.top_ups.get(cat)
            kinds_for = top_up.room_kinds if top_up is not None else ()
            for i in [i for kind in kinds_for for i in by_kind.get(kind, [])] * 2:
                if home.counts.get(cat, 0) >= n:
                    break
                item = top_up_item(cat, rng, factory, shapes[i], style.top_ups)
                home.place(
                    item.make(), i, item.placement.mode, height=item.placement.height, tries=60
                )
            if home.counts.get(cat, 0) < n:
                raise GenerationFailed(f"only {home.counts.get(cat, 0)} {cat} placed, need {n}")
    scene = b.build()
    scene.meta.update(
        {
            "seed": seed,
            "generator": "simview.scene.generate/1",
            "floor_area": float(sum(rm.area for rm in rooms)),
            "rooms": [
                {"index": rm.index, "kind": rm.kind, "rect": [rm.x0, rm.z0, rm.x1, rm.z1]}
                for rm in rooms
            ],
            "doors": [
                {"axis": d.axis, "c": d.c, "a": d.a, "b": d.b, "rooms": list(d.rooms)}
                for d in doors
            ],
        }
    )
    if isinstance(factory, Sh3dPieceFactory):
        credits = used_credits(scene.materials, scene.face_material, factory.credits)
        scene.meta["furniture"] = "sh3d"
        scene.meta["attribution"] = [dataclasses.asdict(c) for c in credits]
    return scene, (width, depth)


def stack_storeys(lower: Scene, upper: Scene, floor_y: float) -> Scene:
    """One scene of two storeys: ``upper`` raised by ``floor_y`` metres onto ``lower``.

    The upper storey's instance ids follow the lower's largest (so all stay unique, with their
    semantic colours), its regions and room indices follow the lower's rooms, its materials
    follow the lower's (names suffixed ``@1``). ``meta`` is the lower's with the rooms and doors
    of both (each naming its ``storey``), their summed ``floor_area``, ``storeys`` = 2 and
    ``floors``.
    """
    id_shift = max(lower.instances) if lower.instances else 0
    rooms_lo, rooms_up = _rows(lower, "rooms"), _rows(upper, "rooms")
    region_shift = len(rooms_lo)
    shift = np.array([0.0, floor_y, 0.0])

    def raised(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return (float(v[0]), float(v[1] + floor_y), float(v[2]))

    instances = dict(lower.instances)
    for iid, ins in upper.instances.items():
        new = iid + id_shift
        instances[new] = Instance(
            id=new,
            category=ins.category,
            region=ins.region + region_shift if ins.region >= 0 else ins.region,
            color=instance_color(new),
            bounds_min=raised(ins.bounds_min),
            bounds_max=raised(ins.bounds_max),
            centroid=raised(ins.centroid),
        )
    materials = list(lower.materials) + [
        dataclasses.replace(m, name=f"{m.name}@1") if m.name else m for m in upper.materials
    ]
    uvs = None
    if lower.uvs is not None and upper.uvs is not None:
        uvs = np.concatenate([lower.uvs, upper.uvs])
    colours = None
    if lower.vertex_colors is not None and upper.vertex_colors is not None:
        colours = np.concatenate([lower.vertex_colors, upper.vertex_colors])
    meta = dict(lower.meta)
    credits = [
        c
        for part in (lower, upper)
        for c in cast(list[dict[str, Any]], part.meta.get("attribution") or [])
    ]
    if credits:  # each model used on either storey, credited once
        meta["attribution"] = [
            dict(t) for t in dict.fromkeys(tuple(sorted(c.items())) for c in credits)
        ]
    meta.update(
        {
            "storeys": 2,
            "floors": [{"storey": 0, "floor_y": 0.0}, {"storey": 1, "floor_y": float(floor_y)}],
            "floor_area": _area(lower) + _area(upper),
            "rooms": [{**r, "storey": 0, "floor_y": 0.0} for r in rooms_lo]
            + [
                {**r, "index": r["index"] + region_shift, "storey": 1, "floor_y": float(floor_y)}
                for r in rooms_up
            ],
            "doors": [{**d, "storey": 0} for d in _rows(lower, "doors")]
            + [
                {**d, "rooms": [i + region_shift for i in d["rooms"]], "storey": 1}
                for d in _rows(upper, "doors")
            ],
        }
    )
    return Scene(
        name=lower.name,
        vertices=np.concatenate([lower.vertices, (upper.vertices + shift).astype(np.float32)]),
        faces=np.concatenate([lower.faces, upper.faces + len(lower.vertices)]).astype(np.int32),
        face_instance=np.concatenate([lower.face_instance, upper.face_instance + id_shift]).astype(
            np.int32
        ),
        instances=instances,
        face_material=np.concatenate(
            [lower.face_material, upper.face_material + len(lower.materials)]
        ).astype(np.int32),
        materials=materials,
        uvs=uvs,
        vertex_colors=colours,
        meta=meta,
    )


def _top_up_plans(
    rng: np.random.Generator,
    factory: PieceFactory,
    plans: list[tuple[list[PlannedItem], list[PlannedItem]]],
    shapes: list[RoomShape],
    by_kind: dict[str, list[int]],
    mins: dict[str, int],
    style: Furnishing,
) -> None:
    """Add required items of the goal categories the programmes plan too few of (by tag)."""
    planned: dict[str, int] = {}
    for req, opt in plans:
        for item in req + opt:
            planned[item.tag] = planned.get(item.tag, 0) + 1
    # a dining set brings two chairs (at least), a desk one
    planned["chair"] = (
        planned.get("chair", 0) + 2 * planned.get("dining", 0) + planned.get("desk", 0)
    )
    for cat in _TOP_UP_ORDER:
        need = mins.get(cat, 0) - planned.get(cat, 0)
        targets = [i for kind in style.top_ups[cat].room_kinds for i in by_kind.get(kind, [])]
        if not targets:
            continue
        for k in range(max(0, need)):
            room = targets[k % len(targets)]
            plans[room][0].append(top_up_item(cat, rng, factory, shapes[room], style.top_ups))


def _furnish_room(
    rng: np.random.Generator,
    home: Furnisher,
    rm: Room,
    interior: tuple[float, float, float, float],
    required: list[PlannedItem],
    optional: list[PlannedItem],
) -> None:
    """Place a room's items: required first (in order), then optional, wall-mounted ones last."""
    sides: dict[str, int] = {}
    on_floor = [i for i in optional if i.placement.mode != "mount"]
    mounted = [i for i in optional if i.placement.mode == "mount"]
    for is_required, items in ((True, required), (False, on_floor + mounted)):
        for item in items:
            how = item.placement
            side: int | None = None
            if how.prefer_side == "tv" and "tv" in sides:
                side = sides["tv"]
            elif how.prefer_side == "opposite_tv" and "tv" in sides:
                side = (1, 0, 3, 2)[sides["tv"]]
            elif how.prefer_side == "long_wall":
                ix0, iz0, ix1, iz1 = interior
                side = int(rng.integers(2)) if ix1 - ix0 >= iz1 - iz0 else 2 + int(rng.integers(2))
            got = None
            for _ in range(3 if is_required else 1):
                got = home.place(
                    item.make(),
                    rm.index,
                    how.mode,
                    side=side,
                    height=how.height,
                    free_yaw=how.free_yaw,
                    tries=80 if is_required else 40,
                )
                if got is not None:
                    break
            if got is not None and how.remember_side is not None:
                sides[how.remember_side] = got
            if got is None and is_required and item.tag in ("bed", "toilet"):
                raise GenerationFailed(f"could not place {item.tag} in {rm.kind}")


def _rows(scene: Scene, key: str) -> list[dict[str, Any]]:
    """The list of dicts a generated scene's ``meta[key]`` holds (rooms, doors)."""
    rows = scene.meta.get(key, [])
    return [dict(r) for r in rows] if isinstance(rows, list) else []


def _area(scene: Scene) -> float:
    area = scene.meta.get("floor_area", 0.0)
    return float(area) if isinstance(area, int | float) else 0.0
