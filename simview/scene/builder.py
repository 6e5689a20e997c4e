"""Build a :class:`~simview.scene.types.Scene` from boxes and other primitives.

Used by the procedural home generator and by tests that need small scenes. Every primitive
belongs to one instance id and one material; UVs are planar per face, scaled in metres so a
texture repeats every ``uv_scale`` metres.
"""

from __future__ import annotations

import numpy as np

from simview.scene.types import Instance, Material, Scene, instance_geometry

# Unit cube faces: (normal axis, sign) → 4 corners in CCW order seen from outside.
_CUBE_FACES = [
    (np.array([1, 0, 0]), [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)]),
    (np.array([-1, 0, 0]), [(-1, -1, 1), (-1, 1, 1), (-1, 1, -1), (-1, -1, -1)]),
    (np.array([0, 1, 0]), [(-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1)]),
    (np.array([0, -1, 0]), [(-1, -1, 1), (-1, -1, -1), (1, -1, -1), (1, -1, 1)]),
    (np.array([0, 0, 1]), [(1, -1, 1), (1, 1, 1), (-1, 1, 1), (-1, -1, 1)]),
    (np.array([0, 0, -1]), [(-1, -1, -1), (-1, 1, -1), (1, 1, -1), (1, -1, -1)]),
]


class MeshBuilder:
    """Accumulates triangles with instance ids, materials and UVs.

    Example:
        >>> b = MeshBuilder("tiny")
        >>> wood = b.add_material(Material(np.array([150, 100, 60], np.uint8)))
        >>> cid = b.add_instance("chair", region=0)
        >>> b.add_box((0, 0.45, -2), (0.5, 0.9, 0.5), cid, wood)
        >>> scene = b.build()
    """

    def __init__(self, name: str) -> None:
        self.name = name
        self._verts: list[np.ndarray] = []
        self._uvs: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._inst: list[np.ndarray] = []
        self._mat: list[np.ndarray] = []
        self._n = 0
        self.materials: list[Material] = []
        self.categories: dict[int, tuple[str, int]] = {}
        self._next_id = 1

    def add_material(self, material: Material) -> int:
        """Register a material; returns its index."""
        self.materials.append(material)
        return len(self.materials) - 1

    def add_instance(self, category: str, region: int = -1, instance_id: int | None = None) -> int:
        """Register an instance; returns its id (sequential from 1 unless given)."""
        iid = self._next_id if instance_id is None else int(instance_id)
        if iid <= 0 or iid in self.categories:
            raise ValueError(f"instance id {iid} is not positive or already used")
        self.categories[iid] = (category, region)
        self._next_id = max(self._next_id, iid + 1)
        return iid

    def add_triangles(
        self,
        verts: np.ndarray,
        faces: np.ndarray,
        uvs: np.ndarray,
        instance_id: int,
        material: int | np.ndarray,
    ) -> None:
        """Append raw triangles: verts (N, 3), faces (M, 3) local indices, uvs (N, 2).

        ``material`` is one material index, or (M,) indices, one per face.
        """
        self._verts.append(np.asarray(verts, np.float32))
        self._uvs.append(np.asarray(uvs, np.float32))
        self._faces.append(np.asarray(faces, np.int32) + self._n)
        m = len(faces)
        self._inst.append(np.full(m, instance_id, np.int32))
        if isinstance(material, np.ndarray):
            if material.shape != (m,):
                raise ValueError("per-face materials must be (M,)")
            self._mat.append(material.astype(np.int32))
        else:
            self._mat.append(np.full(m, material, np.int32))
        self._n += len(verts)

    def add_box(
        self,
        center: tuple[float, float, float] | np.ndarray,
        size: tuple[float, float, float] | np.ndarray,
        instance_id: int,
        material: int,
        *,
        uv_scale: float = 1.0,
        yaw_deg: float = 0.0,
        skip: tuple[str, ...] = (),
    ) -> None:
        """Axis-aligned (then yawed about +y) box; ``skip`` drops faces ('+x', '-y', ...)."""
        c = np.asarray(center, np.float64)
        half = np.asarray(size, np.float64) / 2.0
        a = np.radians(yaw_deg)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        names = ["+x", "-x", "+y", "-y", "+z", "-z"]
        for name, (normal, corners) in zip(names, _CUBE_FACES, strict=True):
            if name in skip:
                continue
            local = np.array(corners, np.float64) * half
            # planar UVs on the two axes spanning the face, in metres / uv_scale
            axes = [i for i in range(3) if normal[i] == 0]
            uv = local[:, axes] / uv_scale
            uv = uv - uv.min(0)
            verts = local @ rot.T + c
            self.add_triangles(verts, np.array([[0, 1, 2], [0, 2, 3]]), uv, instance_id, material)

    def add_cylinder(
        self,
        center: tuple[float, float, float] | np.ndarray,
        radius: float,
        height: float,
        instance_id: int,
        material: int,
        *,
        segments: int = 16,
        uv_scale: float = 1.0,
        radius_top: float | None = None,
        caps: bool = True,
    ) -> None:
        """Vertical (tapered) cylinder centred at ``center`` (its mid-height)."""
        c = np.asarray(center, np.float64)
        rt = radius if radius_top is None else radius_top
        ang = np.linspace(0, 2 * np.pi, segments + 1)
        y0, y1 = c[1] - height / 2, c[1] + height / 2
        verts, uvs, faces = [], [], []
        circ = 2 * np.pi * max(radius, rt)
        for i, t in enumerate(ang):
            verts.append((c[0] + radius * np.cos(t), y0, c[2] + radius * np.sin(t)))
            verts.append((c[0] + rt * np.cos(t), y1, c[2] + rt * np.sin(t)))
            uvs.append((i / segments * circ / uv_scale, 0.0))
            uvs.append((i / segments * circ / uv_scale, height / uv_scale))
        for i in range(segments):
            a, b, d, e = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
            faces += [(a, d, b), (b, d, e)]
        if caps:
            base = len(verts)
            verts += [(c[0], y0, c[2]), (c[0], y1, c[2])]
            uvs += [(0.0, 0.0), (0.0, 0.0)]
            for i in range(segments):
                faces.append((base, 2 * i + 2, 2 * i))
                faces.append((base + 1, 2 * i + 1, 2 * i + 3))
        self.add_triangles(np.array(verts), np.array(faces), np.array(uvs), instance_id, material)

    def add_sphere(
        self,
        center: tuple[float, float, float] | np.ndarray,
        radius: float | tuple[float, float, float],
        instance_id: int,
        material: int,
        *,
        rings: int = 8,
        segments: int = 12,
        uv_scale: float = 1.0,
    ) -> None:
        """UV sphere (or ellipsoid when ``radius`` is three numbers)."""
        c = np.asarray(center, np.float64)
        r = np.broadcast_to(np.asarray(radius, np.float64), (3,))
        verts, uvs, faces = [], [], []
        for i in range(rings + 1):
            phi = np.pi * i / rings
            for j in range(segments + 1):
                th = 2 * np.pi * j / segments
                d = np.array([np.sin(phi) * np.cos(th), np.cos(phi), np.sin(phi) * np.sin(th)])
                verts.append(c + r * d)
                uvs.append(
                    (
                        j / segments * 2 * np.pi * r[0] / uv_scale,
                        i / rings * np.pi * r[1] / uv_scale,
                    )
                )
        w = segments + 1
        for i in range(rings):
            for j in range(segments):
                a, b = i * w + j, (i + 1) * w + j
                faces += [(a, a + 1, b), (a + 1, b + 1, b)]
        self.add_triangles(np.array(verts), np.array(faces), np.array(uvs), instance_id, material)

    def add_quad(
        self,
        corners: np.ndarray,
        instance_id: int,
        material: int,
        *,
        uvs: np.ndarray | None = None,
        uv_scale: float = 1.0,
    ) -> None:
        """Planar quad from (4, 3) corners in order; ``uvs`` (4, 2) default to metres / uv_scale.

        Default UVs: u runs along corner 0 → 1, v along corner 0 → 3, so a texture's rows
        follow the 0 → 3 edge (pass explicit ``uvs`` to map one image exactly once).
        """
        c = np.asarray(corners, np.float64).reshape(4, 3)
        if uvs is None:
            eu, ev = c[1] - c[0], c[3] - c[0]
            lu, lv = np.linalg.norm(eu), np.linalg.norm(ev)
            uvs = np.array([(0, 0), (lu, 0), (lu, lv), (0, lv)], np.float64) / uv_scale
        self.add_triangles(
            c, np.array([[0, 1, 2], [0, 2, 3]]), np.asarray(uvs), instance_id, material
        )

    def add_tube(
        self,
        p0: tuple[float, float, float] | np.ndarray,
        p1: tuple[float, float, float] | np.ndarray,
        r0: float,
        r1: float,
        instance_id: int,
        material: int,
        *,
        segments: int = 12,
        uv_scale: float = 1.0,
        caps: bool = True,
    ) -> None:
        """Cylinder or cone along any axis from ``p0`` (radius ``r0``) to ``p1`` (radius ``r1``)."""
        a, b = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length <= 0:
            raise ValueError("tube end points coincide")
        w = axis / length
        helper = np.array([1.0, 0, 0]) if abs(w[0]) < 0.9 else np.array([0, 0, 1.0])
        u = np.cross(w, helper)
        u /= np.linalg.norm(u)
        v = np.cross(w, u)
        ang = np.linspace(0, 2 * np.pi, segments + 1)
        ring = np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v  # (S+1, 3)
        verts = np.empty((2 * (segments + 1), 3))
        verts[0::2] = a + r0 * ring
        verts[1::2] = b + r1 * ring
        circ = 2 * np.pi * max(r0, r1)
        uv = np.zeros((2 * (segments + 1), 2))
        uv[0::2, 0] = uv[1::2, 0] = ang / (2 * np.pi) * circ / uv_scale
        uv[1::2, 1] = length / uv_scale
        i = np.arange(segments)
        faces = np.concatenate(
            [
                np.stack([2 * i, 2 * i + 2, 2 * i + 1], 1),
                np.stack([2 * i + 1, 2 * i + 2, 2 * i + 3], 1),
            ]
        )
        if caps:
            base = len(verts)
            verts = np.concatenate([verts, a[None], b[None]])
            uv = np.concatenate([uv, np.zeros((2, 2))])
            faces = np.concatenate(
                [
                    faces,
                    np.stack([np.full(segments, base), 2 * i + 2, 2 * i], 1),
                    np.stack([np.full(segments, base + 1), 2 * i + 1, 2 * i + 3], 1),
                ]
            )
        self.add_triangles(verts, faces, uv, instance_id, material)

    def add_builder(
        self, other: MeshBuilder, instance_id: int, *, matrix: np.ndarray | None = None
    ) -> None:
        """Append all triangles of ``other`` under one instance id, moved by a (4, 4) matrix.

        Material indices are copied as they are (``other`` must use this builder's materials);
        ``other``'s instances are ignored.
        """
        if not other._faces:
            return
        verts = np.concatenate(other._verts).astype(np.float64)
        if matrix is not None:
            m = np.asarray(matrix, np.float64)
            verts = verts @ m[:3, :3].T + m[:3, 3]
        faces = np.concatenate(other._faces)
        self._verts.append(verts.astype(np.float32))
        self._uvs.append(np.concatenate(other._uvs))
        self._faces.append(faces + self._n)
        self._inst.append(np.full(len(faces), instance_id, np.int32))
        self._mat.append(np.concatenate(other._mat))
        self._n += len(verts)

    def vertex_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,) lower and upper corners of everything added so far (metres)."""
        if not self._verts:
            raise ValueError("no triangles were added")
        v = np.concatenate(self._verts)
        return v.min(0).astype(np.float64), v.max(0).astype(np.float64)

    @property
    def triangle_count(self) -> int:
        """Number of triangles added so far."""
        return int(sum(len(f) for f in self._faces))

    def build(self) -> Scene:
        """The accumulated :class:`Scene` with instance bounds and centroids."""
        if not self._faces:
            raise ValueError("no triangles were added")
        verts = np.concatenate(self._verts)
        faces = np.concatenate(self._faces)
        inst = np.concatenate(self._inst)
        geo = instance_geometry(verts, faces, inst)
        instances: dict[int, Instance] = {}
        for iid, (cat, region) in sorted(self.categories.items()):
            if iid not in geo:
                continue
            lo, hi, cen = geo[iid]
            instances[iid] = Instance(
                id=iid,
                category=cat,
                region=region,
                color=instance_color(iid),
                bounds_min=(float(lo[0]), float(lo[1]), float(lo[2])),
                bounds_max=(float(hi[0]), float(hi[1]), float(hi[2])),
                centroid=(float(cen[0]), float(cen[1]), float(cen[2])),
            )
        return Scene(
            name=self.name,
            vertices=verts,
            faces=faces,
            face_instance=inst,
            instances=instances,
            face_material=np.concatenate(self._mat),
            materials=list(self.materials),
            uvs=np.concatenate(self._uvs),
        )


def instance_color(instance_id: int) -> str:
    """A distinct, deterministic ``RRGGBB`` colour for an instance id (never black)."""
    # Spread ids over the 24-bit cube with a multiplicative hash; 0x000000 is reserved.
    h = (int(instance_id) * 2654435761) & 0xFFFFFF
    if h == 0:
        h = 0x010101
    return f"{h:06X}"
