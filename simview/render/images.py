"""Rendered frames as image files, and the check that refuses a view from inside geometry.

Depth in millimetres, instance colours and atomic PNG writes for ``simview scene render``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from simview.io import atomic_path
from simview.render.camera import Camera, Pose, quat_to_matrix
from simview.render.raycast import Frame
from simview.scene.types import Scene


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres of a z-depth image (0 = no hit, saturates at 65.535 m)."""
    mm = np.where(np.isfinite(depth), np.round(depth * 1000.0), 0.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def instance_colors(scene: Scene, instance: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 instance colours of the semantic mesh (0 and unknown ids black)."""
    ids = np.array([0] + sorted(scene.instances), np.int64)
    lut = np.zeros((len(ids), 3), np.uint8)
    for k, iid in enumerate(ids[1:], start=1):
        c = scene.instances[int(iid)].color
        lut[k] = (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))
    pos = np.clip(np.searchsorted(ids, instance), 0, len(ids) - 1)
    rgb = lut[pos]
    rgb[ids[pos] != instance] = 0
    return rgb


def save_png(path: Path, image: np.ndarray) -> None:
    """Write a PNG atomically: uint16 (H, W) as 16-bit grey, anything else as (H, W, 3) RGB.

    Raises:
        OSError: the directory cannot be created or the file written.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    if image.dtype == np.uint16:
        img = Image.fromarray(image)
    else:
        img = Image.fromarray(image.astype(np.uint8), "RGB")
    with atomic_path(path, suffix=".png") as tmp:
        img.save(tmp, format="PNG")


def bad_pixel_share(scene: Scene, cam: Camera, pose: Pose, frame: Frame, near: float) -> float:
    """Share of a frame's pixels that are bad: no hit, nearer than ``near`` metres, or a back face.

    A high share means the camera is inside an object or a wall, or outside the scene.
    """
    face = frame.face.reshape(-1)
    hit = face >= 0
    bad = ~hit | (frame.depth.reshape(-1) < near)
    if hit.any():
        tri = scene.vertices[scene.faces[face[hit]]].astype(np.float64)
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        dirs = cam.ray_directions().reshape(-1, 3)[hit] @ quat_to_matrix(pose.rotation).T
        back = np.zeros_like(hit)
        back[hit] = np.einsum("ij,ij->i", normal, dirs) > 0
        bad |= back
    return float(bad.mean())
