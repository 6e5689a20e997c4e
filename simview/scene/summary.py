"""Counts, bounds and floor area of a scene (what ``simview scene info`` prints)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simview.scene.types import Scene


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
