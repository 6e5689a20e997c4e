"""Ray casting a :class:`~simview.scene.types.Scene` with Embree (embreex).

Back end choice (numbers in docs/benchmarks.md): embreex needs no system library and casts
about 4 Mrays/s on one core here; open3d's RaycastingScene is faster on two cores but
``import open3d`` needs the Debian package libusb-1.0-0, so it is not the default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simview.render.camera import Camera, Pose, quat_to_matrix
from simview.scene.types import Scene

#: Default light direction (world, towards the light) for Lambert shading.
LIGHT_DIR = np.array([0.35, 0.85, 0.4]) / np.linalg.norm([0.35, 0.85, 0.4])


@dataclass
class Hits:
    """Result of a batch of rays.

    Attributes:
        t: (N,) float32 distance along each unit ray (inf = no hit).
        face: (N,) int32 triangle index (-1 = no hit).
        bary: (N, 2) float32 Embree (u, v): weights of the triangle's 2nd and 3rd vertex.
    """

    t: np.ndarray
    face: np.ndarray
    bary: np.ndarray


@dataclass
class Frame:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8 colour.
        depth: (H, W) float32 z-depth in metres along the optical axis (inf = no hit).
        instance: (H, W) int32 instance id (0 = background or unknown).
        face: (H, W) int32 triangle index (-1 = no hit).
    """

    rgb: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    face: np.ndarray


