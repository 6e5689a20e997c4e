"""The 3D semantic map: an instance-segmented triangle mesh with appearance.

Coordinates: right-handed, metres, y up (habitat's convention).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Categories that are structure, not objects; skipped by observation by default.
STRUCTURAL = ("wall", "floor", "ceiling", "door")
#: The six InstanceImageNav goal categories.
GOAL_CATEGORIES = ("bed", "chair", "couch", "tv", "toilet", "plant")


@dataclass(frozen=True)
class Instance:
    """One object instance of the semantic map.

    Attributes:
        id: instance id (> 0; 0 means unknown / background).
        category: category name, e.g. ``"chair"``.
        region: region (room) id from the annotation file; -1 when unknown.
        color: instance colour in the semantic mesh, ``"RRGGBB"`` upper-case hex.
        bounds_min: (3,) axis-aligned lower corner in metres.
        bounds_max: (3,) axis-aligned upper corner in metres.
        centroid: (3,) area-weighted centroid of the instance's triangles in metres.
    """

    id: int
    category: str
    region: int
    color: str
    bounds_min: tuple[float, float, float]
    bounds_max: tuple[float, float, float]
    centroid: tuple[float, float, float]


@dataclass
class Material:
    """Appearance of a group of triangles.

    Attributes:
        color: (3,) uint8 base colour (used where there is no texture and no vertex colour).
        texture: optional (H, W, 3) uint8 image sampled at the per-vertex UVs.
        name: material name (informational).
    """

    color: np.ndarray
    texture: np.ndarray | None = None
    name: str = ""


@dataclass
class Scene:
    """Triangle mesh with per-triangle instance ids and appearance.

    Attributes:
        name: scene name (file stem, e.g. ``"home-0000"``).
        vertices: (V, 3) float32 positions in metres, y up.
        faces: (F, 3) int32 vertex indices.
        face_instance: (F,) int32 instance id per triangle (0 = unknown).
        instances: instance id → :class:`Instance` (ids present in the annotation file).
        face_material: (F,) int32 index into ``materials``.
        materials: appearance groups.
        uvs: optional (V, 2) float32 texture coordinates (glTF convention: v down from the top row).
        vertex_colors: optional (V, 3) uint8 colours; used for materials without a texture.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    face_instance: np.ndarray
    instances: dict[int, Instance]
    face_material: np.ndarray
    materials: list[Material]
    uvs: np.ndarray | None = None
    vertex_colors: np.ndarray | None = None
    meta: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Check shapes and dtypes at the entry point."""
        v, f = self.vertices, self.faces
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices must be (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"faces must be (F, 3), got {f.shape}")
        if self.face_instance.shape != (len(f),):
            raise ValueError("face_instance must be (F,)")
        if self.face_material.shape != (len(f),):
            raise ValueError("face_material must be (F,)")
        if self.uvs is not None and self.uvs.shape != (len(v), 2):
            raise ValueError("uvs must be (V, 2)")
        if self.vertex_colors is not None and self.vertex_colors.shape != (len(v), 3):
            raise ValueError("vertex_colors must be (V, 3)")

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) lower and upper corners of the whole mesh in metres."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def ids_of(self, categories: tuple[str, ...] | list[str]) -> list[int]:
        """Sorted ids of instances whose category is in ``categories``."""
        cats = set(categories)
        return sorted(i for i, ins in self.instances.items() if ins.category in cats)

    def category_of(self, instance_id: int) -> str:
        """Category of an instance id (``"unknown"`` for 0 or an id not in the map)."""
        ins = self.instances.get(int(instance_id))
        return ins.category if ins is not None else "unknown"


def instance_geometry(
    vertices: np.ndarray, faces: np.ndarray, face_instance: np.ndarray
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Bounds and area-weighted centroid per instance id.

    Args:
        vertices: (V, 3) float positions.
        faces: (F, 3) int indices.
        face_instance: (F,) int instance ids.

    Returns:
        id → (bounds_min (3,), bounds_max (3,), centroid (3,)), for every id > 0 present.
    """
    tri = vertices[faces].astype(np.float64)  # (F, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cen = tri.mean(axis=1)
    out: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    order = np.argsort(face_instance, kind="stable")
    ids, starts = np.unique(face_instance[order], return_index=True)
    ends = np.append(starts[1:], len(order))
    for iid, s, e in zip(ids, starts, ends, strict=True):
        if iid <= 0:
            continue
        sel = order[s:e]
        pts = tri[sel].reshape(-1, 3)
        w = area[sel]
        c = (cen[sel] * w[:, None]).sum(0) / w.sum() if w.sum() > 0 else cen[sel].mean(0)
        out[int(iid)] = (pts.min(0), pts.max(0), c)
    return out
