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

This module finds, loads and writes whole scenes; the parts live beside it:
:mod:`simview.scene.semantic_txt` (the annotation file), :mod:`simview.scene.glb_read`,
:mod:`simview.scene.glb_write` and :mod:`simview.scene.summary` (``simview scene info``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from simview.errors import SimViewError
from simview.io import atomic_write
from simview.scene.assets.attribution import ATTRIBUTION_FILE, Credit, attribution_text
from simview.scene.glb_read import face_colors, read_glb
from simview.scene.glb_write import appearance_glb, semantic_glb
from simview.scene.semantic_txt import (
    HEADER,
    HEX_COLOR,
    SemanticEntry,
    format_semantic_txt,
    parse_semantic_txt,
)
from simview.scene.summary import SceneSummary, floor_area, summarize_scene
from simview.scene.types import Instance, Scene, instance_geometry

__all__ = [
    "HEADER",
    "SceneFiles",
    "SceneSummary",
    "SemanticEntry",
    "find_scene_files",
    "floor_area",
    "format_semantic_txt",
    "load_scene",
    "parse_semantic_txt",
    "summarize_scene",
    "write_scene",
]

log = logging.getLogger(__name__)

_SUFFIX_TXT = ".semantic.txt"
_SUFFIX_SEM = ".semantic.glb"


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
    sem = read_glb(files.semantic_glb, up)
    app = read_glb(files.glb, up) if files.glb is not None else sem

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
    coloured = fcol != 0
    n_unknown = int((~known & coloured).sum())
    if n_unknown and entries and not bool((known & coloured).any()):
        raise SimViewError(
            f"{files.semantic_glb}: none of its {int(coloured.sum())} coloured triangles has a "
            f"colour listed in {files.semantic_txt.name}; the two files do not belong together "
            "(or the colours are not sRGB hex as HM3D writes them)"
        )
    if n_unknown:
        log.warning(
            "%s: %d of %d triangles have colours not in %s (read as id 0, background)",
            files.semantic_glb,
            n_unknown,
            len(fcol),
            files.semantic_txt.name,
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


def write_scene(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    *,
    extra_files: Mapping[str, bytes | str] | None = None,
) -> Path:
    """Write ``NAME.glb``, ``NAME.semantic.glb`` and ``NAME.semantic.txt`` into ``out_dir``.

    A scene furnished from the furniture libraries (``scene.meta["attribution"]``) also gets
    ``ATTRIBUTION.txt`` (model, catalog id, creator, library, license per model used), and each
    of ``extra_files`` (file name -> content) is written beside them.

    The appearance glb has one primitive per used material (glTF image + UVs for textured
    materials, ``COLOR_0`` when the scene has vertex colours, else the base colour factor); the
    semantic glb holds the same triangles in the same order with vertex colours = ``Instance.color``
    (id 0 black). Each file is written atomically; the same scene gives byte-identical files.

    Args:
        scene: the scene; ``scene.name`` becomes NAME.
        out_dir: directory, created if missing.
        extra_files: more files to write beside them (file name -> bytes or text).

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
        if not HEX_COLOR.match(ins.color) or ins.color == "000000":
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
    app = appearance_glb(scene, order)
    sem = semantic_glb(scene, order)
    txt = format_semantic_txt(entries).encode("utf-8")
    atomic_write(out / f"{name}.glb", app)
    atomic_write(out / f"{name}{_SUFFIX_SEM}", sem)
    atomic_write(out / f"{name}{_SUFFIX_TXT}", txt)
    extras = dict(extra_files or {})
    credits = scene.meta.get("attribution")
    if isinstance(credits, list) and credits:
        extras.setdefault(ATTRIBUTION_FILE, attribution_text([Credit(**c) for c in credits]))
    for fname, content in sorted(extras.items()):
        if not fname or "/" in fname or "\\" in fname or fname.startswith("."):
            raise SimViewError(f"extra scene file name {fname!r} cannot be used")
        atomic_write(out / fname, content)
    log.info("wrote scene %s (%d triangles) to %s", name, len(scene.faces), out)
    return out