class Renderer:
    """Ray tracer for one scene: RGB (textures or vertex colours, Lambert + ambient), depth, ids.

    Args:
        scene: the semantic map to render.
        shading: apply Lambert + ambient shading (two-sided) to the albedo.
        ambient: ambient fraction in [0, 1] when shading.
    """

    def __init__(self, scene: Scene, *, shading: bool = True, ambient: float = 0.45) -> None:
        from embreex import rtcore_scene as rtcs
        from embreex.mesh_construction import TriangleMesh

        self.scene = scene
        self.shading = shading
        self.ambient = float(ambient)
        self._emb = rtcs.EmbreeScene()
        verts = np.ascontiguousarray(scene.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(scene.faces, dtype=np.int32)
        TriangleMesh(self._emb, verts, faces)
        tri = scene.vertices[scene.faces].astype(np.float64)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        self._face_normal = n.astype(np.float32)
        # Shade factor per face (two-sided Lambert with one directional light).
        lam = np.abs(n @ LIGHT_DIR)
        self._face_shade = (self.ambient + (1.0 - self.ambient) * lam).astype(np.float32)
        self._face_instance = scene.face_instance.astype(np.int32)
        self._mat_color = np.stack([m.color for m in scene.materials]).astype(np.uint8) if scene.materials else np.zeros((1, 3), np.uint8)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """Cast rays.

        Args:
            origins: (N, 3) ray origins in metres.
            directions: (N, 3) unit directions.

        Returns:
            :class:`Hits` with t measured in metres along each (unit) ray.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        if len(o) != len(d) and len(o) != 1:
            raise ValueError("origins and directions must have the same length")
        if len(o) == 1 and len(d) > 1:
            o = np.ascontiguousarray(np.broadcast_to(o, d.shape))
        r = self._emb.run(o, d, output=1)
        face = r["primID"].astype(np.int32)
        t = r["tfar"].astype(np.float32)
        t[face < 0] = np.inf
        bary = np.stack([r["u"], r["v"]], axis=1).astype(np.float32)
        return Hits(t=t, face=face, bary=bary)

    def cast_camera(self, cam: Camera, pose: Pose) -> tuple[Hits, np.ndarray]:
        """Cast one ray per pixel.

        Returns:
            (hits over H*W pixels in row-major order, (H*W,) float32 cosine between each ray and
            the optical axis, which turns ray distance into z-depth).
        """
        dirs_cam = cam.ray_directions().reshape(-1, 3)
        rot = quat_to_matrix(pose.rotation).astype(np.float32)
        dirs = dirs_cam @ rot.T
        hits = self.cast(np.asarray(pose.position, np.float32)[None, :], dirs)
        return hits, -dirs_cam[:, 2]

    def albedo(self, hits: Hits) -> np.ndarray:
        """(N, 3) uint8 surface colour at each hit (black where nothing was hit)."""
        sc = self.scene
        n = len(hits.face)
        out = np.zeros((n, 3), np.uint8)
        hit = np.nonzero(hits.face >= 0)[0]
        if len(hit) == 0:
            return out
        f = hits.face[hit]
        mat = sc.face_material[f]
        out[hit] = self._mat_color[mat]
        w1, w2 = hits.bary[hit, 0:1], hits.bary[hit, 1:2]
        w0 = 1.0 - w1 - w2
        tri = sc.faces[f]
        textured = np.array([m.texture is not None for m in sc.materials], dtype=bool)
        if sc.uvs is not None and textured.any():
            tsel = textured[mat]
            if tsel.any():
                idx = np.nonzero(tsel)[0]
                tf = tri[idx]
                uv = (
                    w0[idx] * sc.uvs[tf[:, 0]] + w1[idx] * sc.uvs[tf[:, 1]] + w2[idx] * sc.uvs[tf[:, 2]]
                )
                m_idx = mat[idx]
                order = np.argsort(m_idx, kind="stable")
                ms, starts = np.unique(m_idx[order], return_index=True)
                ends = np.append(starts[1:], len(order))
                for m, s, e in zip(ms, starts, ends, strict=True):
                    sel = order[s:e]
                    tex = sc.materials[int(m)].texture
                    assert tex is not None
                    th, tw = tex.shape[:2]
                    u = np.mod(uv[sel, 0], 1.0)
                    v = np.mod(uv[sel, 1], 1.0)
                    col = np.minimum((u * tw).astype(np.int64), tw - 1)
                    row = np.minimum((v * th).astype(np.int64), th - 1)
                    out[hit[idx[sel]]] = tex[row, col, :3]
        if sc.vertex_colors is not None:
            vsel = ~textured[mat]
            if vsel.any():
                idx = np.nonzero(vsel)[0]
                tf = tri[idx]
                vc = sc.vertex_colors.astype(np.float32)
                c = w0[idx] * vc[tf[:, 0]] + w1[idx] * vc[tf[:, 1]] + w2[idx] * vc[tf[:, 2]]
                out[hit[idx]] = np.clip(c + 0.5, 0, 255).astype(np.uint8)
        return out

    def render(self, cam: Camera, pose: Pose) -> Frame:
        """Ray-trace one frame.

        Returns:
            Frame with rgb (H, W, 3) uint8, depth (H, W) float32 z-depth in metres (inf = no hit),
            instance (H, W) int32 (0 = background), face (H, W) int32 (-1 = no hit).
        """
        hits, cos = self.cast_camera(cam, pose)
        h, w = cam.height, cam.width
        rgb = self.albedo(hits)
        if self.shading:
            hit = hits.face >= 0
            shade = self._face_shade[hits.face[hit]]
            rgb[hit] = np.clip(rgb[hit].astype(np.float32) * shade[:, None] + 0.5, 0, 255).astype(np.uint8)
        inst = np.zeros(len(hits.face), np.int32)
        hit = hits.face >= 0
        inst[hit] = self._face_instance[hits.face[hit]]
        depth = hits.t * cos
        return Frame(
            rgb=rgb.reshape(h, w, 3),
            depth=depth.reshape(h, w).astype(np.float32),
            instance=inst.reshape(h, w),
            face=hits.face.reshape(h, w),
        )

    def render_ids(self, cam: Camera, pose: Pose) -> np.ndarray:
        """(H, W) int32 instance ids only (no colour work)."""
        hits, _ = self.cast_camera(cam, pose)
        inst = np.zeros(len(hits.face), np.int32)
        hit = hits.face >= 0
        inst[hit] = self._face_instance[hits.face[hit]]
        return inst.reshape(cam.height, cam.width)
