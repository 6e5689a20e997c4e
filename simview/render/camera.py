"""Pinhole cameras and poses.

Coordinates: right-handed, metres, y up; the camera looks along its local -z, x right, y up
(habitat's convention). A pose maps camera coordinates to world coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simview.errors import SimViewError
from simview.validate import finite, frame_size


@dataclass(frozen=True)
class Camera:
    """Pinhole camera with square pixels.

    Attributes:
        width: image width in pixels (> 0).
        height: image height in pixels (> 0).
        hfov_deg: horizontal field of view in degrees, in (0, 180).
    """

    width: int
    height: int
    hfov_deg: float

    def __post_init__(self) -> None:
        """Reject impossible cameras (sizes over the frame limits of :mod:`simview.validate`)."""
        frame_size(self.width, self.height, "image size")
        if not 0.0 < finite(self.hfov_deg, "hfov") < 180.0:
            raise SimViewError(f"hfov must be in (0, 180) degrees, got {self.hfov_deg}")

    @property
    def focal(self) -> float:
        """Focal length in pixels (fx = fy)."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees."""
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.focal))

    def intrinsics(self) -> np.ndarray:
        """(3, 3) matrix K with the principal point at the image centre."""
        f = self.focal
        return np.array([[f, 0.0, self.width / 2.0], [0.0, f, self.height / 2.0], [0.0, 0.0, 1.0]])

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) float32 unit ray directions in camera coordinates through pixel centres."""
        f = self.focal
        u = (np.arange(self.width, dtype=np.float64) + 0.5 - self.width / 2.0) / f
        v = (np.arange(self.height, dtype=np.float64) + 0.5 - self.height / 2.0) / f
        uu, vv = np.meshgrid(u, v)
        d = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return d.astype(np.float32)


def quat_to_matrix(q: np.ndarray | tuple[float, float, float, float]) -> np.ndarray:
    """(3, 3) rotation matrix of a unit quaternion given as (x, y, z, w).

    Raises:
        SimViewError: when the quaternion is not (close to) unit length.
    """
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not 0.99 < n < 1.01:
        raise SimViewError(f"rotation quaternion (x, y, z, w) must be unit length, |q| = {n:.4f}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) with w ≥ 0 of a (3, 3) rotation matrix.

    Raises:
        SimViewError: when ``r`` is not a rotation (orthonormal, det +1).
    """
    r = np.asarray(r, dtype=np.float64)
    if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-4):
        raise SimViewError("rotation matrix is not orthonormal")
    if np.linalg.det(r) < 0:
        raise SimViewError("rotation matrix has determinant -1 (a reflection)")
    tr = np.trace(r)
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x = 0.25 * s, (r[2, 1] - r[1, 2]) / s
        y, z = (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2
        w, x = (r[2, 1] - r[1, 2]) / s, 0.25 * s
        y, z = (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2
        w, x = (r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s
        y, z = 0.25 * s, (r[1, 2] + r[2, 1]) / s
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2
        w, x = (r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s
        y, z = (r[1, 2] + r[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


@dataclass(frozen=True)
class Pose:
    """Camera-to-world pose.

    Attributes:
        position: (x, y, z) camera centre in metres (y up).
        rotation: unit quaternion (x, y, z, w) rotating camera axes into world axes.
    """

    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        """Reject non-finite positions and rotations (a yaw of inf gives a NaN quaternion)."""
        for name, values in (("camera position", self.position), ("rotation", self.rotation)):
            if not all(math.isfinite(float(v)) for v in values):
                raise SimViewError(f"{name} must be finite numbers, got {tuple(values)}")

    @classmethod
    def from_yaw_pitch(
        cls,
        position: tuple[float, float, float] | np.ndarray,
        yaw_deg: float,
        pitch_deg: float = 0.0,
    ) -> Pose:
        """Pose from yaw about +y then pitch about the camera's x axis.

        Yaw 0 looks along world -z; positive yaw turns left (counter-clockwise seen from above,
        so yaw 90 looks along -x). Positive pitch looks up.
        """
        yw = math.radians(finite(yaw_deg, "yaw"))
        pt = math.radians(finite(pitch_deg, "pitch"))
        ry = np.array(
            [[math.cos(yw), 0, math.sin(yw)], [0, 1, 0], [-math.sin(yw), 0, math.cos(yw)]]
        )
        rx = np.array(
            [[1, 0, 0], [0, math.cos(pt), -math.sin(pt)], [0, math.sin(pt), math.cos(pt)]]
        )
        q = matrix_to_quat(ry @ rx)
        p = tuple(float(c) for c in position)
        return cls((p[0], p[1], p[2]), (float(q[0]), float(q[1]), float(q[2]), float(q[3])))

    @classmethod
    def look_at(
        cls,
        position: tuple[float, float, float] | np.ndarray,
        target: tuple[float, float, float] | np.ndarray,
    ) -> Pose:
        """Pose at ``position`` looking at ``target`` with no roll (camera x stays horizontal).

        Raises:
            SimViewError: when target equals position or is straight above or below it.
        """
        p = np.asarray(position, dtype=np.float64)
        fwd = np.asarray(target, dtype=np.float64) - p
        n = np.linalg.norm(fwd)
        horiz = math.hypot(fwd[0], fwd[2])
        if n < 1e-9 or horiz < 1e-6 * n:
            raise SimViewError(
                "look_at target must differ from the position and not be straight up/down"
            )
        yaw = math.degrees(math.atan2(-fwd[0], -fwd[2]))
        pitch = math.degrees(math.atan2(fwd[1], horiz))
        return cls.from_yaw_pitch(p, yaw, pitch)

    def matrix(self) -> np.ndarray:
        """(4, 4) camera-to-world transform."""
        m = np.eye(4)
        m[:3, :3] = quat_to_matrix(self.rotation)
        m[:3, 3] = self.position
        return m

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit viewing direction in world coordinates (camera -z)."""
        return -quat_to_matrix(self.rotation)[:, 2]
