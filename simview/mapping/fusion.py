"""Posed RGB-D frames → one coloured triangle mesh, by TSDF fusion (Open3D's scalable volume).

The frames are those ``simview observe-frames`` reads (:mod:`simview.data.frames`): ``rgb/``,
``depth/`` (16-bit, ``depth_scale`` units per metre, 0 = no reading), ``poses.txt`` (TUM) or
``poses.json``, ``intrinsics.json``; ScanNet / TUM sequences laid out that way, and the frames of
``simview explore --frames-only``. Each frame is integrated into a
``ScalableTSDFVolume`` (Curless & Levoy's running weighted average of truncated signed
distances, in hashed voxel blocks) with the colour of the RGB image; marching cubes then
extracts the zero level set as a mesh with per-vertex colours (Open3D's
``extract_triangle_mesh``). Coordinates are SimView's (metres, y up): the poses' world frame
after :func:`simview.data.frames.read_frames`' conversion.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simview import validate
from simview.data.frames import (
    CV_TO_GL,
    FramePose,
    FramesConfig,
    Intrinsics,
    check_inputs,
    read_frames,
    read_intrinsics,
)
from simview.errors import SimViewError
from simview.images import open_rgb, open_single_channel
from simview.mapping._deps import open3d

log = logging.getLogger(__name__)

#: Median sensor depth (metres) below which the depth images are taken to be in the wrong unit.
MIN_MEDIAN_DEPTH = 0.05
#: Median sensor depth (metres) above which the depth images are taken to be in the wrong unit.
MAX_MEDIAN_DEPTH = 40.0
#: Frames whose depth is checked for its unit before fusing.
UNIT_CHECK_FRAMES = 8


@dataclass(frozen=True)
class FusionConfig:
    """TSDF fusion settings.

    Attributes:
        voxel: voxel edge in metres (the map's resolution).
        trunc_voxels: truncation distance of the signed distance, in voxels.
        max_depth: sensor readings beyond this many metres are ignored.
        stride: consider every ``stride``-th frame (1 = all).
        keyframe_distance: metres; a frame is skipped when an already fused frame stood within
            this distance and looked within ``keyframe_angle`` of its direction (it adds little
            but time); 0 fuses every frame.
        keyframe_angle: degrees, see ``keyframe_distance``.
        frames: how the frames directory is read (pose convention, world up axis, depth scale).
    """

    voxel: float = 0.03
    trunc_voxels: float = 4.0
    max_depth: float = 4.0
    stride: int = 1
    keyframe_distance: float = 0.55
    keyframe_angle: float = 20.0
    frames: FramesConfig = field(default_factory=FramesConfig)

    def __post_init__(self) -> None:
        """Reject impossible settings with one line."""
        validate.in_range(self.voxel, "--voxel", 0.002, 0.5, unit="metres")
        validate.in_range(self.trunc_voxels, "trunc_voxels", 1.0, 20.0)
        validate.positive(self.max_depth, "--max-depth (metres)")
        validate.integer(self.stride, "--stride", min_value=1)
        validate.non_negative(self.keyframe_distance, "--keyframe-distance (metres)")
        validate.in_range(self.keyframe_angle, "--keyframe-angle", 0.0, 180.0, unit="degrees")


@dataclass(frozen=True)
class FusedMesh:
    """The fused surface.

    Attributes:
        vertices: (V, 3) float64 positions in metres (SimView world, y up).
        faces: (F, 3) int64 vertex indices.
        colors: (V, 3) uint8 vertex colours.
        frames: frames fused.
        frames_given: frames in the directory.
        seconds: wall time of the integration (reading images included).
        extract_seconds: wall time of the mesh extraction.
    """

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    frames: int
    frames_given: int
    seconds: float
    extract_seconds: float

    @property
    def frames_per_s(self) -> float:
        """Frames integrated per second."""
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def extrinsic(matrix: np.ndarray) -> np.ndarray:
    """(4, 4) world-to-camera in OpenCV axes (what Open3D integrates) of a SimView pose.

    Args:
        matrix: (4, 4) camera-to-world, SimView convention (camera looks along −z, y up).
    """
    cv = matrix.astype(np.float64).copy()
    cv[:3, :3] = cv[:3, :3] @ CV_TO_GL
    return np.linalg.inv(cv)


def keyframes(frames: list[FramePose], distance: float, angle_deg: float) -> list[FramePose]:
    """The frames to fuse, greedily in order: skip one close in position and view to a kept one.

    Args:
        frames: candidate frames (SimView poses; the camera looks along −z).
        distance: metres; 0 keeps every frame.
        angle_deg: degrees between viewing directions.

    Returns:
        The kept frames, in order.
    """
    if distance <= 0 or not frames:
        return list(frames)
    pos = np.array([f.matrix[:3, 3] for f in frames])
    fwd = np.array([-f.matrix[:3, 2] for f in frames])
    cos_max = float(np.cos(np.radians(angle_deg)))
    kept: list[int] = []
    for i in range(len(frames)):
        if kept:
            k = np.asarray(kept)
            near = np.linalg.norm(pos[k] - pos[i], axis=1) < distance
            if np.any(near & (fwd[k] @ fwd[i] > cos_max)):
                continue
        kept.append(i)
    return [frames[i] for i in kept]


def _depth_path(root: Path, fr: FramePose) -> Path:
    for suf in (".png", ".PNG"):
        p = root / "depth" / f"{fr.rgb.stem}{suf}"
        if p.is_file():
            return p
    raise SimViewError(f"{root / 'depth'}: no depth image {fr.rgb.stem}.png for rgb frame")


def read_depth(path: Path, k: Intrinsics) -> np.ndarray:
    """(H, W) uint16 raw depth of one 16-bit PNG (sizes checked against the intrinsics)."""
    arr = open_single_channel(path, what="depth image")
    if arr.shape != (k.height, k.width):
        raise SimViewError(
            f"{path}: depth image is {arr.shape[1]}x{arr.shape[0]} but intrinsics.json says "
            f"{k.width}x{k.height}"
        )
    if arr.dtype != np.uint16:
        raise SimViewError(
            f"{path}: depth image is {arr.dtype} (8-bit?); depth must be a 16-bit PNG in "
            "1/--depth-scale metres (1000 = millimetres)"
        )
    return np.ascontiguousarray(arr)


def check_depth_unit(root: Path, frames: list[FramePose], k: Intrinsics, scale: float) -> float:
    """Median sensor depth in metres of the first frames; refuses a wrong unit.

    Raises:
        SimViewError: every reading is 0, or the median is under :data:`MIN_MEDIAN_DEPTH` (depth
            written in metres, not millimetres) or over :data:`MAX_MEDIAN_DEPTH` m (a finer unit
            than ``scale`` says), naming the folder and the scale to pass.
    """
    step = max(1, len(frames) // UNIT_CHECK_FRAMES)
    vals = []
    for fr in frames[::step][:UNIT_CHECK_FRAMES]:
        raw = read_depth(_depth_path(root, fr), k)
        nz = raw[raw > 0]
        if len(nz):
            vals.append(nz[:: max(1, len(nz) // 2000)])
    if not vals:
        raise SimViewError(f"{root / 'depth'}: every depth reading is 0 (no depth)")
    med = float(np.median(np.concatenate(vals))) / scale
    where = f"{root / 'depth'}: median depth {med:.4g} m at --depth-scale {scale:g}"
    if med < MIN_MEDIAN_DEPTH:
        raise SimViewError(
            f"{where}: the depth looks like metres, not 1/{scale:g} m units; write millimetres "
            "(or pass --depth-scale 1 for whole metres)"
        )
    if med > MAX_MEDIAN_DEPTH:
        raise SimViewError(
            f"{where}: too far for a room; the depth is in a finer unit than 1/{scale:g} m "
            "(TUM RGB-D uses --depth-scale 5000)"
        )
    return med


def fuse_frames(frames_dir: str | Path, cfg: FusionConfig | None = None) -> FusedMesh:
    """Fuse a frames directory into a coloured mesh.

    Args:
        frames_dir: ``rgb/``, ``depth/``, ``poses.txt`` or ``poses.json``, ``intrinsics.json``.
        cfg: settings; defaults when None.

    Returns:
        :class:`FusedMesh` in SimView's world (metres, y up).

    Raises:
        SimViewError: missing poses or depth, a pose that is not a rotation, an image whose size
            differs from the intrinsics, depth in the wrong unit, or nothing reconstructed.
    """
    cfg = cfg or FusionConfig()
    o3d = open3d()
    root = Path(frames_dir)
    if not root.is_dir():
        raise SimViewError(f"{root}: frames directory not found")
    k = read_intrinsics(root / "intrinsics.json")
    frames = read_frames(root, cfg.frames)
    if not (root / "depth").is_dir():
        raise SimViewError(f"{root}: no depth/ folder; simview map needs 16-bit depth images")
    check_inputs(frames, k, None, root / "depth")
    scale = cfg.frames.depth_scale
    check_depth_unit(root, frames, k, scale)
    used = keyframes(frames[:: cfg.stride], cfg.keyframe_distance, cfg.keyframe_angle)
    integ = o3d.pipelines.integration
    volume = integ.ScalableTSDFVolume(
        voxel_length=cfg.voxel,
        sdf_trunc=cfg.trunc_voxels * cfg.voxel,
        color_type=integ.TSDFVolumeColorType.RGB8,
    )
    intr = o3d.camera.PinholeCameraIntrinsic(k.width, k.height, k.fx, k.fy, k.cx, k.cy)
    t0 = time.perf_counter()
    for fr in used:
        rgb = open_rgb(fr.rgb, what="rgb frame", exif_transpose=False)
        depth = read_depth(_depth_path(root, fr), k)
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)),
            o3d.geometry.Image(depth),
            depth_scale=scale,
            depth_trunc=cfg.max_depth,
            convert_rgb_to_intensity=False,
        )
        volume.integrate(rgbd, intr, extrinsic(fr.matrix))
    t_fuse = time.perf_counter() - t0
    t1 = time.perf_counter()
    mesh = volume.extract_triangle_mesh()
    mesh.remove_duplicated_vertices()
    mesh.remove_degenerate_triangles()
    mesh.remove_unreferenced_vertices()
    t_extract = time.perf_counter() - t1
    faces = np.asarray(mesh.triangles, np.int64)
    if len(faces) == 0:
        raise SimViewError(
            f"{root}: the fused map is empty (no surface within {cfg.max_depth:g} m of any of "
            f"{len(used)} frames); check the poses and --depth-scale"
        )
    verts = np.asarray(mesh.vertices, np.float64)
    colors = np.clip(np.asarray(mesh.vertex_colors) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    log.info(
        "fused %d frames in %.1f s (%.1f frames/s): %d vertices, %d triangles",
        len(used), t_fuse, len(used) / max(t_fuse, 1e-9), len(verts), len(faces),
    )  # fmt: skip
    return FusedMesh(verts, faces, colors, len(used), len(frames), t_fuse, t_extract)


__all__ = [
    "FusedMesh", "FusionConfig", "check_depth_unit", "extrinsic", "fuse_frames", "keyframes",
]  # fmt: skip
