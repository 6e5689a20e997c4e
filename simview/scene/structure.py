"""The shell of a generated home: walls with door openings, door frames, floors and ceilings.

Every wall piece, door frame, room floor and room ceiling is one instance (region = room index);
walls and jambs block the floor of the :class:`~simview.scene.placement.Furnisher`, and the floor
in front of each door is kept free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from simview.scene.layout import Door, Room
from simview.scene.placement import Furnisher


@dataclass
class _WallLine:
    axis: str  # "x": line x = c spanning z in [lo, hi]; "z": line z = c spanning x
    c: float
    lo: float
    hi: float
    thickness: float
    openings: list[tuple[float, float]] = field(default_factory=list)


def build_structure(
    home: Furnisher,
    rooms: list[Room],
    doors: list[Door],
    cuts: list[tuple[str, float, float, float]],
    width: float,
    depth: float,
) -> None:
    """Add the walls (with door openings), door frames, floors and ceilings of a home."""
    cfg, b, pal, rng = home.cfg, home.builder, home.pal, home.rng
    H, DH = cfg.wall_height, cfg.door_height
    ext, intr = 0.2, 0.1
    lines = [
        _WallLine("z", 0.0, -ext / 2, width + ext / 2, ext),
        _WallLine("z", depth, -ext / 2, width + ext / 2, ext),
        _WallLine("x", 0.0, -ext / 2, depth + ext / 2, ext),
        _WallLine("x", width, -ext / 2, depth + ext / 2, ext),
    ]
    # one interior line per cut; _doors made exactly one door per cut, in cut order
    for dr, (axis, c, lo, hi) in zip(doors, cuts, strict=True):
        lines.append(_WallLine(axis, c, lo, hi, intr, [(dr.a, dr.b)]))
    wall_mats = [pal.get("wall", i) for i in range(pal.n("wall"))]
    main_wall = int(rng.integers(len(wall_mats)))

    def region_at(x: float, z: float) -> int:
        for rm in rooms:
            if rm.x0 - 1e-6 <= x <= rm.x1 + 1e-6 and rm.z0 - 1e-6 <= z <= rm.z1 + 1e-6:
                return rm.index
        return -1

    for li, line in enumerate(lines):
        t = line.thickness
        mat = (
            wall_mats[main_wall]
            if li < 4 or rng.random() < 0.6
            else wall_mats[int(rng.integers(len(wall_mats)))]
        )
        openings = sorted(line.openings)
        pos = line.lo
        segs: list[tuple[float, float, float, float]] = []  # (a, b, y0, y1)
        for a, bb in openings:
            segs.append((pos, a, 0.0, H))
            segs.append((a, bb, DH, H))
            pos = bb
        segs.append((pos, line.hi, 0.0, H))
        for a, bb, y0, y1 in segs:
            if bb - a < 1e-3:
                continue
            mid = (a + bb) / 2
            if line.axis == "x":
                centre, size = (line.c, (y0 + y1) / 2, mid), (t, y1 - y0, bb - a)
                reg = region_at(
                    line.c - 0.01 if line.c > 0 else 0.01, min(max(mid, 0.01), depth - 0.01)
                )
                fx0, fz0, fx1, fz1 = line.c - t / 2, a, line.c + t / 2, bb
            else:
                centre, size = (mid, (y0 + y1) / 2, line.c), (bb - a, y1 - y0, t)
                reg = region_at(
                    min(max(mid, 0.01), width - 0.01), line.c - 0.01 if line.c > 0 else 0.01
                )
                fx0, fz0, fx1, fz1 = a, line.c - t / 2, bb, line.c + t / 2
            iid = b.add_instance("wall", region=reg)
            b.add_box(centre, size, iid, mat, uv_scale=pal.scale(mat))
            if y0 == 0.0:
                home.add_static(fx0, fz0, fx1, fz1)
    # door frames (jambs + head) and keep-out zones in front of each opening
    frame_mat = pal.get("paint", 0) if rng.random() < 0.6 else pal.get("wood", int(rng.integers(6)))
    for dr in doors:
        iid = b.add_instance("door", region=dr.rooms[0])
        jt, depth_f = 0.04, intr + 0.03
        for e, sgn in ((dr.a, 1), (dr.b, -1)):
            u = e + sgn * jt / 2
            if dr.axis == "x":
                b.add_box((dr.c, (DH - 0.05) / 2, u), (depth_f, DH - 0.05, jt), iid, frame_mat)
                home.add_static(dr.c - depth_f / 2, u - jt / 2, dr.c + depth_f / 2, u + jt / 2)
            else:
                b.add_box((u, (DH - 0.05) / 2, dr.c), (jt, DH - 0.05, depth_f), iid, frame_mat)
                home.add_static(u - jt / 2, dr.c - depth_f / 2, u + jt / 2, dr.c + depth_f / 2)
        if dr.axis == "x":
            b.add_box(
                (dr.c, DH - 0.025, (dr.a + dr.b) / 2), (depth_f, 0.05, dr.b - dr.a), iid, frame_mat
            )
            home.add_keepout(dr.c - 1.0, dr.a - 0.15, dr.c + 1.0, dr.b + 0.15)
        else:
            b.add_box(
                ((dr.a + dr.b) / 2, DH - 0.025, dr.c), (dr.b - dr.a, 0.05, depth_f), iid, frame_mat
            )
            home.add_keepout(dr.a - 0.15, dr.c - 1.0, dr.b + 0.15, dr.c + 1.0)
    # floors and ceilings, one instance each per room
    ceil_mat = pal.plain("ceiling", (242, 242, 238)) if rng.random() < 0.0 else pal.get("paint", 0)
    for rm in rooms:
        if rm.kind in ("bathroom", "kitchen"):
            fm = pal.get("tile", rm.index)
        elif rm.kind == "bedroom" and rng.random() < 0.4:
            fm = pal.get("carpet", rm.index)
        else:
            fm = pal.get("floorwood", 0 if rm.kind in ("living", "hall") else rm.index)
        cx, cz = (rm.x0 + rm.x1) / 2, (rm.z0 + rm.z1) / 2
        size = (rm.x1 - rm.x0, 0.05, rm.z1 - rm.z0)
        fid = b.add_instance("floor", region=rm.index)
        b.add_box((cx, -0.025, cz), size, fid, fm, uv_scale=pal.scale(fm))
        cid = b.add_instance("ceiling", region=rm.index)
        b.add_box((cx, H + 0.025, cz), size, cid, ceil_mat, uv_scale=2.0)
