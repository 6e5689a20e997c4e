"""Pinhole camera and pose helpers: analytic rays, quaternion round trips, yaw/pitch, look_at."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from simview.errors import SimViewError
from simview.render.camera import Camera, Pose, matrix_to_quat, quat_to_matrix

unit_quat = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False) for _ in range(4)])
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)
angle = st.floats(-720, 720, allow_nan=False)
pitch = st.floats(-89, 89, allow_nan=False)
position = st.tuples(*[st.floats(-50, 50, allow_nan=False) for _ in range(3)])


@settings(max_examples=300, deadline=None)
@given(unit_quat)
def test_quat_matrix_round_trip(q: np.ndarray) -> None:
    r = quat_to_matrix(q)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    back = matrix_to_quat(r)
    assert back[3] >= 0
    assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-7


@settings(max_examples=200, deadline=None)
@given(unit_quat, st.tuples(*[st.floats(-5, 5, allow_nan=False) for _ in range(3)]))
def test_quat_matrix_matches_hamilton_product(q: np.ndarray, v: tuple) -> None:
    # rotating v by q is q * (v, 0) * conj(q)
    def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array(
            [
                aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw,
                aw * bw - ax * bx - ay * by - az * bz,
            ]
        )

    conj = q * np.array([-1, -1, -1, 1])
    expect = mul(mul(q, np.array([*v, 0.0])), conj)[:3]
    np.testing.assert_allclose(quat_to_matrix(q) @ np.array(v), expect, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(position, angle, pitch)
def test_from_yaw_pitch_forward_and_no_roll(p: tuple, yaw: float, pt: float) -> None:
    pose = Pose.from_yaw_pitch(p, yaw, pt)
    y, t = math.radians(yaw), math.radians(pt)
    expect = np.array([-math.sin(y) * math.cos(t), math.sin(t), -math.cos(y) * math.cos(t)])
    np.testing.assert_allclose(pose.forward, expect, atol=1e-9)
    r = quat_to_matrix(pose.rotation)
    assert abs(r[1, 0]) < 1e-9  # camera x stays horizontal
    assert r[1, 1] > 0  # camera up points up-ish
    np.testing.assert_allclose(pose.matrix()[:3, 3], p)
    assert np.linalg.norm(pose.rotation) == pytest.approx(1.0)


def test_yaw_conventions() -> None:
    np.testing.assert_allclose(Pose.from_yaw_pitch((0, 0, 0), 0).forward, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(Pose.from_yaw_pitch((0, 0, 0), 90).forward, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(Pose.from_yaw_pitch((0, 0, 0), 0, 90).forward, [0, 1, 0], atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(position, st.tuples(*[st.floats(-50, 50, allow_nan=False) for _ in range(3)]))
def test_look_at_points_at_target(p: tuple, target: tuple) -> None:
    d = np.array(target) - np.array(p)
    horiz = math.hypot(d[0], d[2])
    n = np.linalg.norm(d)
    if n < 1e-9 or horiz < 1e-6 * n:  # degenerate: straight up/down or on the target
        with pytest.raises(SimViewError):
            Pose.look_at(p, target)
        return
    assume(n > 1e-3 and horiz > 1e-3 * n)  # well-conditioned directions only
    pose = Pose.look_at(p, target)
    np.testing.assert_allclose(pose.forward, d / np.linalg.norm(d), atol=1e-7)
    assert abs(quat_to_matrix(pose.rotation)[1, 0]) < 1e-9


def test_look_at_rejects_degenerate() -> None:
    with pytest.raises(SimViewError):
        Pose.look_at((1, 2, 3), (1, 2, 3))
    with pytest.raises(SimViewError):
        Pose.look_at((1, 2, 3), (1, 5, 3))


@pytest.mark.parametrize(("w", "h", "hfov"), [(64, 48, 79.0), (31, 17, 120.0), (8, 30, 10.0)])
def test_ray_directions_reproject_to_pixel_centres(w: int, h: int, hfov: float) -> None:
    cam = Camera(w, h, hfov)
    d = cam.ray_directions().astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    assert np.all(d[..., 2] < 0)
    # project with K (image y down, camera y up, looking along -z)
    k = cam.intrinsics()
    uv = np.stack([d[..., 0] / -d[..., 2], -d[..., 1] / -d[..., 2], np.ones((h, w))], -1) @ k.T
    xs, ys = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    np.testing.assert_allclose(uv[..., 0], xs, atol=1e-4)
    np.testing.assert_allclose(uv[..., 1], ys, atol=1e-4)
    # the image edge (not the outermost pixel centre) is at hfov / 2
    assert math.degrees(math.atan((w / 2) / cam.focal)) == pytest.approx(hfov / 2)
    assert cam.vfov_deg == pytest.approx(
        math.degrees(2 * math.atan(math.tan(math.radians(hfov / 2)) * h / w))
    )


@pytest.mark.parametrize(
    ("w", "h", "hfov"), [(0, 10, 79), (10, -1, 79), (10, 10, 0), (10, 10, 180)]
)
def test_bad_cameras(w: int, h: int, hfov: float) -> None:
    with pytest.raises(SimViewError):
        Camera(w, h, hfov)


def test_bad_rotations() -> None:
    with pytest.raises(SimViewError, match="unit length"):
        quat_to_matrix((0, 0, 0, 2))
    with pytest.raises(SimViewError, match="reflection"):
        matrix_to_quat(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(SimViewError, match="orthonormal"):
        matrix_to_quat(np.eye(3) * 2)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_non_finite_poses_are_refused(bad: float) -> None:
    with pytest.raises(SimViewError, match="yaw"):
        Pose.from_yaw_pitch((0.0, 1.0, 0.0), bad)
    with pytest.raises(SimViewError, match="pitch"):
        Pose.from_yaw_pitch((0.0, 1.0, 0.0), 0.0, bad)
    with pytest.raises(SimViewError, match="position"):
        Pose((bad, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


@pytest.mark.parametrize(
    ("w", "h", "hfov"), [(100_000, 100_000, 90.0), (0, 10, 90.0), (64, 48, math.inf)]
)
def test_impossible_cameras_are_refused(w: int, h: int, hfov: float) -> None:
    with pytest.raises(SimViewError):
        Camera(w, h, hfov)
