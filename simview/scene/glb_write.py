"""Writing glTF binaries: a small deterministic glTF 2.0 writer (same scene, same bytes).

``appearance_glb`` writes one primitive per used material (glTF image + UVs for textured
materials, ``COLOR_0`` for vertex colours, else the base colour factor); ``semantic_glb`` writes
the same triangles in the same order coloured by instance.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
from typing import Any

import numpy as np
from PIL import Image

from simview.scene.types import Scene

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


def appearance_glb(scene: Scene, order: np.ndarray) -> bytes:
    """The appearance glb of ``scene`` with its faces in ``order`` (one primitive per material)."""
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


def semantic_glb(scene: Scene, order: np.ndarray) -> bytes:
    """The semantic glb: the same triangles as :func:`appearance_glb`, coloured by instance."""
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
