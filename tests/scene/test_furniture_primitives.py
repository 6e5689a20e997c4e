"""Tests of the furniture geometry primitives (simview/scene/furniture/primitives.py)."""

from __future__ import annotations

import numpy as np
import pytest

from simview.scene.builder import MeshBuilder
from simview.scene.furniture import Palette, Parts, affine, rot_x, rot_y, rot_z


@pytest.mark.parametrize("rot", [rot_x, rot_y, rot_z])
@pytest.mark.parametrize("deg", [0.0, 30.0, 90.0, -135.0])
def test_rotations_are_proper_orthogonal(rot, deg: float) -> None:
    r = rot(deg)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(rot(deg) @ rot(-deg), np.eye(3), atol=1e-12)


def test_rotation_directions() -> None:
    z, x, y = np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    np.testing.assert_allclose(rot_y(90) @ z, x, atol=1e-12)  # +z turns towards +x
    np.testing.assert_allclose(rot_x(90) @ y, z, atol=1e-12)  # +y tips towards +z
    np.testing.assert_allclose(rot_z(90) @ x, y, atol=1e-12)  # +x tips towards +y


def test_affine_applies_rotation_then_translation() -> None:
    m = affine(rot_y(90), (1.0, 2.0, 3.0))
    p = m @ np.array([0.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(p[:3], [2.0, 2.0, 3.0], atol=1e-12)
    np.testing.assert_array_equal(affine(), np.eye(4))


def _parts() -> Parts:
    return Parts(Palette(MeshBuilder("t"), np.random.default_rng(0), 0, 32))


def test_box_bounds_match_its_size() -> None:
    p = _parts()
    m = p.pal.get("wood", 0)
    p.box((0.5, 0.25, -1.0), (1.0, 0.5, 0.2), m)
    lo, hi = p.b.vertex_bounds()
    np.testing.assert_allclose(lo, [0.0, 0.0, -1.1], atol=1e-6)
    np.testing.assert_allclose(hi, [1.0, 0.5, -0.9], atol=1e-6)


def test_cylinder_sphere_and_tube_bounds() -> None:
    p = _parts()
    m = p.pal.get("metal", 0)
    p.cyl((0.0, 0.5, 0.0), 0.2, 1.0, m, seg=32)
    lo, hi = p.b.vertex_bounds()
    assert lo[1] == pytest.approx(0.0, abs=1e-6) and hi[1] == pytest.approx(1.0, abs=1e-6)
    assert hi[0] == pytest.approx(0.2, abs=1e-6) and lo[0] >= -0.2 - 1e-6
    s = _parts()
    s.sph((0.0, 1.0, 0.0), 0.3, m)
    lo, hi = s.b.vertex_bounds()
    assert hi[1] == pytest.approx(1.3, abs=1e-6) and lo[1] == pytest.approx(0.7, abs=1e-6)
    t = _parts()
    t.tube((0.0, 0.0, 0.0), (0.0, 0.0, 2.0), 0.1, 0.1, m)
    lo, hi = t.b.vertex_bounds()
    assert lo[2] == pytest.approx(0.0, abs=1e-6) and hi[2] == pytest.approx(2.0, abs=1e-6)


def test_add_moves_another_mesh_and_sub_shares_the_palette() -> None:
    p = _parts()
    child = p.sub()
    assert child.pal is p.pal
    child.box((0.0, 0.5, 0.0), (1.0, 1.0, 1.0), p.pal.get("paint", 0))
    p.add(child, affine(None, (10.0, 0.0, 0.0)))
    lo, hi = p.b.vertex_bounds()
    np.testing.assert_allclose(lo, [9.5, 0.0, -0.5], atol=1e-6)
    np.testing.assert_allclose(hi, [10.5, 1.0, 0.5], atol=1e-6)
