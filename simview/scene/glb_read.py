"""Reading glTF binaries (``.glb``) into concatenated triangles with their appearance.

A native reader handles self-contained glbs (SimView's writer and plain exporters) exactly;
trimesh reads the rest (Draco compression, external files, ...). ``face_colors`` gives each
triangle of a semantic mesh its instance colour.
"""

from __future__ import annotations

import json
import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from PIL import Image

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.scene.types import Material

log = logging.getLogger(__name__)


@dataclass
class MeshData:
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
            image_cache[i] = open_rgb(buf, what="glb texture", exif_transpose=False)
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
    import trimesh  # slow to import; only needed for glbs the native reader cannot read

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


def read_glb(path: Path, up: Literal["y", "z"], *, reader: str = "auto") -> MeshData:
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


def _concat(parts: list[_Part], up: Literal["y", "z"]) -> MeshData:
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
    return MeshData(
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


def face_colors(mesh: MeshData) -> np.ndarray:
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
