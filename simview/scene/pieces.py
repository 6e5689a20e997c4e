"""The groups of pieces a room programme asks for: a bed with nightstands, a dining set, ...

:class:`PieceFactory` samples furniture parameters (a new look per category where it can),
builds them and arranges what stands on or beside a base piece.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from simview.scene import furniture as fu
from simview.scene import textures as tx
from simview.scene.placement import Furnisher, Piece, look_of, single_piece


class PieceFactory:
    """Builds the groups of pieces each room asks for."""

    def __init__(self, furnisher: Furnisher) -> None:
        self.furnisher = furnisher
        self.rng = furnisher.rng
        self.pal = furnisher.pal

    def chair(self, kind: str) -> list[Piece]:
        """A chair of ``kind`` (dining, office, armchair), a new look where it can."""
        p = self.furnisher.fresh("chair", lambda: fu.sample_chair(self.rng, self.pal, kind))
        return [single_piece(fu.build_chair(p, self.pal), "chair", look_of(p))]

    def couch(self, small: bool = False) -> list[Piece]:
        """A couch (``small``: a two-seater)."""
        p = self.furnisher.fresh("couch", lambda: fu.sample_couch(self.rng, self.pal, small))
        return [single_piece(fu.build_couch(p, self.pal), "couch", look_of(p))]

    def plant(self, small: bool = False) -> list[Piece]:
        """A potted plant (``small``: one that fits on a table)."""
        p = self.furnisher.fresh("plant", lambda: fu.sample_plant(self.rng, self.pal, small))
        return [single_piece(fu.build_plant(p, self.pal), "plant", look_of(p))]

    def tv(self, wall: bool, max_w: float = 1.4) -> list[Piece]:
        """A TV on a stand, or flat on the wall (``wall``), at most ``max_w`` wide."""
        p = self.furnisher.fresh("tv", lambda: fu.sample_tv(self.rng, self.pal, wall, max_w))
        return [single_piece(fu.build_tv(p, self.pal), "tv", look_of(p), on_floor=not wall)]

    def toilet(self) -> list[Piece]:
        """A toilet."""
        p = self.furnisher.fresh("toilet", lambda: fu.sample_toilet(self.rng, self.pal))
        return [single_piece(fu.build_toilet(p, self.pal), "toilet", look_of(p))]

    def bed(self, max_width: float, n_stands: int) -> list[Piece]:
        """A bed at most ``max_width`` wide with ``n_stands`` (0-2) nightstands, maybe lamps."""
        p: fu.BedParams = self.furnisher.fresh(
            "bed", lambda: fu.sample_bed(self.rng, self.pal, max_width)
        )
        bed = fu.build_bed(p, self.pal)
        blo, bhi = bed.b.vertex_bounds()
        pieces = [single_piece(bed, "bed", look_of(p))]
        ns = fu.sample_cabinet(self.rng, self.pal, "nightstand")
        for k in range(n_stands):
            sx = (-1, 1)[k]
            stand = fu.build_cabinet(ns, self.pal)
            slo, shi = stand.b.vertex_bounds()
            x = (bhi[0] + 0.05 - slo[0]) if sx > 0 else (blo[0] - 0.05 - shi[0])
            local = fu.affine(None, (x, 0.0, blo[2] - slo[2]))
            pieces.append(Piece(stand, "cabinet", local))
            if self.rng.random() < 0.75:
                lp = fu.sample_lamp(self.rng, self.pal, "table")
                lamp = fu.build_lamp(lp, self.pal)
                pieces.append(
                    Piece(
                        lamp,
                        "lamp",
                        local @ fu.affine(None, (0, ns.h + 0.001, -0.02)),
                        on_floor=False,
                    )
                )
        return pieces

    def on_top(
        self, base: fu.Parts, base_cat: str, top_h: float, extras: list[tuple[list[Piece], float]]
    ) -> list[Piece]:
        """A base piece with pieces standing on it at x offsets (fractions of its half width).

        An extra that would overlap one already on the base (along x) is left out.
        """
        lo, hi = base.b.vertex_bounds()
        pieces = [single_piece(base, base_cat)]
        taken: list[tuple[float, float]] = []
        for group, frac in extras:
            for p in group:
                plo, phi = p.parts.b.vertex_bounds()
                half = max(0.0, (hi[0] - lo[0]) / 2 - (phi[0] - plo[0]) / 2 - 0.02)
                z = (lo[2] + hi[2]) / 2 - (plo[2] + phi[2]) / 2
                x = (lo[0] + hi[0]) / 2 - (plo[0] + phi[0]) / 2 + frac * half
                span = (x + plo[0] - 0.02, x + phi[0] + 0.02)
                if any(span[0] < b and span[1] > a for a, b in taken):
                    continue
                taken.append(span)
                p.local = fu.affine(None, (x, top_h + 0.001, z)) @ p.local
                p.on_floor = False
                pieces.append(p)
        return pieces

    def cabinet(self, kind: str, w: float | None = None) -> tuple[fu.Parts, fu.CabinetParams]:
        """A cabinet of ``kind`` (its parts and parameters; not yet a piece)."""
        p = fu.sample_cabinet(self.rng, self.pal, kind, w)
        return fu.build_cabinet(p, self.pal), p

    def tv_unit(self, max_w: float) -> list[Piece]:
        """A sideboard with a TV on it (maybe a small plant), at most ``max_w`` wide."""
        cab, cp = self.cabinet("sideboard", min(max_w, float(self.rng.uniform(1.2, 1.8))))
        tv = self.tv(False, max_w=min(1.4, cp.w * 0.9))
        extras = [(tv, float(self.rng.uniform(-0.2, 0.2)))]
        if self.rng.random() < 0.4 and cp.w > 1.3:
            extras.append((self.plant(small=True), 1.0 if self.rng.random() < 0.5 else -1.0))
        return self.on_top(cab, "cabinet", cp.h, extras)

    def dining(self, n_chairs: int, max_len: float) -> list[Piece]:
        """A dining table at most ``max_len`` long with ``n_chairs`` matching chairs."""
        length = min(max_len, 0.7 + 0.6 * ((n_chairs + 1) // 2) + float(self.rng.uniform(0, 0.3)))
        tp = fu.sample_table(self.rng, self.pal, "dining", w=max(length, 0.9))
        table = fu.build_table(tp, self.pal)
        pieces = [single_piece(table, "table")]
        base: fu.ChairParams = self.furnisher.fresh(
            "chair", lambda: fu.sample_chair(self.rng, self.pal, "dining")
        )
        fabrics = [int(i) for i in self.rng.permutation(self.pal.n("fabric"))]
        seats: list[tuple[float, float]] = []
        if tp.round_top:
            seats = [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)][: min(n_chairs, 4)]
        else:
            per_side = (n_chairs + 1) // 2
            for k in range(n_chairs):
                side = 1.0 if k % 2 == 0 else -1.0
                slot = k // 2
                xs = np.linspace(-tp.w / 2, tp.w / 2, per_side + 2)[1:-1]
                seats.append((float(xs[slot % len(xs)]), side))
        for k, (x, side) in enumerate(seats):
            fab = self.pal.get("fabric", fabrics[k % len(fabrics)])
            cp = dataclasses.replace(
                base,
                seat_mat=fab,
                back_mat=fab if base.back == "upholstered" else base.back_mat,
                cushion=base.cushion,
            )
            chair = fu.build_chair(cp, self.pal)
            clo, chi = chair.b.vertex_bounds()
            if tp.round_top and side == 0.0:
                sx = int(x)
                local = fu.affine(fu.rot_y(-90 * sx), (sx * (tp.w / 2 + 0.05 + chi[2]), 0, 0))
            elif tp.round_top:
                local = fu.affine(
                    fu.rot_y(0 if side < 0 else 180), (0, 0, side * (tp.w / 2 + 0.05 + chi[2]))
                )
            else:
                local = fu.affine(
                    fu.rot_y(0 if side < 0 else 180), (x, 0, side * (tp.d / 2 + 0.05 + chi[2]))
                )
            pieces.append(Piece(chair, "chair", local, look=look_of(cp)))
        if self.rng.random() < 0.45:
            for p in self.plant(small=True):
                p.local = (
                    fu.affine(None, (float(self.rng.uniform(-0.2, 0.2)) * tp.w, tp.h + 0.001, 0))
                    @ p.local
                )
                p.on_floor = False
                pieces.append(p)
        return pieces

    def desk(self) -> list[Piece]:
        """A desk with a chair in front of it, maybe a table lamp."""
        tp = fu.sample_table(self.rng, self.pal, "desk")
        desk = fu.build_table(tp, self.pal)
        pieces = [single_piece(desk, "table")]
        chair = self.chair("office" if self.rng.random() < 0.7 else "dining")[0]
        clo, chi = chair.parts.b.vertex_bounds()
        chair.local = fu.affine(
            fu.rot_y(180 + float(self.rng.uniform(-20, 20))),
            (float(self.rng.uniform(-0.15, 0.15)), 0, tp.d / 2 + 0.12 + chi[2]),
        )
        pieces.append(chair)
        if self.rng.random() < 0.6:
            lamp = fu.build_lamp(fu.sample_lamp(self.rng, self.pal, "table"), self.pal)
            pieces.append(
                Piece(
                    lamp,
                    "lamp",
                    fu.affine(None, (tp.w / 2 - 0.15, tp.h + 0.001, -tp.d / 2 + 0.15)),
                    on_floor=False,
                )
            )
        return pieces

    def counter(self, w: float) -> list[Piece]:
        """A kitchen counter ``w`` wide with a sink in it."""
        cab, cp = self.cabinet("counter", w)
        sink = fu.build_sink(
            0.6, 0.5, self.pal.get("metal", 3), self.pal.get("metal", 0), self.pal, vessel=False
        )
        frac = -0.6 if cp.hob else float(self.rng.uniform(-0.5, 0.5))
        return self.on_top(cab, "cabinet", cp.h, [([single_piece(sink, "sink")], frac)])

    def vanity(self) -> list[Piece]:
        """A bathroom vanity with a sink."""
        cab, cp = self.cabinet("vanity")
        sink = fu.build_sink(
            min(0.5, cp.w * 0.8),
            cp.d * 0.9,
            self.pal.get("ceramic", 0),
            self.pal.get("metal", 3),
            self.pal,
            vessel=self.rng.random() < 0.5,
        )
        return self.on_top(cab, "cabinet", cp.h, [([single_piece(sink, "sink")], 0.0)])

    def simple(self, category: str, parts: fu.Parts) -> list[Piece]:
        """One piece from already built parts."""
        return [single_piece(parts, category)]

    def rug(self, w: float, d: float) -> list[Piece]:
        """A ``w`` x ``d`` rug with its own pattern (others may stand on it)."""
        cols = self.rng.uniform(40, 220, (int(self.rng.integers(2, 5)), 3))

        def img(r: np.random.Generator) -> np.ndarray:
            return tx.rug(r, cols, 256, 192)

        mat = self.pal.unique("rug", img)
        return [single_piece(fu.build_rug(w, d, mat, self.pal), "rug", flat=True)]

    def picture(self) -> list[Piece]:
        """A framed painting for a wall."""
        w, hh = float(self.rng.uniform(0.35, 1.0)), float(self.rng.uniform(0.3, 0.8))

        def img(r: np.random.Generator) -> np.ndarray:
            return tx.painting(r, 128, 128)

        art = self.pal.unique("painting", img)
        frame = (
            self.pal.get("wood", int(self.rng.integers(6)))
            if self.rng.random() < 0.6
            else self.pal.get("paint", int(self.rng.integers(2)))
        )
        return [
            single_piece(fu.build_picture(w, hh, frame, art, self.pal), "picture", on_floor=False)
        ]

    def lamp(self, kind: str) -> list[Piece]:
        """A lamp of ``kind`` (floor or table)."""
        return [
            single_piece(fu.build_lamp(fu.sample_lamp(self.rng, self.pal, kind), self.pal), "lamp")
        ]

    def shelf(self, short: bool = False) -> list[Piece]:
        """A bookshelf (``short``: a low one)."""
        return [
            single_piece(
                fu.build_shelf(fu.sample_shelf(self.rng, self.pal, short), self.pal), "shelf"
            )
        ]

    def table(self, kind: str, extras: bool = True) -> list[Piece]:
        """A table of ``kind``; a side table may carry a lamp or a small plant."""
        tp = fu.sample_table(self.rng, self.pal, kind)
        t = fu.build_table(tp, self.pal)
        pieces = [single_piece(t, "table")]
        if extras and kind == "side":
            if self.rng.random() < 0.5:
                pieces += self.on_top(t, "table", tp.h, [(self.lamp("table"), 0.0)])[1:]
            elif self.rng.random() < 0.6:
                pieces += self.on_top(t, "table", tp.h, [(self.plant(small=True), 0.0)])[1:]
        return pieces

    def fridge(self) -> list[Piece]:
        """A refrigerator."""
        body = (
            self.pal.get("metal", 0)
            if self.rng.random() < 0.5
            else self.pal.get("paint", int(self.rng.choice([0, 1, 2])))
        )
        f = fu.build_fridge(
            float(self.rng.uniform(0.6, 0.8)),
            0.66,
            float(self.rng.uniform(1.7, 1.95)),
            body,
            self.pal.get("metal", 3),
            self.pal,
        )
        return [single_piece(f, "refrigerator")]

    def bathtub(self, w: float) -> list[Piece]:
        """A bathtub ``w`` long."""
        return [
            single_piece(
                fu.build_bathtub(
                    w,
                    float(self.rng.uniform(0.7, 0.8)),
                    float(self.rng.uniform(0.5, 0.58)),
                    self.pal.get("ceramic", 0),
                    self.pal,
                ),
                "bathtub",
            )
        ]

    def dresser(self) -> list[Piece]:
        """A dresser, maybe with a TV or a table lamp on it."""
        cab, cp = self.cabinet("dresser")
        extras: list[tuple[list[Piece], float]] = []
        if self.rng.random() < 0.5:
            extras.append((self.tv(False, max_w=min(0.9, cp.w * 0.8)), 0.0))
        elif self.rng.random() < 0.5:
            extras.append((self.lamp("table"), 0.8))
        return self.on_top(cab, "cabinet", cp.h, extras)

    def console(self) -> list[Piece]:
        """A console cabinet, maybe with a table lamp and a small plant on it."""
        cab, cp = self.cabinet("console")
        extras: list[tuple[list[Piece], float]] = []
        if self.rng.random() < 0.5:
            extras.append((self.lamp("table"), -0.7))
        if self.rng.random() < 0.6:
            extras.append((self.plant(small=True), 0.7))
        return self.on_top(cab, "cabinet", cp.h, extras)
