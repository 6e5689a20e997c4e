"""Wavefront OBJ and MTL, as the Sweet Home 3D libraries write them, into triangle arrays.

Only what appearance needs is read: ``v``, ``vt``, ``f`` (polygons fanned into triangles,
negative indices, ``v/vt/vn`` forms), ``usemtl``, ``mtllib``; and from MTL ``newmtl``, ``Kd``,
``d`` / ``Tr`` and ``map_Kd``. Normals, smoothing groups and the rest are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class ObjError(ValueError):
    """The OBJ or MTL text is not usable (no triangles, an index out of range, a bad number)."""


@dataclass(frozen=True)
class MtlMaterial:
    """One MTL material.

    Attributes:
        name: its ``newmtl`` name.
        kd: diffuse colour, three floats in 0..1.
        opacity: ``d`` (1 = opaque; ``Tr`` is read as 1 - d).
        texture: the ``map_Kd`` file name, relative to the MTL file; None without one.
    """

    name: str
    kd: tuple[float, float, float]
    opacity: float
    texture: str | None


@dataclass(frozen=True)
class ObjMesh:
    """Triangles of one OBJ file.

    Attributes:
        positions: (V, 3) float64 positions, one per distinct (``v``, ``vt``) pair used.
        uvs: (V, 2) float64 texture coordinates (OBJ convention, v up); 0 where absent.
        faces: (F, 3) int64 indices into ``positions``.
        face_material: (F,) int64 index into ``material_names``.
        material_names: the ``usemtl`` names in order of first use ("" for faces before any).
        mtllibs: the ``mtllib`` file names.
    """

    positions: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    material_names: tuple[str, ...]
    mtllibs: tuple[str, ...]


def parse_obj(text: str) -> ObjMesh:
    """Parse OBJ text into triangles (polygons fanned from their first corner).

    Raises:
        ObjError: no triangles, a vertex index out of range or a malformed number.
    """
    pos: list[tuple[float, float, float]] = []
    tex: list[tuple[float, float]] = []
    corners_v: list[int] = []
    corners_t: list[int] = []
    face_mat: list[int] = []
    names: dict[str, int] = {}
    libs: list[str] = []
    current = -1
    try:
        for raw in text.splitlines():
            parts = raw.split()
            if not parts:
                continue
            tag = parts[0]
            if tag == "v":
                pos.append((float(parts[1]), float(parts[2]), float(parts[3])))
            elif tag == "vt":
                tex.append((float(parts[1]), float(parts[2]) if len(parts) > 2 else 0.0))
            elif tag == "f":
                if current < 0:
                    current = names.setdefault("", len(names))
                idx = [_corner(p, len(pos), len(tex)) for p in parts[1:]]
                for k in range(1, len(idx) - 1):
                    for vi, ti in (idx[0], idx[k], idx[k + 1]):
                        corners_v.append(vi)
                        corners_t.append(ti)
                    face_mat.append(current)
            elif tag == "usemtl":
                current = names.setdefault(" ".join(parts[1:]), len(names))
            elif tag == "mtllib":
                libs.extend(parts[1:])
    except (IndexError, ValueError) as e:
        raise ObjError(f"malformed OBJ line: {e}") from None
    if not face_mat:
        raise ObjError("no faces")
    p = np.asarray(pos, np.float64)
    if not np.isfinite(p).all():
        raise ObjError("non-finite vertex positions")
    cv = np.asarray(corners_v, np.int64)
    ct = np.asarray(corners_t, np.int64)
    # one vertex per distinct (position, texture coordinate) pair the corners use
    pairs, inverse = np.unique(np.stack([cv, ct], 1), axis=0, return_inverse=True)
    t = np.asarray(tex, np.float64).reshape(-1, 2)
    uvs = np.zeros((len(pairs), 2), np.float64)
    has = pairs[:, 1] >= 0
    uvs[has] = t[pairs[has, 1]]
    return ObjMesh(
        positions=p[pairs[:, 0]],
        uvs=uvs,
        faces=inverse.reshape(-1, 3).astype(np.int64),
        face_material=np.asarray(face_mat, np.int64),
        material_names=tuple(sorted(names, key=names.__getitem__)),
        mtllibs=tuple(libs),
    )


def _corner(token: str, nv: int, nt: int) -> tuple[int, int]:
    fields = token.split("/")
    v = _index(fields[0], nv)
    t = _index(fields[1], nt) if len(fields) > 1 and fields[1] else -1
    return v, t


def _index(field: str, n: int) -> int:
    i = int(field)
    i = i - 1 if i > 0 else n + i
    if not 0 <= i < n:
        raise ValueError(f"index {field} out of range (have {n})")
    return i


def parse_mtl(text: str) -> dict[str, MtlMaterial]:
    """Parse MTL text: material name -> :class:`MtlMaterial` (malformed numbers are ignored)."""
    out: dict[str, MtlMaterial] = {}
    name: str | None = None
    kd = (0.8, 0.8, 0.8)
    opacity = 1.0
    texture: str | None = None

    def flush() -> None:
        if name is not None:
            out[name] = MtlMaterial(name, kd, opacity, texture)

    for raw in text.splitlines():
        parts = raw.split()
        if not parts:
            continue
        tag = parts[0]
        try:
            if tag == "newmtl":
                flush()
                name, kd, opacity, texture = " ".join(parts[1:]), (0.8, 0.8, 0.8), 1.0, None
            elif tag == "Kd" and len(parts) >= 4:
                c = tuple(min(1.0, max(0.0, float(x))) for x in parts[1:4])
                kd = (c[0], c[1], c[2])
            elif tag == "d" and len(parts) >= 2:
                opacity = float(parts[-1])
            elif tag == "Tr" and len(parts) >= 2:
                opacity = 1.0 - float(parts[-1])
            elif tag == "map_Kd" and len(parts) >= 2:
                texture = _map_file(parts[1:])
        except ValueError:
            continue
    flush()
    return out


def _map_file(args: list[str]) -> str:
    """The file name of a ``map_Kd`` line (options such as ``-s 1 1 1`` are skipped)."""
    k = 0
    while k < len(args) - 1 and args[k].startswith("-"):
        k += 1
        while k < len(args) - 1 and _is_number(args[k]):
            k += 1
    return " ".join(args[k:])


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
