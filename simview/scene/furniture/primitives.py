"""Geometry primitives of the furniture builders: rotations, affine matrices and :class:`Parts`.

:class:`Parts` is one object's local mesh (boxes, cylinders, spheres, tubes, quads) with its
materials taken from a :class:`~simview.scene.furniture.palette.Palette`.
"""

from __future__ import annotations

import math

import numpy as np

from simview.scene.builder import MeshBuilder
from simview.scene.furniture.palette import Palette


def rot_x(deg: float) -> np.ndarray:
    """(3, 3) rotation about +x (positive tips +y towards +z)."""
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def rot_y(deg: float) -> np.ndarray:
    """(3, 3) rotation about +y (positive turns +z towards +x), as MeshBuilder.add_box's yaw."""
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rot_z(deg: float) -> np.ndarray:
    """(3, 3) rotation about +z (positive tips +x towards +y)."""
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def affine(
    rot: np.ndarray | None = None, t: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """(4, 4) matrix x -> rot @ x + t."""
    m = np.eye(4)
    if rot is not None:
        m[:3, :3] = rot
    m[:3, 3] = np.asarray(t, np.float64)
    return m


class Parts:
    """A local mesh of one object (placeholder instance id 1; materials from a palette)."""

    def __init__(self, pal: Palette) -> None:
        self.pal = pal
        self.b = MeshBuilder("part")

    def box(
        self,
        c: tuple[float, float, float],
        s: tuple[float, float, float],
        m: int,
        *,
        yaw: float = 0.0,
        skip: tuple[str, ...] = (),
    ) -> None:
        """Box centred at c with size s (metres)."""
        self.b.add_box(c, s, 1, m, uv_scale=self.pal.scale(m), yaw_deg=yaw, skip=skip)

    def cyl(
        self,
        c: tuple[float, float, float],
        r: float,
        h: float,
        m: int,
        *,
        rt: float | None = None,
        seg: int = 16,
    ) -> None:
        """Vertical (tapered) cylinder centred at c (mid-height)."""
        self.b.add_cylinder(c, r, h, 1, m, segments=seg, uv_scale=self.pal.scale(m), radius_top=rt)

    def sph(
        self,
        c: tuple[float, float, float] | np.ndarray,
        r: float | tuple[float, float, float],
        m: int,
        *,
        rings: int = 8,
        seg: int = 12,
    ) -> None:
        """Sphere or axis-aligned ellipsoid."""
        self.b.add_sphere(c, r, 1, m, rings=rings, segments=seg, uv_scale=self.pal.scale(m))

    def tube(
        self,
        p0: tuple[float, float, float] | np.ndarray,
        p1: tuple[float, float, float] | np.ndarray,
        r0: float,
        r1: float,
        m: int,
        *,
        seg: int = 10,
    ) -> None:
        """Cylinder or cone along any axis."""
        self.b.add_tube(p0, p1, r0, r1, 1, m, segments=seg, uv_scale=self.pal.scale(m))

    def quad(self, corners: np.ndarray, m: int, uvs: np.ndarray | None = None) -> None:
        """Planar quad (explicit UVs map an image once)."""
        self.b.add_quad(corners, 1, m, uvs=uvs, uv_scale=self.pal.scale(m))

    def add(self, other: Parts, matrix: np.ndarray) -> None:
        """Append another local mesh moved by a (4, 4) matrix."""
        self.b.add_builder(other.b, 1, matrix=matrix)

    def sub(self) -> Parts:
        """A fresh local mesh sharing the palette."""
        return Parts(self.pal)
