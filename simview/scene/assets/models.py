"""Furniture models out of a library zip: OBJ + MTL + textures -> :class:`ModelMesh`, cached.

Placement follows Sweet Home 3D: the catalog's ``modelRotation`` is applied to the OBJ, then its
bounding box is scaled to ``width x height x depth`` (cm -> m) and moved so that the footprint is
centred on the origin and the bottom rests on y = 0, front towards +z. (The piece's elevation,
yaw and position are applied by whoever places it.) Textures are reduced to at most
:data:`MAX_TEXTURE` pixels a side. Each model is converted once and kept in
``<cache>/<library>-<N>-<digest>.npz``; the digest covers the converter version, the catalog
entry and the library file's size, so a changed library converts again.
"""

from __future__ import annotations

import hashlib
import logging
import posixpath
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.io import atomic_path
from simview.scene.assets.catalog import CatalogEntry
from simview.scene.assets.obj import MtlMaterial, ObjError, parse_mtl, parse_obj

log = logging.getLogger(__name__)

#: Bump when the conversion changes (invalidates cached models).
CONVERTER_VERSION = "2"
#: Largest texture side in pixels after conversion.
MAX_TEXTURE = 256
#: Materials more transparent than this (MTL ``d``) are left out: glass the ray caster cannot
#: see through.
MIN_OPACITY = 0.3
#: Largest OBJ file read (bytes) and most triangles kept per model.
MAX_OBJ_BYTES = 64 * 1024 * 1024
MAX_TRIANGLES = 400_000


_DEFAULT_MTL = MtlMaterial("", (0.8, 0.8, 0.8), 1.0, None)


class ModelError(ValueError):
    """A model cannot be converted (missing or corrupt OBJ, MTL or texture)."""


@dataclass(frozen=True)
class ModelMesh:
    """One converted furniture model in its own frame (metres, y up, front +z, on y = 0).

    Attributes:
        vertices: (V, 3) float32 positions.
        uvs: (V, 2) float32 texture coordinates (glTF convention: v down from the top row).
        faces: (F, 3) int32 indices.
        face_material: (F,) int32 index into ``colors`` / ``textures``.
        colors: (M, 3) uint8 base colour per material.
        textures: per material an (H, W, 3) uint8 image or None.
        material_names: per material its MTL name.
    """

    vertices: np.ndarray
    uvs: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    colors: np.ndarray
    textures: tuple[np.ndarray | None, ...]
    material_names: tuple[str, ...]

    @property
    def triangle_count(self) -> int:
        """Number of triangles."""
        return int(len(self.faces))


def normalized_vertices(points: np.ndarray, entry: CatalogEntry) -> np.ndarray:
    """Sweet Home 3D's normalisation: rotate, scale the box to the catalog size, rest on y = 0.

    Args:
        points: (N, 3) model-file positions.
        entry: the catalog entry (``model_rotation``, ``width``/``height``/``depth`` in cm).

    Returns:
        (N, 3) float64 positions in metres, footprint centred on x = z = 0, bottom at y = 0.
    """
    rot = np.asarray(entry.model_rotation, np.float64).reshape(3, 3)
    p = np.asarray(points, np.float64) @ rot.T
    lo, hi = p.min(0), p.max(0)
    ext = np.where(hi - lo > 1e-9, hi - lo, 1.0)
    size = np.array([entry.width, entry.height, entry.depth]) / 100.0
    p = (p - lo) / ext * size
    p[:, 0] -= size[0] / 2
    p[:, 2] -= size[2] / 2
    return p


def convert_model(zf: zipfile.ZipFile, entry: CatalogEntry) -> ModelMesh:
    """Read and normalise one model from an open library zip.

    Raises:
        ModelError: the OBJ is missing, too large or corrupt, an MTL or texture it names is
            missing or corrupt, or nothing opaque is left.
    """
    obj = _read(zf, entry.model, MAX_OBJ_BYTES)
    try:
        mesh = parse_obj(obj.decode("utf-8", errors="replace"))
    except ObjError as e:
        raise ModelError(f"{entry.model}: {e}") from None
    if len(mesh.faces) > MAX_TRIANGLES:
        raise ModelError(f"{entry.model}: {len(mesh.faces)} triangles (most {MAX_TRIANGLES})")
    base = posixpath.dirname(entry.model)
    mtl: dict[str, MtlMaterial] = {}
    for lib in mesh.mtllibs:
        text = _read(zf, posixpath.join(base, lib), MAX_OBJ_BYTES).decode("utf-8", "replace")
        mtl.update(parse_mtl(text))
    colors: list[tuple[int, int, int]] = []
    textures: list[np.ndarray | None] = []
    keep_mat: list[bool] = []
    images: dict[str, np.ndarray] = {}
    for name in mesh.material_names:
        m = mtl.get(name, _DEFAULT_MTL)
        r, g, b = (int(round(c * 255)) for c in m.kd)
        colors.append((r, g, b))
        keep_mat.append(m.opacity >= MIN_OPACITY)
        tex_name = m.texture
        if tex_name is None:
            textures.append(None)
            continue
        path = _texture_path(zf, base, tex_name)
        if path is None:  # a path on the artist's own disk: Sweet Home 3D shows the colour
            textures.append(None)
            continue
        if path not in images:
            images[path] = _texture(zf, path)
        textures.append(images[path])
    keep = np.asarray(keep_mat, bool)[mesh.face_material]
    if not keep.any():
        raise ModelError(f"{entry.model}: no opaque faces")
    faces = mesh.faces[keep]
    used = np.unique(faces)
    remap = np.full(len(mesh.positions), -1, np.int64)
    remap[used] = np.arange(len(used))
    verts = normalized_vertices(mesh.positions[used], entry)
    uvs = mesh.uvs[used].copy()
    uvs[:, 1] = 1.0 - uvs[:, 1]
    return ModelMesh(
        vertices=verts.astype(np.float32),
        uvs=uvs.astype(np.float32),
        faces=remap[faces].astype(np.int32),
        face_material=mesh.face_material[keep].astype(np.int32),
        colors=np.asarray(colors, np.uint8).reshape(-1, 3),
        textures=tuple(textures),
        material_names=mesh.material_names,
    )


