"""Ray casting a :class:`~simview.scene.types.Scene` with Embree.

Back end choice (numbers in docs/benchmarks.md): Embree 4, the library embreex bundles, called
directly from compiled loops (:mod:`simview.render.embree`; 0.66x embreex's primary-cast time on
the default home); embreex's own binding where that library cannot be loaded (``tracer=``).
Both need no system library; open3d's RaycastingScene is faster on two cores but ``import
open3d`` needs the Debian package libusb-1.0-0, so it is not the default.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from simview.errors import SimViewError
from simview.render import embree
from simview.render.camera import Camera, Pose, quat_to_matrix
from simview.render.lighting import (
    LIGHTING_MODES,
    ROOM_AMBIENT,
    PhotoVariation,
    PointLight,
    ceiling_lights,
    light_shade,
)
from simview.render.shading import SHADOW_STRIDE, AlbedoTables, LightTables, shade_rooms
from simview.scene.types import Scene

log = logging.getLogger(__name__)

#: Ray-query back ends of :class:`Renderer` (``tracer=``).
TRACERS = ("embree", "embreex")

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


@dataclass
class Traced:
    """One frame's rays, cast but not yet coloured (:meth:`Renderer.trace`).

    Attributes:
        hits: the hits over H*W pixels, row-major.
        origin: (3,) float32 camera centre.
        directions: (H*W, 3) float32 world ray directions.
        depth: (H, W) float32 z-depth in metres (inf = no hit).
        instance: (H, W) int32 instance id (0 = background or unknown).
        face: (H, W) int32 triangle index (-1 = no hit).
    """

    hits: Hits
    origin: np.ndarray
    directions: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    face: np.ndarray


class Renderer:
    """Ray tracer for one scene: RGB (textures or vertex colours, lit), depth, instance ids.

    Colour lookups go through per-face tables built once (material colour, texture slot,
    the three vertices' UVs or colours), each padded with one trailing "miss" row so a face
    index of -1 reads background values without masking; all textures live in one flat texel
    array. A whole frame therefore costs a few gathers on top of the ray cast.

    Lighting only changes the RGB image; depth, instance ids and faces are the same in every
    mode. Modes (:data:`~simview.render.lighting.LIGHTING_MODES`):

    - ``"directional"``: two-sided Lambert with one fixed directional light plus ambient;
    - ``"rooms"``: ceiling point lights with shadow rays plus ambient
      (:mod:`simview.render.lighting`), coloured by the compiled pass of
      :mod:`simview.render.shading` (shadow rays at anchor pixels every ``shadow_stride``);
    - ``"none"``: albedo only.

    Args:
        scene: the semantic map to render.
        lighting: one of the modes above.
        shading: False forces ``lighting="none"`` (albedo only).
        ambient: ambient term in [0, 1]; default 0.45 (directional) or
            :data:`~simview.render.lighting.ROOM_AMBIENT` (rooms).
        lights: the lights of ``"rooms"``; default
            :func:`~simview.render.lighting.ceiling_lights` of the scene.
        photo: per-frame exposure and white-balance variation, applied (in lit modes) to frames
            rendered with a ``seed``; None (default) for none.
        shadow_stride: anchor spacing of the ``"rooms"`` shadow rays in pixels
            (:mod:`simview.render.shading`; 1 traces every pixel's own).
        tracer: ``"embree"`` (default): Embree called directly from compiled loops
            (:mod:`simview.render.embree`), or embreex's binding where that library is not
            available; ``"embreex"``: embreex's binding always (the attribute ``tracer`` says
            which one runs).
    """

    def __init__(
        self,
        scene: Scene,
        *,
        lighting: str = "directional",
        shading: bool = True,
        ambient: float | None = None,
        lights: Sequence[PointLight] | None = None,
        photo: PhotoVariation | None = None,
        shadow_stride: int = SHADOW_STRIDE,
        tracer: str = "embree",
    ) -> None:
        if lighting not in LIGHTING_MODES:
            raise SimViewError(
                f"lighting must be one of {', '.join(LIGHTING_MODES)}, got {lighting!r}"
            )
        self.scene = scene
        self.lighting = lighting if shading else "none"
        self.shading = self.lighting != "none"
        if ambient is None:
            ambient = ROOM_AMBIENT if self.lighting == "rooms" else 0.45
        self.ambient = float(ambient)
        self.photo = photo
        if not (isinstance(shadow_stride, int) and shadow_stride >= 1):
            raise SimViewError(f"shadow stride must be an integer >= 1, got {shadow_stride!r}")
        self.shadow_stride = shadow_stride
        if tracer not in TRACERS:
            raise SimViewError(f"tracer must be one of {', '.join(TRACERS)}, got {tracer!r}")
        verts = np.ascontiguousarray(scene.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(scene.faces, dtype=np.int32)
        self._tracer: embree.Tracer | None = None
        self._emb: rtcs.EmbreeScene | None = None
        if tracer == "embree" and embree.available():
            try:
                self._tracer = embree.Tracer(verts, faces)
            except RuntimeError as e:  # e.g. a mesh Embree refuses: embreex's own handling
                log.warning("Embree called directly refused this scene (%s); using embreex", e)
        if self._tracer is None:
            # robust=False: Embree's default traversal, 0.79x the robust mode's time here; on
            # the default home 1.3e-4 of primary hits land on another face, all but 3.4e-8 of
            # the same instance, and no hit turns into a miss or back (bench/shading.py)
            self._emb = rtcs.EmbreeScene(robust=False)
            TriangleMesh(self._emb, verts, faces)
        self.tracer = "embree" if self._tracer is not None else "embreex"
        nf = len(faces)
        tri = scene.vertices[scene.faces].astype(np.float64)
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        self._face_normal = n.astype(np.float32)
        # Shade factor per face (two-sided Lambert with one directional light); miss row 0.
        lam = np.abs(n @ LIGHT_DIR)
        self._face_shade = np.append(self.ambient + (1.0 - self.ambient) * lam, 0.0).astype(
            np.float32
        )
        # the same in 8.8 fixed point: rgb * shade == (rgb * s16 + 128) >> 8 to within 1 level
        self._face_shade16 = np.round(self._face_shade * 256.0).astype(np.uint16)
        self._face_instance = np.append(scene.face_instance.astype(np.int32), np.int32(0))
        mats = scene.materials
        mat_color = (
            np.stack([m.color for m in mats]).astype(np.uint8)
            if mats
            else np.zeros((1, 3), np.uint8)
        )
        fm = scene.face_material
        self._face_color = np.concatenate([mat_color[fm], np.zeros((1, 3), np.uint8)])
        # Kind per face: 0 flat material colour (and misses), 1 textured, 2 vertex colours.
        textured = np.array([m.texture is not None for m in mats], dtype=bool)
        kind = np.zeros(nf + 1, np.uint8)
        if scene.uvs is not None and textured.any():
            kind[:nf][textured[fm]] = 1
        if scene.vertex_colors is not None:
            kind[:nf][(kind[:nf] == 0)] = 2
        self._face_kind = kind
        # Textured faces: [u0, v0, u1-u0, v1-v0, u2-u0, v2-v0, width, height] (float32) and
        # the offset of their texture in one flat texel array (uint32 RGBA, row-major).
        self._has_tex = bool((kind == 1).any())
        if self._has_tex:
            assert scene.uvs is not None
            base = np.zeros(len(mats), np.int64)
            size = np.ones((len(mats), 2), np.float32)
            chunks, off = [], 0
            for i, m in enumerate(mats):
                if m.texture is None:
                    continue
                t = np.ascontiguousarray(m.texture[..., :3], dtype=np.uint8)
                rgba = np.concatenate([t, np.full(t.shape[:2] + (1,), 255, np.uint8)], axis=2)
                base[i], size[i] = off, (t.shape[1], t.shape[0])
                chunks.append(rgba.reshape(-1).view(np.uint32))
                off += t.shape[0] * t.shape[1]
            self._texels = np.concatenate(chunks)
            uv = scene.uvs[scene.faces].astype(np.float32)  # (F, 3, 2)
            tab = np.zeros((nf + 1, 8), np.float32)
            tab[:nf, 0:2] = uv[:, 0]
            tab[:nf, 2:4] = uv[:, 1] - uv[:, 0]
            tab[:nf, 4:6] = uv[:, 2] - uv[:, 0]
            tab[:nf, 6:8] = size[fm]
            self._tex_tab = tab
            self._tex_base = np.append(base[fm], 0)
            self._tex_w = np.append(size[fm, 0].astype(np.int64), 1)
        self._has_vc = bool((kind == 2).any())
        if self._has_vc:
            assert scene.vertex_colors is not None
            vc = scene.vertex_colors[scene.faces].astype(np.float32)  # (F, 3, 3)
            vtab = np.zeros((nf + 1, 9), np.float32)
            vtab[:nf, 0:3] = vc[:, 0]
            vtab[:nf, 3:6] = vc[:, 1] - vc[:, 0]
            vtab[:nf, 6:9] = vc[:, 2] - vc[:, 0]
            self._vc_tab = vtab
        self._rays: dict[Camera, tuple[np.ndarray, np.ndarray]] = {}
        self.lights: tuple[PointLight, ...] = ()
        if self.lighting == "rooms":
            self.lights = tuple(
                lights if lights is not None else ceiling_lights(scene, self.cast_distances)
            )
            self._light_tables = LightTables(self.lights)
            tex = self._has_tex
            self._albedo_tables = AlbedoTables(
                self._face_color,
                self._face_kind,
                self._tex_tab if tex else None,
                self._tex_base if tex else None,
                self._tex_w if tex else None,
                self._texels if tex else None,
                self._vc_tab if self._has_vc else None,
            )

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """Cast rays.

        Args:
            origins: (N, 3) ray origins in metres (or (1, 3), shared by all rays).
            directions: (N, 3) unit directions.

        Returns:
            :class:`Hits` with t measured in metres along each (unit) ray.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        if len(o) != len(d) and len(o) != 1:
            raise ValueError("origins and directions must have the same length")
        if self._tracer is not None:
            face, t, bary = self._tracer.intersect(o, d)
            return Hits(t=t, face=face, bary=bary)
        assert self._emb is not None
        if len(o) == 1 and len(d) > 1:
            o = np.ascontiguousarray(np.broadcast_to(o, d.shape))
        r = self._emb.run(o, d, output=1)
        face = r["primID"].astype(np.int32, copy=False)
        t = r["tfar"].astype(np.float32, copy=False)
        t[face < 0] = np.inf
        bary = np.stack([r["u"], r["v"]], axis=1).astype(np.float32, copy=False)
        return Hits(t=t, face=face, bary=bary)

    def cast_distances(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) hit distances of rays (inf = miss)."""
        return self.cast(origins, directions).t

    def occluded(
        self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray
    ) -> np.ndarray:
        """(N,) bool: does anything lie on each ray within its distance (Embree occlusion query)."""
        o = np.ascontiguousarray(origins, dtype=np.float32).reshape(-1, 3)
        d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)
        far = np.ascontiguousarray(distances, dtype=np.float32).reshape(-1)
        if not len(o):
            return np.zeros(0, bool)
        if len(o) != len(d) and len(o) != 1 or len(far) != len(d):
            raise ValueError("origins, directions and distances must have the same length")
        if self._tracer is not None:
            return self._tracer.occluded(o, d, far)
        assert self._emb is not None
        if len(o) == 1 and len(d) > 1:
            o = np.ascontiguousarray(np.broadcast_to(o, d.shape))
        return np.asarray(self._emb.run(o, d, dists=far, query="OCCLUDED")) != -1

    def _camera_rays(self, cam: Camera) -> tuple[np.ndarray, np.ndarray]:
        """Cached (H*W, 3) camera-frame ray directions and (H*W,) cosines to the optical axis."""
        got = self._rays.get(cam)
        if got is None:
            d = np.ascontiguousarray(cam.ray_directions().reshape(-1, 3))
            got = (d, np.ascontiguousarray(-d[:, 2]))
            if len(self._rays) > 8:
                self._rays.clear()
            self._rays[cam] = got
        return got

    def _world_rays(self, cam: Camera, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """(H*W, 3) world ray directions and (H*W,) cosines to the optical axis."""
        dirs, _, cos = self._posed_rays(cam, pose)
        return dirs, cos

    def _posed_rays(self, cam: Camera, pose: Pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World ray directions (H*W, 3), origins (H*W, 3) and cosines to the optical axis."""
        dirs_cam, cos = self._camera_rays(cam)
        rot = quat_to_matrix(pose.rotation).astype(np.float32)
        n = len(dirs_cam)
        dirs = np.empty((n, 3), np.float32)  # NumPy's allocations: numba's cost page faults
        origins = np.empty((n, 3), np.float32)
        _rotate(dirs_cam, rot, np.asarray(pose.position, np.float32), dirs, origins)
        return dirs, origins, cos

    def cast_camera(self, cam: Camera, pose: Pose) -> tuple[Hits, np.ndarray]:
        """Cast one ray per pixel.

        Returns:
            (hits over H*W pixels in row-major order, (H*W,) float32 cosine between each ray and
            the optical axis, which turns ray distance into z-depth).
        """
        dirs, origins, cos = self._posed_rays(cam, pose)
        return self.cast(origins, dirs), cos

    def room_shade(self, hits: Hits, origin: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """(N,) float32 shade of the ceiling lights at each hit (0 where nothing was hit).

        The NumPy reference of the compiled pass (every hit traces its own shadow rays); frames
        are coloured by :func:`simview.render.shading.shade_rooms`, which tests compare with it.
        """
        shade = np.zeros(len(hits.face), np.float32)
        idx = np.flatnonzero(hits.face >= 0)
        if not len(idx):
            return shade
        d = dirs[idx]
        points = np.asarray(origin, np.float32) + hits.t[idx, None] * d
        n = self._face_normal[hits.face[idx]]
        n = np.where((np.einsum("ij,ij->i", n, d) > 0)[:, None], -n, n)  # face the camera
        shade[idx] = light_shade(points, n, self.lights, self.ambient, self.occluded)
        return shade

    def albedo(self, hits: Hits) -> np.ndarray:
        """(N, 3) uint8 surface colour at each hit (black where nothing was hit)."""
        f = hits.face  # -1 (miss) reads the trailing miss row of every table
        out = self._face_color[f]
        kind = self._face_kind[f] if (self._has_tex or self._has_vc) else None
        if self._has_tex:
            assert kind is not None
            sel = kind == 1
            every = bool(sel.all())
            idx = slice(None) if every else np.flatnonzero(sel)
            ft = f if every else f[idx]
            b = hits.bary if every else hits.bary[idx]
            tab = self._tex_tab[ft]
            w1, w2 = b[:, 0], b[:, 1]
            u = tab[:, 0] + w1 * tab[:, 2] + w2 * tab[:, 4]
            v = tab[:, 1] + w1 * tab[:, 3] + w2 * tab[:, 5]
            u -= np.floor(u)  # repeat wrapping
            v -= np.floor(v)
            col = np.minimum(u * tab[:, 6], tab[:, 6] - 1).astype(np.int64)
            row = np.minimum(v * tab[:, 7], tab[:, 7] - 1).astype(np.int64)
            texel = self._texels[self._tex_base[ft] + row * self._tex_w[ft] + col]
            out[idx] = texel.view(np.uint8).reshape(-1, 4)[:, :3]
        if self._has_vc:
            assert kind is not None
            idx2 = np.flatnonzero(kind == 2)
            if len(idx2):
                vt = self._vc_tab[f[idx2]]
                b = hits.bary[idx2]
                w1, w2 = b[:, 0:1], b[:, 1:2]
                c = vt[:, 0:3] + w1 * vt[:, 3:6] + w2 * vt[:, 6:9]
                out[idx2] = np.clip(c + 0.5, 0, 255).astype(np.uint8)
        return out

    def trace(self, cam: Camera, pose: Pose) -> Traced:
        """Cast one frame's rays: depth, ids and faces now, colour later with :meth:`colour`."""
        dirs, origins, cos = self._posed_rays(cam, pose)
        origin = np.asarray(pose.position, np.float32)
        hits = self.cast(origins, dirs)
        h, w = cam.height, cam.width
        return Traced(
            hits=hits,
            origin=origin,
            directions=dirs,
            depth=(hits.t * cos).reshape(h, w),
            instance=self._face_instance[hits.face].reshape(h, w),
            face=hits.face.reshape(h, w),
        )

    def colour(
        self,
        traced: Traced,
        *,
        seed: int | Sequence[int] | None = None,
        mask: np.ndarray | None = None,
    ) -> np.ndarray:
        """(H, W, 3) uint8 colour of a traced frame.

        Args:
            traced: from :meth:`trace`.
            seed: the frame's seed for the camera variation (``photo``); None for none.
            mask: (H, W) bool pixels to colour (others stay black; a crop that reads only
                masked pixels is the same as from the whole frame); None for all.
        """
        h, w = traced.depth.shape
        hits = traced.hits
        sel = None if mask is None else np.flatnonzero(np.asarray(mask, bool).reshape(-1))
        if self.lighting == "rooms":
            return self._colour_rooms(traced, seed, sel)
        if sel is not None:
            hits = Hits(hits.t[sel], hits.face[sel], hits.bary[sel])
        rgb = self.albedo(hits)
        gain = None
        if self.shading and self.photo is not None and seed is not None:
            gain = self.photo.factors(seed)
        if self.lighting == "directional" and gain is None:
            shade16 = self._face_shade16[hits.face]
            rgb = ((rgb * shade16[:, None] + 128) >> 8).astype(np.uint8)  # <= 255 * 256 + 128
        elif self.shading:
            shade = self._face_shade[hits.face]
            g = shade[:, None] if gain is None else shade[:, None] * gain[None, :]
            rgb = np.minimum(rgb * g + 0.5, 255.0).astype(np.uint8)
        if sel is None:
            return rgb.reshape(h, w, 3)
        out = np.zeros((h * w, 3), np.uint8)
        out[sel] = rgb
        return out.reshape(h, w, 3)

    def _colour_rooms(
        self, traced: Traced, seed: int | Sequence[int] | None, sel: np.ndarray | None
    ) -> np.ndarray:
        """:meth:`colour` in ``"rooms"`` lighting: the compiled pass on the selected pixels."""
        h, w = traced.depth.shape
        hits = traced.hits
        pixels = np.arange(h * w, dtype=np.int64) if sel is None else sel.astype(np.int64)
        gain = None if self.photo is None or seed is None else self.photo.factors(seed)
        rgb = shade_rooms(
            hits.face, hits.t, hits.bary, traced.directions, traced.origin, pixels, w, h,
            self._face_normal, self._face_instance, self._albedo_tables, self._light_tables,
            self.ambient, gain, self.occluded, self.shadow_stride,
        )  # fmt: skip
        if sel is None:
            return rgb.reshape(h, w, 3)
        out = np.zeros((h * w, 3), np.uint8)
        out[sel] = rgb
        return out.reshape(h, w, 3)

    def render(self, cam: Camera, pose: Pose, *, seed: int | Sequence[int] | None = None) -> Frame:
        """Ray-trace one frame.

        Args:
            cam: the camera.
            pose: its pose.
            seed: the frame's seed for the camera variation (``photo``); None for none.

        Returns:
            Frame with rgb (H, W, 3) uint8, depth (H, W) float32 z-depth in metres (inf = no hit),
            instance (H, W) int32 (0 = background), face (H, W) int32 (-1 = no hit).
        """
        t = self.trace(cam, pose)
        return Frame(self.colour(t, seed=seed), t.depth, t.instance, t.face)

    def render_ids(self, cam: Camera, pose: Pose) -> np.ndarray:
        """(H, W) int32 instance ids only (no colour work)."""
        hits, _ = self.cast_camera(cam, pose)
        return self._face_instance[hits.face].reshape(cam.height, cam.width)


@numba.njit(cache=True, nogil=True)
def _rotate(dirs_cam, rot, origin, dirs, origins):  # noqa: ANN001, ANN202
    """Fills ``dirs`` = dirs_cam @ rot.T and the (N, 3) ``origins`` Embree takes.

    In float32, summed as NumPy's einsum sums them; one pass over the rays.
    """
    n = len(dirs_cam)
    for k in range(n):
        a, b, c = dirs_cam[k, 0], dirs_cam[k, 1], dirs_cam[k, 2]
        for i in range(3):
            dirs[k, i] = a * rot[i, 0] + b * rot[i, 1] + c * rot[i, 2]
            origins[k, i] = origin[i]
