"""Scene I/O in the HM3D v0.2 layout: ``NAME.glb``, ``NAME.semantic.glb``, ``NAME.semantic.txt``.

Real HM3D scenes and SimView's procedural homes go through the same loader:

- ``NAME.glb``: appearance, UV-textured (glTF images) or vertex-coloured triangles.
- ``NAME.semantic.glb``: geometry whose colours are instance colours, given either as vertex
  colours or painted into textures (real HM3D does the latter).
- ``NAME.semantic.txt``: first line ``HM3D Semantic Annotations``, then one line per instance
  ``ID,HEXCOLOR,"category",regionID``.

Coordinates: right-handed, metres, y up. Real HM3D meshes are stored z-up (habitat's dataset
config rotates them); pass ``up="z"`` to :func:`load_scene` for those.

The writer emits its own small, deterministic glTF 2.0 binary (same scene → byte-identical files).
Faces are written grouped by material (one glTF primitive per material, stable within a material),
so ``load_scene(write_scene(s))`` returns the faces of ``s`` in that canonical order; writing the
loaded scene again gives byte-identical files.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from simview.errors import SimViewError
from simview.io import atomic_write as _atomic_write
from simview.scene.types import Instance, Material, Scene, instance_geometry

log = logging.getLogger(__name__)

#: First line of every semantic annotation file.
HEADER = "HM3D Semantic Annotations"
_HEX = re.compile(r"^[0-9A-Fa-f]{6}$")
_SUFFIX_TXT = ".semantic.txt"
_SUFFIX_SEM = ".semantic.glb"


@dataclass(frozen=True)
class SemanticEntry:
    """One line of ``NAME.semantic.txt``.

    Attributes:
        id: instance id (> 0).
        color: instance colour in the semantic mesh, ``"RRGGBB"`` upper-case hex.
        category: category name (may contain commas).
        region: region (room) id; -1 when unknown.
    """

    id: int
    color: str
    category: str
    region: int


# --------------------------------------------------------------------------- annotation txt


def parse_semantic_txt(path: str | os.PathLike[str]) -> list[SemanticEntry]:
    """Read an HM3D semantic annotation file.

    Args:
        path: ``NAME.semantic.txt``.

    Returns:
        Entries in file order.

    Raises:
        SimViewError: missing file, wrong header, a malformed line (names file and line number),
            or an id listed twice.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise SimViewError(f"semantic annotation file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SimViewError(f"cannot read semantic annotation file {p}: {e}") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:60] if lines else ""
        raise SimViewError(
            f"{p}:1: first line must be {HEADER!r}, got {first!r} (is this an HM3D .semantic.txt?)"
        )
    entries: list[SemanticEntry] = []
    seen: dict[int, int] = {}
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        entry = _parse_line(line, p, lineno)
        if entry.id in seen:
            raise SimViewError(
                f"{p}:{lineno}: instance id {entry.id} already listed on line {seen[entry.id]}"
            )
        seen[entry.id] = lineno
        entries.append(entry)
    return entries


def _parse_line(line: str, path: Path, lineno: int) -> SemanticEntry:
    where = f"{path}:{lineno}"
    try:
        fields = next(csv.reader([line], skipinitialspace=True, strict=True))
    except csv.Error as e:
        raise SimViewError(f"{where}: malformed line ({e}): {line.strip()[:80]!r}") from None
    if len(fields) != 4:
        raise SimViewError(
            f'{where}: expected ID,HEXCOLOR,"category",regionID (4 fields, category quoted '
            f"if it has commas), got {len(fields)} fields: {line.strip()[:80]!r}"
        )
    sid, color, category, sregion = (f.strip() if i != 2 else f for i, f in enumerate(fields))
    try:
        iid = int(sid)
    except ValueError:
        raise SimViewError(f"{where}: instance id must be an integer, got {sid!r}") from None
    if iid <= 0:
        raise SimViewError(f"{where}: instance id must be > 0 (0 means unknown), got {iid}")
    if not _HEX.match(color):
        raise SimViewError(f"{where}: colour must be 6 hex digits like 1A2B3C, got {color!r}")
    try:
        region = int(sregion)
    except ValueError:
        raise SimViewError(f"{where}: region id must be an integer, got {sregion!r}") from None
    return SemanticEntry(id=iid, color=color.upper(), category=category, region=region)


def format_semantic_txt(entries: list[SemanticEntry]) -> str:
    """Text of a semantic annotation file: the header, then one line per entry, LF line ends."""
    out = [HEADER]
    for e in entries:
        if "\n" in e.category or "\r" in e.category:
            raise ValueError(f"category of instance {e.id} contains a line break")
        cat = e.category.replace('"', '""')
        out.append(f'{e.id},{e.color.upper()},"{cat}",{e.region}')
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- loading


@dataclass(frozen=True)
class SceneFiles:
    """The files of one HM3D-layout scene.

    Attributes:
        name: scene name (file stem).
        glb: appearance mesh, or None when the directory has none (appearance = semantic colours).
        semantic_glb: instance-coloured mesh.
        semantic_txt: annotation file.
    """

    name: str
    glb: Path | None
    semantic_glb: Path
    semantic_txt: Path


def find_scene_files(path: str | os.PathLike[str]) -> SceneFiles:
    """Resolve a scene directory, or the path of any of its three files, to its files.

    Raises:
        SimViewError: the path does not exist, holds no or several scenes, or a required file
            (``NAME.semantic.glb``, ``NAME.semantic.txt``) is missing.
    """
    p = Path(path)
    if p.is_dir():
        txts = sorted(p.glob(f"*{_SUFFIX_TXT}"))
        if len(txts) != 1:
            what = "no" if not txts else f"{len(txts)}"
            raise SimViewError(
                f"{p}: expected exactly one NAME{_SUFFIX_TXT} in the directory, found {what}; "
                "pass the path of one scene's file instead"
            )
        folder, name = p, txts[0].name[: -len(_SUFFIX_TXT)]
    elif p.is_file():
        folder, fname = p.parent, p.name
        for suffix in (_SUFFIX_TXT, _SUFFIX_SEM, ".glb"):
            if fname.endswith(suffix):
                name = fname[: -len(suffix)]
                break
        else:
            raise SimViewError(
                f"{p}: not a scene file (expected NAME.glb, NAME{_SUFFIX_SEM} or NAME{_SUFFIX_TXT})"
            )
    else:
        raise SimViewError(f"scene not found: {p} (give a scene directory or one of its files)")
    txt, sem, glb = (
        folder / f"{name}{_SUFFIX_TXT}",
        folder / f"{name}{_SUFFIX_SEM}",
        folder / f"{name}.glb",
    )
    for f in (txt, sem):
        if not f.is_file():
            raise SimViewError(
                f"scene {name!r}: missing {f} (an HM3D scene needs {name}{_SUFFIX_SEM} "
                f"and {name}{_SUFFIX_TXT})"
            )
    return SceneFiles(
        name=name, glb=glb if glb.is_file() else None, semantic_glb=sem, semantic_txt=txt
    )


@dataclass
class _MeshData:
    """Concatenated triangles of one glb with their appearance."""

    vertices: np.ndarray  # (V, 3) float32
    faces: np.ndarray  # (F, 3) int32
    face_material: np.ndarray  # (F,) int32
    materials: list[Material]
    uvs: np.ndarray | None  # (V, 2) float32, glTF convention (v down)
    vertex_colors: np.ndarray | None  # (V, 3) uint8


@dataclass
class _Part:
    """One primitive in world coordinates with its material."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    material: Material
    uv: np.ndarray | None  # (V, 2) float32, glTF convention, only when textured
    vc: np.ndarray | None  # (V, 3) uint8, only when vertex-coloured (and not textured)


class _Unsupported(Exception):
    """The native reader does not handle this glb feature; trimesh reads it instead."""


_UP_Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_CTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}


def _to_unit_float(a: np.ndarray, normalized: bool) -> np.ndarray:
    """Accessor data as float; normalized unsigned integers map to [0, 1]."""
    if a.dtype.kind == "f":
        return a.astype(np.float64)
    if normalized and a.dtype.kind == "u":
        return a.astype(np.float64) / float(np.iinfo(a.dtype).max)
    raise _Unsupported(f"accessor of type {a.dtype} (normalized={normalized})")


def _colors_uint8(rgb01: np.ndarray) -> np.ndarray:
    return np.clip(np.round(rgb01[:, :3] * 255.0), 0, 255).astype(np.uint8)


def _node_matrix(node: dict[str, Any]) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0, 0, 0]), np.float64)
    x, y, z, w = np.asarray(node.get("rotation", [0, 0, 0, 1]), np.float64)
    s = np.asarray(node.get("scale", [1, 1, 1]), np.float64)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _parts_native(data: bytes) -> list[_Part]:
    """Triangles of a self-contained glb (SimView's writer and plain exporters), read exactly."""
    from PIL import Image

    if len(data) < 20:
        raise ValueError("file too short for a glTF binary")
    magic, version, _ = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError("missing glTF magic bytes")
    if version != 2:
        raise _Unsupported(f"glTF version {version}")
    pos, doc, binary = 12, None, b""
    while pos + 8 <= len(data):
        clen, ctype = struct.unpack_from("<I4s", data, pos)
        chunk = data[pos + 8 : pos + 8 + clen]
        if len(chunk) != clen:
            raise ValueError("truncated chunk")
        if ctype == b"JSON":
            doc = json.loads(chunk.decode("utf-8"))
        elif ctype == b"BIN\0":
            binary = chunk
        pos += 8 + clen + (-clen % 4)
    if not isinstance(doc, dict):
        raise ValueError("no JSON chunk")
    if doc.get("extensionsRequired"):
        raise _Unsupported(f"extensions {doc['extensionsRequired']}")
    if any("uri" in b for b in doc.get("buffers", [])):
        raise _Unsupported("external buffers")
    views = doc.get("bufferViews", [])
    accessors = doc.get("accessors", [])

    def view_bytes(i: int) -> tuple[bytes, int | None]:
        v = views[i]
        off = v.get("byteOffset", 0)
        return binary[off : off + v["byteLength"]], v.get("byteStride")

    def accessor(i: int) -> tuple[np.ndarray, bool]:
        acc = accessors[i]
        if "sparse" in acc or "bufferView" not in acc:
            raise _Unsupported("sparse or empty accessor")
        dt = np.dtype(_CTYPES[acc["componentType"]]).newbyteorder("<")
        nc = _COMPONENTS[acc["type"]]
        buf, stride = view_bytes(acc["bufferView"])
        off, count = acc.get("byteOffset", 0), acc["count"]
        elem = dt.itemsize * nc
        stride = stride or elem
        if count == 0:
            return np.zeros((0, nc), dt.newbyteorder("=")), bool(acc.get("normalized", False))
        if off + stride * (count - 1) + elem > len(buf):
            raise ValueError(f"accessor {i} runs past its buffer view")
        raw = np.ndarray(
            (count, nc), dtype=dt, buffer=buf, offset=off, strides=(stride, dt.itemsize)
        )
        return raw.astype(dt.newbyteorder("="), copy=True), bool(acc.get("normalized", False))

    image_cache: dict[int, np.ndarray] = {}

    def image(i: int) -> np.ndarray:
        if i not in image_cache:
            img = doc["images"][i]
            if "bufferView" not in img:
                raise _Unsupported("image outside the binary chunk")
            buf, _ = view_bytes(img["bufferView"])
            with Image.open(io.BytesIO(buf)) as im:
                image_cache[i] = np.asarray(im.convert("RGB"), np.uint8)
        return image_cache[i]

    parts: list[_Part] = []
    scenes = doc.get("scenes", [])
    roots = (
        scenes[doc.get("scene", 0)]["nodes"] if scenes else list(range(len(doc.get("nodes", []))))
    )
    stack = [(int(n), np.eye(4)) for n in reversed(roots)]
    while stack:
        ni, parent = stack.pop()
        node = doc["nodes"][ni]
        m = parent @ _node_matrix(node)
        stack.extend((int(c), m) for c in reversed(node.get("children", [])))
        if "mesh" not in node:
            continue
        for prim in doc["meshes"][node["mesh"]]["primitives"]:
            if prim.get("mode", 4) != 4:
                raise _Unsupported(f"primitive mode {prim.get('mode')}")
            if prim.get("extensions"):
                raise _Unsupported(f"primitive extensions {list(prim['extensions'])}")
            attrs = prim["attributes"]
            p, _ = accessor(attrs["POSITION"])
            if "indices" in prim:
                idx, _ = accessor(prim["indices"])
                f = idx.reshape(-1, 3).astype(np.int64)
            else:
                f = np.arange(len(p), dtype=np.int64).reshape(-1, 3)
            if len(f) == 0:
                continue
            if f.min() < 0 or f.max() >= len(p):
                raise ValueError("triangle index out of range")
            v = p.astype(np.float64) @ m[:3, :3].T + m[:3, 3]
            if np.linalg.det(m[:3, :3]) < 0:
                f = f[:, ::-1]
            mat = doc["materials"][prim["material"]] if "material" in prim else {}
            pbr = mat.get("pbrMetallicRoughness", {})
            factor = np.asarray(pbr.get("baseColorFactor", [1, 1, 1, 1]), np.float64)[:3]
            tinfo = pbr.get("baseColorTexture")
            uv: np.ndarray | None = None
            vc: np.ndarray | None = None
            tex: np.ndarray | None = None
            if tinfo is not None and f"TEXCOORD_{tinfo.get('texCoord', 0)}" in attrs:
                src = doc["textures"][tinfo["index"]].get("source")
                if src is None:
                    raise _Unsupported("texture without a PNG/JPEG source")
                tex = image(int(src))
                if np.any(factor != 1.0):
                    tex = np.round(tex * factor).clip(0, 255).astype(np.uint8)
                raw_uv, norm = accessor(attrs[f"TEXCOORD_{tinfo.get('texCoord', 0)}"])
                uv = (
                    raw_uv.astype(np.float32)
                    if raw_uv.dtype == np.float32
                    else _to_unit_float(raw_uv, norm).astype(np.float32)
                )
                color = tex.reshape(-1, 3).mean(0).round().astype(np.uint8)
            elif "COLOR_0" in attrs:
                raw, norm = accessor(attrs["COLOR_0"])
                vc = _colors_uint8(_to_unit_float(raw, norm)[:, :3] * factor)
                color = (
                    vc.mean(0).round().astype(np.uint8)
                    if len(vc)
                    else _colors_uint8(factor[None])[0]
                )
            else:
                color = _colors_uint8(factor[None])[0]
            material = Material(color=color, texture=tex, name=str(mat.get("name", "")))
            parts.append(_Part(vertices=v, faces=f, material=material, uv=uv, vc=vc))
    return parts


def _color_array(value: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 from trimesh vertex colours given as uint8/uint16 or float 0..1 arrays."""
    a = np.asarray(value)
    if a.dtype == np.uint8:
        return a[:, :3].copy()
    if a.dtype == np.uint16:
        return np.round(a[:, :3].astype(np.float64) / 257.0).astype(np.uint8)
    return _colors_uint8(a.astype(np.float64))


def _parts_trimesh(path: Path) -> list[_Part]:
    """Triangles of any glb trimesh can read (Draco, external files, ...)."""
    import trimesh
    from PIL import Image

    loaded: Any = trimesh.load(str(path), force="scene", process=False)
    parts: list[_Part] = []
    for node in loaded.graph.nodes_geometry:
        transform, geom_name = loaded.graph[node]
        mesh = loaded.geometry[geom_name]
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue
        m = np.asarray(transform, np.float64)
        v = np.asarray(mesh.vertices, np.float64) @ m[:3, :3].T + m[:3, 3]
        f = np.asarray(mesh.faces, np.int64)
        if np.linalg.det(m[:3, :3]) < 0:
            f = f[:, ::-1]
        vis: Any = mesh.visual
        uv: np.ndarray | None = None
        vc: np.ndarray | None = None
        tex: np.ndarray | None = None
        factor = np.ones(3)
        name = ""
        if isinstance(vis, trimesh.visual.texture.TextureVisuals):
            mat = vis.material
            name = str(getattr(mat, "name", "") or "")
            fac = getattr(mat, "baseColorFactor", None)
            if fac is None:
                fac = getattr(mat, "diffuse", None)
            if fac is not None:
                fac = np.asarray(fac).reshape(-1)[:3]
                factor = fac / 255.0 if fac.dtype.kind in "ui" else fac.astype(np.float64)
            img = getattr(mat, "baseColorTexture", None)
            if img is None:
                img = getattr(mat, "image", None)
            if img is not None and getattr(vis, "uv", None) is not None:
                pil = img if isinstance(img, Image.Image) else Image.fromarray(np.asarray(img))
                tex = np.asarray(pil.convert("RGB"), np.uint8)
                if np.any(factor != 1.0):
                    tex = np.round(tex * factor).clip(0, 255).astype(np.uint8)
                uv = np.asarray(vis.uv, np.float64).copy()
                uv[:, 1] = 1.0 - uv[:, 1]  # trimesh flips v to OpenGL; back to glTF's v down
                uv = uv.astype(np.float32)
            attrs = getattr(vis, "vertex_attributes", {}) or {}
            if tex is None and "color" in attrs and len(attrs["color"]) == len(v):
                vc = _colors_uint8(_color_array(attrs["color"]) / 255.0 * factor)
        elif vis.kind == "vertex":
            vc = _color_array(vis.vertex_colors)
        elif vis.kind == "face":
            fc = _color_array(vis.face_colors)
            v, f = v[f.reshape(-1)], np.arange(3 * len(f)).reshape(-1, 3)  # one colour per face
            vc = np.repeat(fc, 3, axis=0)
        if tex is not None:
            color = tex.reshape(-1, 3).mean(0).round().astype(np.uint8)
        elif vc is not None and len(vc):
            color = vc.mean(0).round().astype(np.uint8)
        else:
            color = _colors_uint8(factor[None])[0]
        parts.append(_Part(v, f, Material(color=color, texture=tex, name=name), uv, vc))
    return parts


def _read_glb(path: Path, up: Literal["y", "z"], *, reader: str = "auto") -> _MeshData:
    """All triangle meshes of a glb's scene graph, transforms applied, concatenated.

    ``reader="auto"`` uses the exact native reader and falls back to trimesh for features it
    does not handle (compressed geometry, external files, ...).
    """
    try:
        data = path.read_bytes()
    except OSError as e:
        raise SimViewError(f"cannot read {path}: {e}") from None
    parts: list[_Part] | None = None
    native_error: Exception | None = None
    if reader in ("auto", "native"):
        try:
            parts = _parts_native(data)
        except _Unsupported as e:
            log.debug("%s: native glb reader: %s; using trimesh", path, e)
        except (
            ValueError,
            KeyError,
            IndexError,
            TypeError,
            struct.error,
            UnicodeDecodeError,
            OSError,
        ) as e:
            native_error = e
    if parts is None and native_error is None:
        try:
            parts = _parts_trimesh(path)
        except Exception as e:  # trimesh raises many types on garbage
            native_error = e
    if parts is None:
        err = native_error
        raise SimViewError(
            f"cannot read {path}: not a valid glTF binary ({type(err).__name__}: {err})"
        ) from None
    if not parts:
        raise SimViewError(f"{path}: the glb holds no triangles")
    return _concat(parts, up)


def _concat(parts: list[_Part], up: Literal["y", "z"]) -> _MeshData:
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    vertices = np.concatenate([p.vertices for p in parts])
    if up == "z":
        vertices = vertices @ _UP_Z_TO_Y.T
    faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=False)])
    fmat = np.concatenate([np.full(len(p.faces), i, np.int32) for i, p in enumerate(parts)])
    uvs = None
    if any(p.uv is not None for p in parts):
        uvs = np.concatenate(
            [
                p.uv if p.uv is not None else np.zeros((len(p.vertices), 2), np.float32)
                for p in parts
            ]
        ).astype(np.float32)
    vcs = None
    if any(p.vc is not None for p in parts):
        vcs = np.concatenate(
            [
                p.vc
                if p.vc is not None
                else np.broadcast_to(p.material.color, (len(p.vertices), 3))
                for p in parts
            ]
        ).astype(np.uint8)
    return _MeshData(
        vertices=vertices.astype(np.float32),
        faces=faces.astype(np.int32),
        face_material=fmat,
        materials=[p.material for p in parts],
        uvs=uvs,
        vertex_colors=vcs,
    )


def _sample_nearest(tex: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 texels at glTF UVs (v down), nearest, repeat wrapping (as the renderer)."""
    th, tw = tex.shape[:2]
    u = np.mod(uv[:, 0], 1.0)
    v = np.mod(uv[:, 1], 1.0)
    col = np.minimum((u * tw).astype(np.int64), tw - 1)
    row = np.minimum((v * th).astype(np.int64), th - 1)
    return tex[row, col, :3]


def face_colors(mesh: _MeshData) -> np.ndarray:
    """(F,) int64 packed 0xRRGGBB colour of each triangle of a semantic mesh.

    Textured triangles: the texel at the centroid UV (nearest). Vertex-coloured triangles: the
    colour shared by at least two vertices, else the first vertex's. Otherwise the material colour.
    """
    nf = len(mesh.faces)
    rgb = np.zeros((nf, 3), np.uint8)
    rgb[:] = np.stack([m.color for m in mesh.materials])[mesh.face_material]
    textured = np.array([m.texture is not None for m in mesh.materials])
    tsel = textured[mesh.face_material]
    if tsel.any() and mesh.uvs is not None:
        for mi in np.nonzero(textured)[0]:
            sel = np.nonzero(mesh.face_material == mi)[0]
            tex = mesh.materials[int(mi)].texture
            assert tex is not None
            cuv = mesh.uvs[mesh.faces[sel]].astype(np.float64).mean(axis=1)
            rgb[sel] = _sample_nearest(tex, cuv)
    if mesh.vertex_colors is not None:
        vsel = np.nonzero(~tsel)[0]
        vc = mesh.vertex_colors.astype(np.int64)
        packed = (vc[:, 0] << 16) | (vc[:, 1] << 8) | vc[:, 2]
        c = packed[mesh.faces[vsel]]  # (n, 3)
        pick = np.where((c[:, 1] == c[:, 2]) & (c[:, 0] != c[:, 1]), c[:, 1], c[:, 0])
        out = (rgb[:, 0].astype(np.int64) << 16) | (rgb[:, 1].astype(np.int64) << 8) | rgb[:, 2]
        out[vsel] = pick
        return out
    return (rgb[:, 0].astype(np.int64) << 16) | (rgb[:, 1].astype(np.int64) << 8) | rgb[:, 2]


def _centroids(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    return vertices[faces].astype(np.float64).mean(axis=1)


def load_scene(path: str | os.PathLike[str], *, up: Literal["y", "z"] = "y") -> Scene:
    """Load an HM3D-layout scene.

    Args:
        path: a directory holding exactly one ``NAME.semantic.txt`` (with ``NAME.semantic.glb``
            and optionally ``NAME.glb``), or the path of any of the three files.
        up: the files' up axis; ``"z"`` rotates z-up meshes (real HM3D) into SimView's y-up.

    Returns:
        The :class:`Scene`. Triangles and appearance come from ``NAME.glb`` (or, when it is
        absent, from the semantic mesh's own colours); per-triangle ids from the semantic mesh,
        paired by index when both meshes have the same triangles, else by nearest triangle
        centroid. A colour not in the txt maps to id 0. Instances of the txt that own no triangle
        are left out of ``scene.instances`` (they have no bounds) and listed in
        ``scene.meta["empty_instances"]``.

    Raises:
        SimViewError: missing or unreadable files, a bad annotation file.
    """
    files = find_scene_files(path)
    entries = parse_semantic_txt(files.semantic_txt)
    sem = _read_glb(files.semantic_glb, up)
    app = _read_glb(files.glb, up) if files.glb is not None else sem

    color_to_id: dict[int, int] = {}
    for e in entries:
        key = int(e.color, 16)
        if key in color_to_id:
            log.warning(
                "%s: colour %s used by ids %d and %d; keeping %d",
                files.semantic_txt,
                e.color,
                color_to_id[key],
                e.id,
                color_to_id[key],
            )
            continue
        color_to_id[key] = e.id
    fcol = face_colors(sem)
    keys = np.array(sorted(color_to_id), np.int64)
    vals = np.array([color_to_id[int(k)] for k in keys], np.int32)
    pos = np.searchsorted(keys, fcol) if len(keys) else np.zeros(len(fcol), np.int64)
    pos = np.minimum(pos, max(len(keys) - 1, 0))
    known = (keys[pos] == fcol) if len(keys) else np.zeros(len(fcol), bool)
    sem_ids = np.where(known, vals[pos] if len(vals) else 0, 0).astype(np.int32)
    n_unknown = int((~known & (fcol != 0)).sum())
    if n_unknown:
        log.info(
            "%s: %d triangles have colours not in the txt (id 0)", files.semantic_glb, n_unknown
        )

    pairing = "index"
    if app is sem:
        face_instance = sem_ids
    else:
        ca, cs = _centroids(app.vertices, app.faces), None
        same = len(app.faces) == len(sem.faces)
        if same:
            cs = _centroids(sem.vertices, sem.faces)
            extent = float(np.ptp(app.vertices, axis=0).max()) or 1.0
            same = bool(np.abs(ca - cs).max() <= 1e-5 * extent + 1e-6)
        if same:
            face_instance = sem_ids
        else:
            from scipy.spatial import cKDTree

            pairing = "nearest"
            cs = _centroids(sem.vertices, sem.faces) if cs is None else cs
            _, nearest = cKDTree(cs).query(ca, k=1)
            face_instance = sem_ids[nearest]
            log.info(
                "%s: semantic mesh differs from the appearance mesh; ids by nearest centroid",
                files.name,
            )

    geo = instance_geometry(app.vertices, app.faces, face_instance)
    instances: dict[int, Instance] = {}
    empty: list[int] = []
    for e in sorted(entries, key=lambda e: e.id):
        if e.id not in geo:
            empty.append(e.id)
            continue
        lo, hi, cen = geo[e.id]
        instances[e.id] = Instance(
            id=e.id,
            category=e.category,
            region=e.region,
            color=e.color,
            bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
            bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
            centroid=(float(cen[0]), float(cen[1]), float(cen[2])),
        )
    if empty:
        log.info("%s: %d annotated instances own no triangles", files.name, len(empty))
    return Scene(
        name=files.name,
        vertices=app.vertices,
        faces=app.faces,
        face_instance=face_instance.astype(np.int32),
        instances=instances,
        face_material=app.face_material.astype(np.int32),
        materials=app.materials,
        uvs=app.uvs,
        vertex_colors=app.vertex_colors,
        meta={
            "source": str(files.semantic_txt.parent),
            "semantic_pairing": pairing,
            "empty_instances": empty,
            "unknown_color_faces": n_unknown,
            "appearance": "glb" if files.glb is not None else "semantic",
        },
    )


# --------------------------------------------------------------------------- writing

_FLOAT, _UINT, _UBYTE = 5126, 5125, 5121
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_NEAREST, _REPEAT = 9728, 10497


class _GlbWriter:
    """Minimal deterministic glTF 2.0 binary writer (one buffer, numpy accessors)."""

    def __init__(self) -> None:
        self.bin = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []
        self.images: list[dict[str, Any]] = []
        self._image_index: dict[str, int] = {}

    def _view(self, data: bytes, target: int | None) -> int:
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.bin.extend(data)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(
        self,
        arr: np.ndarray,
        kind: str,
        *,
        normalized: bool = False,
        bounds: bool = False,
        target: int = _ARRAY_BUFFER,
    ) -> int:
        ctype = {
            np.dtype(np.float32): _FLOAT,
            np.dtype(np.uint32): _UINT,
            np.dtype(np.uint8): _UBYTE,
        }[arr.dtype]
        a = np.ascontiguousarray(arr)
        acc: dict[str, Any] = {
            "bufferView": self._view(a.astype(a.dtype.newbyteorder("<")).tobytes(), target),
            "componentType": ctype,
            "count": int(a.shape[0]),
            "type": kind,
        }
        if normalized:
            acc["normalized"] = True
        if bounds:
            flat = a.reshape(len(a), -1)
            acc["min"] = [float(x) for x in flat.min(0)]
            acc["max"] = [float(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def image(self, tex: np.ndarray) -> int:
        """Index of a PNG image of ``tex`` (identical textures share one image)."""
        from PIL import Image

        rgb = np.ascontiguousarray(tex[..., :3], dtype=np.uint8)
        key = hashlib.sha1(repr(rgb.shape).encode() + rgb.tobytes()).hexdigest()
        if key not in self._image_index:
            buf = io.BytesIO()
            Image.fromarray(rgb, "RGB").save(buf, format="PNG", compress_level=6)
            view = self._view(buf.getvalue(), None)
            self.images.append({"bufferView": view, "mimeType": "image/png"})
            self._image_index[key] = len(self.images) - 1
        return self._image_index[key]

    def to_bytes(self, doc: dict[str, Any]) -> bytes:
        doc = dict(doc)
        doc["accessors"] = self.accessors
        doc["bufferViews"] = self.views
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        doc["buffers"] = [{"byteLength": len(self.bin)}]
        if self.images:
            doc["images"] = self.images
        js = json.dumps(doc, separators=(",", ":"), sort_keys=True).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(self.bin)
        out = bytearray(struct.pack("<4sII", b"glTF", 2, total))
        out += struct.pack("<I4s", len(js), b"JSON") + js
        out += struct.pack("<I4s", len(self.bin), b"BIN\0") + bytes(self.bin)
        return bytes(out)


def _rgba(rgb: np.ndarray) -> np.ndarray:
    return np.concatenate([rgb.astype(np.uint8), np.full((len(rgb), 1), 255, np.uint8)], axis=1)


def _groups(scene: Scene, order: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """Per used material (in index order): (material, used vertex ids, (n, 3) local indices).

    ``order`` sorts the faces by material (stable); the local numbering (used vertices in
    ascending order, per material) is the canonical vertex order of the written files.
    """
    fm = scene.face_material[order]
    mats, starts = np.unique(fm, return_index=True)
    ends = np.append(starts[1:], len(fm))
    out = []
    for mi, s, e in zip(mats, starts, ends, strict=True):
        used, inv = np.unique(scene.faces[order[s:e]].reshape(-1), return_inverse=True)
        out.append((int(mi), used, inv.reshape(-1, 3)))
    return out


def _appearance_glb(scene: Scene, order: np.ndarray) -> bytes:
    w = _GlbWriter()
    prims: list[dict[str, Any]] = []
    mats: list[dict[str, Any]] = []
    textures: list[dict[str, Any]] = []
    for mi, used, inv in _groups(scene, order):
        mat = scene.materials[mi]
        attrs = {
            "POSITION": w.accessor(scene.vertices[used].astype(np.float32), "VEC3", bounds=True)
        }
        pbr: dict[str, Any] = {"metallicFactor": 0.0, "roughnessFactor": 1.0}
        if mat.texture is not None:
            if scene.uvs is None:
                raise ValueError(f"material {mi} has a texture but the scene has no uvs")
            attrs["TEXCOORD_0"] = w.accessor(scene.uvs[used].astype(np.float32), "VEC2")
            textures.append({"sampler": 0, "source": w.image(mat.texture)})
            pbr["baseColorTexture"] = {"index": len(textures) - 1}
            pbr["baseColorFactor"] = [1.0, 1.0, 1.0, 1.0]
        elif scene.vertex_colors is not None:
            attrs["COLOR_0"] = w.accessor(_rgba(scene.vertex_colors[used]), "VEC4", normalized=True)
            pbr["baseColorFactor"] = [1.0, 1.0, 1.0, 1.0]
        else:
            c = np.asarray(mat.color, np.uint8).reshape(3)
            pbr["baseColorFactor"] = [float(x) / 255.0 for x in c] + [1.0]
        idx = w.accessor(inv.reshape(-1).astype(np.uint32), "SCALAR", target=_ELEMENT_ARRAY_BUFFER)
        mats.append({"name": mat.name, "pbrMetallicRoughness": pbr, "doubleSided": True})
        prims.append({"attributes": attrs, "indices": idx, "material": len(mats) - 1, "mode": 4})
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "simview"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": scene.name}],
        "meshes": [{"name": scene.name, "primitives": prims}],
        "materials": mats,
    }
    if textures:
        doc["textures"] = textures
        doc["samplers"] = [
            {"magFilter": _NEAREST, "minFilter": _NEAREST, "wrapS": _REPEAT, "wrapT": _REPEAT}
        ]
    return w.to_bytes(doc)


def _semantic_glb(scene: Scene, order: np.ndarray) -> bytes:
    ids = scene.face_instance[order].astype(np.int64)
    present = np.unique(ids)
    missing = [int(i) for i in present if i > 0 and int(i) not in scene.instances]
    if missing:
        raise ValueError(f"face ids without an Instance record: {missing[:10]}")
    lut_ids = np.array([0] + sorted(scene.instances), np.int64)
    lut_rgb = np.zeros((len(lut_ids), 3), np.uint8)
    for k, iid in enumerate(lut_ids[1:], start=1):
        c = scene.instances[int(iid)].color
        lut_rgb[k] = (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))
    # one vertex per (vertex, instance) pair so colours never bleed across instances
    # in the canonical vertex numbering of the appearance file, so rewrites are byte-identical
    groups = _groups(scene, order)
    offsets = np.cumsum([0] + [len(u) for _, u, _ in groups])
    canon_to_vertex = np.concatenate([u for _, u, _ in groups])
    vid = np.concatenate([inv + o for (_, _, inv), o in zip(groups, offsets, strict=False)])
    key = (vid.astype(np.int64) << 32) | np.repeat(ids, 3).reshape(-1, 3)
    uniq, inv = np.unique(key.reshape(-1), return_inverse=True)
    pos = scene.vertices[canon_to_vertex[uniq >> 32]].astype(np.float32)
    col = lut_rgb[np.searchsorted(lut_ids, uniq & 0xFFFFFFFF)]
    w = _GlbWriter()
    attrs = {
        "POSITION": w.accessor(pos, "VEC3", bounds=True),
        "COLOR_0": w.accessor(_rgba(col), "VEC4", normalized=True),
    }
    idx = w.accessor(inv.astype(np.uint32), "SCALAR", target=_ELEMENT_ARRAY_BUFFER)
    doc = {
        "asset": {"version": "2.0", "generator": "simview"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": f"{scene.name}.semantic"}],
        "meshes": [
            {
                "name": f"{scene.name}.semantic",
                "primitives": [{"attributes": attrs, "indices": idx, "mode": 4}],
            }
        ],
    }
    return w.to_bytes(doc)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to a temp file next to ``path``, then rename it over ``path``."""
    _atomic_write(path, data)


def write_scene(scene: Scene, out_dir: str | os.PathLike[str]) -> Path:
    """Write ``NAME.glb``, ``NAME.semantic.glb`` and ``NAME.semantic.txt`` into ``out_dir``.

    The appearance glb has one primitive per used material (glTF image + UVs for textured
    materials, ``COLOR_0`` when the scene has vertex colours, else the base colour factor); the
    semantic glb holds the same triangles in the same order with vertex colours = ``Instance.color``
    (id 0 black). Each file is written atomically; the same scene gives byte-identical files.

    Args:
        scene: the scene; ``scene.name`` becomes NAME.
        out_dir: directory, created if missing.

    Returns:
        ``out_dir`` as a :class:`Path`.

    Raises:
        SimViewError: the scene name cannot be a file name, or instance colours clash.
        ValueError: the scene is inconsistent (face ids without an Instance, textures without uvs).
    """
    name = scene.name
    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise SimViewError(f"scene name {name!r} cannot be used as a file name")
    colors: dict[str, int] = {}
    for iid, ins in scene.instances.items():
        if not _HEX.match(ins.color) or ins.color == "000000":
            raise SimViewError(
                f"instance {iid}: colour {ins.color!r} is not RRGGBB hex (000000 is reserved)"
            )
        c = ins.color.upper()
        if c in colors:
            raise SimViewError(f"instances {colors[c]} and {iid} share the colour {c}")
        colors[c] = iid
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SimViewError(f"cannot create output directory {out}: {e}") from None
    order = np.argsort(scene.face_material, kind="stable")
    entries = [
        SemanticEntry(id=i, color=ins.color.upper(), category=ins.category, region=ins.region)
        for i, ins in sorted(scene.instances.items())
    ]
    app = _appearance_glb(scene, order)
    sem = _semantic_glb(scene, order)
    txt = format_semantic_txt(entries).encode("utf-8")
    atomic_write(out / f"{name}.glb", app)
    atomic_write(out / f"{name}{_SUFFIX_SEM}", sem)
    atomic_write(out / f"{name}{_SUFFIX_TXT}", txt)
    log.info("wrote scene %s (%d triangles) to %s", name, len(scene.faces), out)
    return out


# --------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class SceneSummary:
    """What ``simview scene info`` prints.

    Attributes:
        triangles: number of triangles.
        vertices: number of vertices.
        materials: number of materials; ``textured`` of them carry a texture.
        textured: number of textured materials.
        bounds_min: (3,) lower corner in metres.
        bounds_max: (3,) upper corner in metres.
        floor_area_m2: horizontal (x-z projected) area of the ``floor`` instances' triangles
            facing up, in m².
        instances_per_category: category → number of instances.
        unknown_triangles: triangles with instance id 0.
    """

    triangles: int
    vertices: int
    materials: int
    textured: int
    bounds_min: tuple[float, float, float]
    bounds_max: tuple[float, float, float]
    floor_area_m2: float
    instances_per_category: dict[str, int]
    unknown_triangles: int


def floor_area(scene: Scene, category: str = "floor") -> float:
    """Horizontal area in m² of the up-facing triangles of ``category`` instances.

    Each triangle counts with its area projected on the x-z plane, so a box-shaped floor slab
    counts its top once (its bottom faces down, its sides project to nothing).
    """
    ids = scene.ids_of([category])
    if not ids:
        return 0.0
    sel = np.isin(scene.face_instance, np.array(ids, np.int32))
    tri = scene.vertices[scene.faces[sel]].astype(np.float64)
    ny = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 1] * 0.5
    return float(ny[ny > 0].sum())


def summarize_scene(scene: Scene) -> SceneSummary:
    """Counts, bounds and floor area of a scene (see :class:`SceneSummary`)."""
    lo, hi = scene.bounds
    per_cat: dict[str, int] = {}
    for ins in scene.instances.values():
        per_cat[ins.category] = per_cat.get(ins.category, 0) + 1
    return SceneSummary(
        triangles=len(scene.faces),
        vertices=len(scene.vertices),
        materials=len(scene.materials),
        textured=sum(m.texture is not None for m in scene.materials),
        bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
        bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
        floor_area_m2=floor_area(scene),
        instances_per_category=per_cat,
        unknown_triangles=int((scene.face_instance == 0).sum()),
    )