def _texture_path(zf: zipfile.ZipFile, base: str, name: str) -> str | None:
    """A ``map_Kd`` file inside the zip: as written, or its file name beside the model.

    None for an absolute path (of the artist's disk) that is not in the zip either way.
    """
    name = name.replace("\\", "/")
    path = posixpath.normpath(posixpath.join(base, name))
    names = zf.namelist()
    if path in names:
        return path
    beside = posixpath.join(base, posixpath.basename(name))
    if beside in names:
        return beside
    if name.startswith("/") or re.match(r"[A-Za-z]:/", name):
        return None
    return path


def _read(zf: zipfile.ZipFile, name: str, limit: int) -> bytes:
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise ModelError(f"{name} is missing from the library") from None
    if info.file_size > limit:
        raise ModelError(f"{name} is larger than {limit} bytes")
    try:
        return zf.read(info)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as e:
        raise ModelError(f"{name} cannot be read: {e}") from None


def _texture(zf: zipfile.ZipFile, path: str) -> np.ndarray:
    data = _read(zf, path, MAX_OBJ_BYTES)
    try:
        rgb = open_rgb(data, what="texture", name=path)
    except SimViewError as e:
        raise ModelError(str(e)) from None
    h, w = rgb.shape[:2]
    if max(h, w) > MAX_TEXTURE:
        s = MAX_TEXTURE / max(h, w)
        size = (max(1, round(w * s)), max(1, round(h * s)))
        rgb = np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BILINEAR))
    return np.ascontiguousarray(rgb, np.uint8)


def cache_file(cache_dir: Path, entry: CatalogEntry, library_size: int) -> Path:
    """Where a converted model is kept."""
    h = hashlib.sha256(repr((CONVERTER_VERSION, entry, library_size)).encode()).hexdigest()
    return cache_dir / f"{entry.key}-{h[:16]}.npz"


def save_model(path: Path, model: ModelMesh) -> None:
    """Write a converted model (atomically)."""
    arrays: dict[str, np.ndarray] = {
        "vertices": model.vertices,
        "uvs": model.uvs,
        "faces": model.faces,
        "face_material": model.face_material,
        "colors": model.colors,
        "material_names": np.asarray(model.material_names, dtype=str),
    }
    for i, t in enumerate(model.textures):
        if t is not None:
            arrays[f"texture_{i}"] = t
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)  # type: ignore[arg-type]


def load_model(path: Path) -> ModelMesh | None:
    """A cached model, or None when the file is missing or unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            n = len(z["colors"])
            return ModelMesh(
                vertices=z["vertices"],
                uvs=z["uvs"],
                faces=z["faces"],
                face_material=z["face_material"],
                colors=z["colors"],
                textures=tuple(
                    z[f"texture_{i}"] if f"texture_{i}" in z.files else None for i in range(n)
                ),
                material_names=tuple(str(s) for s in z["material_names"]),
            )
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
        return None


def model_for(library: Path, entry: CatalogEntry, cache_dir: Path) -> ModelMesh:
    """The converted model of an entry: from the cache, or converted now and cached.

    Raises:
        ModelError: the model cannot be converted.
    """
    path = cache_file(cache_dir, entry, library.stat().st_size)
    got = load_model(path) if path.exists() else None
    if got is not None:
        return got
    try:
        with zipfile.ZipFile(library) as zf:
            model = convert_model(zf, entry)
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ModelError(f"{library.name}: {e}") from None
    save_model(path, model)
    for old in cache_dir.glob(f"{entry.key}-*.npz"):  # conversions of an older version
        if old != path:
            old.unlink(missing_ok=True)
    return model
