"""Pinhole cameras, poses and ray casting → RGB, depth, instance ids."""

from simview.render.camera import Camera, Pose, matrix_to_quat, quat_to_matrix
from simview.render.raycast import Frame, Hits, Renderer

__all__ = ["Camera", "Frame", "Hits", "Pose", "Renderer", "matrix_to_quat", "quat_to_matrix"]
