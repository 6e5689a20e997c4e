"""Pinhole cameras, poses and ray casting → RGB (lit), depth, instance ids."""

from simview.render.camera import Camera, Pose, matrix_to_quat, quat_to_matrix
from simview.render.lighting import LIGHTING_MODES, PhotoVariation, PointLight, ceiling_lights
from simview.render.raycast import Frame, Hits, Renderer, Traced

__all__ = [
    "LIGHTING_MODES",
    "Camera",
    "Frame",
    "Hits",
    "PhotoVariation",
    "PointLight",
    "Pose",
    "Renderer",
    "Traced",
    "ceiling_lights",
    "matrix_to_quat",
    "quat_to_matrix",
]
