"""Groups of Sweet Home 3D models, arranged the way people furnish rooms.

:class:`Sh3dPieceFactory` is a :class:`~simview.scene.pieces.PieceFactory` whose pieces are
library models (:class:`~simview.scene.assets.library.FurnitureLibrary`): a sofa with a coffee
table and armchairs facing it, a dining table with four to six chairs of one model, a bed with
a pair of matching nightstands, a kitchen counter of modules of one library. Where the library
has no model that fits, the procedural piece of the parent class is used (pictures always).

Every model is in its own frame (footprint centred on the origin, bottom on y = 0, front +z);
a piece lifts it to its catalog elevation. Pieces of a group are placed side by side with a small
gap, so their footprints never overlap (rugs excepted: others stand on them).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from simview.scene import furniture as fu
from simview.scene.assets.attribution import Credit
from simview.scene.assets.catalog import CatalogEntry
from simview.scene.assets.categories import ROLES
from simview.scene.assets.library import FurnitureLibrary
from simview.scene.assets.models import ModelMesh
from simview.scene.pieces import PieceFactory
from simview.scene.placement import Furnisher, Piece
from simview.scene.types import Material

#: Prefix of the material names of library models: ``sh3d:<catalog id>|<mtl name>``.
MATERIAL_PREFIX = "sh3d:"
#: Gap between the pieces of a group, metres.
GAP = 0.03
#: Pieces whose bottom is higher than this (m) leave the floor under them free.
OFF_FLOOR = 0.5

Fits = Callable[[CatalogEntry], bool]


class Sh3dPieceFactory(PieceFactory):
    """Builds each room's groups from library models (procedural where none fits)."""

    def __init__(self, furnisher: Furnisher, library: FurnitureLibrary) -> None:
        super().__init__(furnisher)
        self.lib = library
        self._parts: dict[str, fu.Parts] = {}
        self._used: dict[str, set[str]] = {}
        self.credits: dict[str, Credit] = {}

    # one model
    def _parts_of(self, entry: CatalogEntry, model: ModelMesh) -> fu.Parts:
        got = self._parts.get(entry.id)
        if got is not None:
            return got
        b = self.furnisher.builder
        index = np.array(
            [
                b.add_material(
                    Material(
                        np.array(model.colors[k], np.uint8),
                        model.textures[k],
                        f"{MATERIAL_PREFIX}{entry.id}|{model.material_names[k]}",
                    )
                )
                for k in range(len(model.colors))
            ],
            np.int32,
        )
        parts = fu.Parts(self.pal)
        parts.b.add_triangles(model.vertices, model.faces, model.uvs, 1, index[model.face_material])
        self._parts[entry.id] = parts
        self.credits[entry.id] = self.lib.credit(entry)
        return parts

    def model(
        self, roles: tuple[str, ...], fits: Fits | None = None, *, fresh: bool = True
    ) -> tuple[CatalogEntry, fu.Parts, str] | None:
        """A model of the first role that has one that fits: (entry, parts, category)."""
        for role in roles:
            cat = ROLES[role].category
            avoid = self._used.get(cat, set()) if fresh else set()
            got = self.lib.pick(role, self.rng, fits=fits, avoid=avoid)
            if got is not None:
                entry, model = got
                self._used.setdefault(cat, set()).add(entry.id)
                return entry, self._parts_of(entry, model), cat
        return None

    def piece(
        self,
        got: tuple[CatalogEntry, fu.Parts, str],
        at: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        *,
        elevate: bool = True,
    ) -> Piece:
        """A piece of a picked model at ``at`` (its floor point) turned by ``yaw`` degrees."""
        entry, parts, cat = got
        y = at[1] + (entry.elevation / 100.0 if elevate else 0.0)
        local = fu.affine(fu.rot_y(yaw), (at[0], y, at[2]))
        return Piece(
            parts,
            cat,
            local,
            on_floor=y < OFF_FLOOR,
            flat=cat == "rug",
            look=(entry.id,),
        )

    def _single(
        self, roles: tuple[str, ...], fallback: Callable[[], list[Piece]], fits: Fits | None = None
    ) -> list[Piece]:
        got = self.model(roles, fits)
        return [self.piece(got)] if got is not None else fallback()

    def _decor(
        self, top_w: float, top_d: float, max_h: float = 0.45
    ) -> tuple[CatalogEntry, fu.Parts, str] | None:
        """A small object (or a small plant) for a surface ``top_w`` x ``top_d`` metres."""
        roles = ("small_plant", "small_object") if self.rng.random() < 0.4 else ("small_object",)
        return self.model(
            roles,
            lambda e: (
                e.width / 100 <= top_w * 0.45
                and e.depth / 100 <= top_d * 0.9
                and e.height / 100 <= max_h
            ),
            fresh=False,
        )

    def _on(self, base: Piece, top: tuple[CatalogEntry, fu.Parts, str], frac: float) -> Piece:
        """``top`` standing on ``base`` at a fraction of its half width (-1 .. 1)."""
        lo, hi = base.parts.b.vertex_bounds()
        tlo, thi = top[1].b.vertex_bounds()
        half = max(0.0, (hi[0] - lo[0]) / 2 - (thi[0] - tlo[0]) / 2 - 0.02)
        x = base.local[0, 3] + frac * half
        z = base.local[2, 3]
        p = self.piece(top, (x, base.local[1, 3] + hi[1] + 0.001, z), elevate=False)
        p.on_floor = False
        return p

    # the goal categories (signatures as the procedural factory's, for the top-ups)
    def chair(self, kind: str) -> list[Piece]:
        """A chair: ``armchair``, ``office`` or ``dining``."""
        role = {"armchair": "armchair", "office": "office_chair"}.get(kind, "dining_chair")
        return self._single(
            (role, "dining_chair"), lambda: super(Sh3dPieceFactory, self).chair(kind)
        )

    def couch(self, small: bool = False) -> list[Piece]:
        """A sofa (``small``: at most 1.9 m wide)."""
        fits = (lambda e: e.width <= 190) if small else None
        return self._single(("sofa",), lambda: super(Sh3dPieceFactory, self).couch(small), fits)

    def plant(self, small: bool = False) -> list[Piece]:
        """A potted plant (``small``: one for a table)."""
        roles = ("small_plant",) if small else ("floor_plant", "small_plant")
        return self._single(roles, lambda: super(Sh3dPieceFactory, self).plant(small))

    def tv(self, wall: bool, max_w: float = 1.4) -> list[Piece]:
        """A TV (``wall``: a flat one for the wall, placed at the mount height)."""
        fits: Fits = lambda e: e.width / 100 <= max_w  # noqa: E731
        got = self.model(("wall_tv", "tv") if wall else ("tv",), fits)
        if got is None:
            return super().tv(wall, max_w)
        p = self.piece(got, elevate=not wall)
        p.on_floor = not wall
        return [p]

    def toilet(self) -> list[Piece]:
        """A toilet."""
        return self._single(("toilet",), super().toilet)

    def bed(self, max_width: float, n_stands: int) -> list[Piece]:
        """A bed at most ``max_width`` wide, ``n_stands`` (0-2) matching nightstands with lamps."""
        fits: Fits = lambda e: e.width / 100 <= max_width  # noqa: E731
        got = self.model(
            ("double_bed", "single_bed") if max_width >= 1.3 else ("single_bed",), fits
        )
        if got is None:
            return super().bed(max_width, n_stands)
        bed = self.piece(got)
        bw, bd = got[0].width / 100, got[0].depth / 100
        pieces = [bed]
        stand = self.model(("nightstand",), fresh=False) if n_stands else None
        lamp = self.model(("table_lamp",), lambda e: e.height <= 60, fresh=False)
        with_lamps = lamp is not None and self.rng.random() < 0.75
        for k in range(n_stands if stand is not None else 0):
            assert stand is not None
            sw, sd = stand[0].width / 100, stand[0].depth / 100
            x = (bw / 2 + GAP + sw / 2) * (1 if k == 0 else -1)
            p = self.piece(stand, (x, 0.0, -bd / 2 + sd / 2))
            pieces.append(p)
            if with_lamps:
                assert lamp is not None
                pieces.append(self._on(p, lamp, 0.0))
        return pieces

    # distractors and groups
    def tv_unit(self, max_w: float) -> list[Piece]:
        """A TV stand with a TV on it (or a flat TV on the wall above it), maybe a plant."""
        stand = self.model(("tv_stand", "dresser"), lambda e: e.width / 100 <= max_w, fresh=False)
        if stand is None:
            return super().tv_unit(max_w)
        base = self.piece(stand)
        sw, sd, sh = (stand[0].width / 100, stand[0].depth / 100, stand[0].height / 100)
        pieces = [base]
        tv = self.model(("tv", "wall_tv"), lambda e: e.width / 100 <= sw * 0.95)
        if tv is None:
            pieces += super().tv(True, sw * 0.9)
            pieces[-1].local = fu.affine(None, (0.0, sh + 0.35, -sd / 2 + 0.05)) @ pieces[-1].local
            pieces[-1].on_floor = False
            return pieces
        if tv[0].elevation > 0:  # a flat TV for the wall: above the stand, against the wall
            td = tv[0].depth / 100
            y = max(sh + 0.25, tv[0].elevation / 100)
            p = self.piece(tv, (0.0, y, -sd / 2 + td / 2), elevate=False)
            p.on_floor = False
            pieces.append(p)
        else:
            pieces.append(self._on(base, tv, float(self.rng.uniform(-0.15, 0.15))))
        tvw = tv[0].width / 100
        if sw - tvw > 0.5 and self.rng.random() < 0.6:
            d = self._decor((sw - tvw) / 2, sd)
            if d is not None:
                pieces.append(self._on(base, d, 1.0 if self.rng.random() < 0.5 else -1.0))
        return pieces

    def seating(self, room_w: float, room_d: float) -> list[Piece]:
        """A sofa with a coffee table in front of it and armchairs at its ends.

        The coffee table may stand on a rug and carry something; up to two armchairs (as the
        room's width allows) face each other across it. The group goes against the wall facing
        the TV.
        """
        long_side = max(room_w, room_d)
        sofa = self.model(("sofa",), lambda e: e.width / 100 <= long_side - 1.6)
        if sofa is None:
            return super().couch()
        sw, sd = sofa[0].width / 100, sofa[0].depth / 100
        pieces = [self.piece(sofa, (0.0, 0.0, 0.0))]
        table = self.model(("coffee_table",), lambda e: e.width / 100 <= sw, fresh=False)
        if table is None:
            return pieces
        tw, td = table[0].width / 100, table[0].depth / 100
        tz = sd / 2 + 0.4 + td / 2
        t = self.piece(table, (0.0, 0.0, tz))
        pieces.append(t)
        if self.rng.random() < 0.7:
            d = self._decor(tw, td)
            if d is not None:
                pieces.append(self._on(t, d, float(self.rng.uniform(-0.6, 0.6))))
        n_arm = 2 if min(room_w, room_d) >= 3.6 else (1 if min(room_w, room_d) >= 3.0 else 0)
        arm = (
            self.model(("armchair",), lambda e: e.width <= 105 and e.depth <= 100)
            if n_arm
            else None
        )
        if arm is not None:
            aw, ad = arm[0].width / 100, arm[0].depth / 100
            az = max(tz, sd / 2 + GAP + aw / 2)
            for k in range(n_arm):
                s = 1 if k == 0 else -1
                x = s * max(tw / 2 + 0.35 + ad / 2, sw / 2 - ad / 2)
                pieces.append(self.piece(arm, (x, 0.0, az), -90.0 * s))
        if self.rng.random() < 0.6:
            rug = self.model(
                ("rug",), lambda e: e.width / 100 <= sw + 0.4 and e.depth / 100 <= 2.2, fresh=False
            )
            if rug is not None:
                pieces.append(self.piece(rug, (0.0, 0.0, tz)))
        return pieces

    def dining(self, n_chairs: int, max_len: float) -> list[Piece]:
        """A dining table at most ``max_len`` long with ``n_chairs`` (4-6) chairs of one model."""
        table = self.model(
            ("dining_table",), lambda e: e.width / 100 <= max_len and e.depth <= 110, fresh=False
        )
        chair = self.model(("dining_chair",), lambda e: e.width <= 58 and e.depth <= 65)
        if table is None or chair is None:
            return super().dining(min(n_chairs, 4), max_len)
        tw, td = table[0].width / 100, table[0].depth / 100
        cw, cd = chair[0].width / 100, chair[0].depth / 100
        pieces = [self.piece(table)]
        square = abs(tw - td) < 0.15
        per_side = max(1, int((tw - 0.1) // (cw + 0.08)))
        if square:
            seats = [("-z", 0.0), ("+z", 0.0), ("-x", 0.0), ("+x", 0.0)]
        else:
            a = min(per_side, (n_chairs + 1) // 2)
            b = min(per_side, n_chairs - a)
            seats = [("-z", x) for x in _spread(a, tw)] + [("+z", x) for x in _spread(b, tw)]
            for head in ("-x", "+x")[: max(0, n_chairs - a - b)]:
                seats.append((head, 0.0))
        for side, x in seats:
            if side == "-z":
                pieces.append(self.piece(chair, (x, 0.0, -(td / 2 + GAP + cd / 2)), 0.0))
            elif side == "+z":
                pieces.append(self.piece(chair, (x, 0.0, td / 2 + GAP + cd / 2), 180.0))
            elif side == "-x":
                pieces.append(self.piece(chair, (-(tw / 2 + GAP + cd / 2), 0.0, 0.0), 90.0))
            else:
                pieces.append(self.piece(chair, (tw / 2 + GAP + cd / 2, 0.0, 0.0), -90.0))
        if self.rng.random() < 0.6:
            d = self._decor(tw, td)
            if d is not None:
                pieces.append(self._on(pieces[0], d, float(self.rng.uniform(-0.3, 0.3))))
        return pieces

    def desk(self) -> list[Piece]:
        """A desk with an office chair in front of it, maybe a lamp and a laptop."""
        desk = self.model(("desk",), fresh=False)
        if desk is None:
            return super().desk()
        dd = desk[0].depth / 100
        pieces = [self.piece(desk)]
        chair = self.model(("office_chair", "dining_chair"), lambda e: e.width <= 70)
        if chair is not None:
            cd = chair[0].depth / 100
            pieces.append(self.piece(chair, (0.0, 0.0, dd / 2 + GAP + cd / 2), 180.0))
        lamp = self.model(("table_lamp",), lambda e: e.height <= 60, fresh=False)
        if lamp is not None and self.rng.random() < 0.7:
            pieces.append(self._on(pieces[0], lamp, 0.9))
        return pieces

    def counter(self, w: float) -> list[Piece]:
        """A row of kitchen modules of one library, at most ``w`` wide.

        A sink, cabinets, a stove, wall cabinets above the cabinets they match and a few
        things on the worktop.
        """
        sink = self.model(("kitchen_sink",), fresh=False)
        if sink is None:
            return super().counter(w)
        lib = sink[0].library
        mods = [sink]
        total = sink[0].width / 100
        stove = self.model(("stove",), lambda e: e.library == lib, fresh=False)
        while True:
            nxt = (
                stove
                if (stove is not None and len(mods) == 2)
                else self.model(("kitchen_cabinet",), lambda e: e.library == lib, fresh=False)
            )
            if nxt is None or total + nxt[0].width / 100 > w:
                break
            mods.append(nxt)
            total += nxt[0].width / 100
            if len(mods) >= 6:
                break
        rest = [mods[1 + int(i)] for i in self.rng.permutation(len(mods) - 1)]
        order = [mods[0], *rest] if self.rng.random() < 0.5 else [*rest, mods[0]]
        dmax = max(m[0].depth for m in mods) / 100
        x = -total / 2
        pieces: list[Piece] = []
        for m in order:
            mw, md = m[0].width / 100, m[0].depth / 100
            p = self.piece(m, (x + mw / 2, 0.0, -dmax / 2 + md / 2))
            pieces.append(p)
            if m[2] == "cabinet":
                upper = self.model(("kitchen_upper",), _same_library(lib, mw + 0.02), fresh=False)
                if upper is not None:
                    ud = upper[0].depth / 100
                    pieces.append(self.piece(upper, (x + mw / 2, 0.0, -dmax / 2 + ud / 2)))
                elif self.rng.random() < 0.5:
                    d = self._decor(mw, md, 0.4)
                    if d is not None:
                        pieces.append(self._on(p, d, 0.0))
            x += mw
        return pieces

    def vanity(self) -> list[Piece]:
        """A washbasin."""
        return self._single(("washbasin",), super().vanity)

    def lamp(self, kind: str) -> list[Piece]:
        """A lamp: ``floor`` or ``table``."""
        return self._single(
            ("floor_lamp",) if kind == "floor" else ("table_lamp",),
            lambda: super(Sh3dPieceFactory, self).lamp(kind),
        )

    def shelf(self, short: bool = False) -> list[Piece]:
        """A bookcase (``short``: at most 1.3 m high, with something on top)."""
        fits = (lambda e: e.height <= 130) if short else None
        got = self.model(("bookcase",), fits, fresh=False)
        if got is None:
            return super().shelf(short)
        p = self.piece(got)
        pieces = [p]
        if got[0].height <= 130:
            d = self._decor(got[0].width / 100, got[0].depth / 100)
            if d is not None:
                pieces.append(self._on(p, d, float(self.rng.uniform(-0.8, 0.8))))
        return pieces

    def table(self, kind: str, extras: bool = True) -> list[Piece]:
        """A table: ``coffee``, ``side``, ``desk`` or ``dining``; a side table may carry a lamp."""
        role = {"coffee": "coffee_table", "side": "side_table", "desk": "desk"}.get(
            kind, "dining_table"
        )
        got = self.model((role,), fresh=False)
        if got is None:
            return super().table(kind, extras)
        p = self.piece(got)
        pieces = [p]
        if extras:
            top = (
                self.model(("table_lamp",), lambda e: e.height <= 60, fresh=False)
                if self.rng.random() < 0.5
                else self._decor(got[0].width / 100, got[0].depth / 100)
            )
            if top is not None:
                pieces.append(self._on(p, top, 0.0))
        return pieces

    def fridge(self) -> list[Piece]:
        """A refrigerator."""
        return self._single(("refrigerator",), super().fridge)

    def bathtub(self, w: float) -> list[Piece]:
        """A bathtub at most ``w`` long."""
        return self._single(
            ("bathtub",),
            lambda: super(Sh3dPieceFactory, self).bathtub(w),
            lambda e: e.width / 100 <= w,
        )

    def wardrobe(self) -> list[Piece]:
        """A wardrobe."""
        return self._single(
            ("wardrobe",), lambda: self.simple("cabinet", self.cabinet("wardrobe")[0])
        )

    def dresser(self) -> list[Piece]:
        """A dresser with a table lamp or something on it."""
        got = self.model(("dresser",), fresh=False)
        if got is None:
            return super().dresser()
        p = self.piece(got)
        pieces = [p]
        lamp = self.model(("table_lamp",), lambda e: e.height <= 60, fresh=False)
        if lamp is not None and self.rng.random() < 0.5:
            pieces.append(self._on(p, lamp, 0.8))
        d = self._decor(got[0].width / 100, got[0].depth / 100)
        if d is not None:
            pieces.append(self._on(p, d, -0.7))
        return pieces

    def console(self) -> list[Piece]:
        """A low cabinet for a hall, with things on it."""
        return self.dresser()

    def rug(self, w: float, d: float) -> list[Piece]:
        """A rug at most ``w`` x ``d`` (a bath mat when small)."""
        roles = ("bath_mat", "rug") if w < 1.0 else ("rug",)
        return self._single(
            roles,
            lambda: super(Sh3dPieceFactory, self).rug(w, d),
            lambda e: e.width / 100 <= w and e.depth / 100 <= d,
        )


def _same_library(library: str, max_w: float) -> Fits:
    """Entries of ``library`` at most ``max_w`` metres wide."""
    return lambda e: e.library == library and e.width / 100 <= max_w


def _spread(n: int, length: float) -> list[float]:
    """``n`` positions spread evenly along a table side of ``length`` metres."""
    if n <= 0:
        return []
    step = length / n
    return [-length / 2 + step * (k + 0.5) for k in range(n)]


def used_credits(
    materials: list[Material], face_material: np.ndarray, credits: dict[str, Credit]
) -> list[Credit]:
    """The credits of the library models a built scene's faces use."""
    used = {int(i) for i in np.unique(face_material)}
    ids = set()
    for i in used:
        name = materials[i].name
        if name.startswith(MATERIAL_PREFIX):
            ids.add(name[len(MATERIAL_PREFIX) :].split("|", 1)[0])
    return sorted((credits[i] for i in ids if i in credits), key=lambda c: c.id)
