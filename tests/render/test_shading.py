"""The compiled colour pass of the lit renderer (simview/render/shading.py) against the NumPy
reference (Renderer.albedo × Renderer.room_shade × the frame's gain), and its shadow anchors."""

from __future__ import annotations

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.render import Camera, PhotoVariation, Pose, Renderer
from simview.render.raycast import Traced
from simview.scene.generate import generate_home
from simview.scene.types import Scene
from tests.render.test_lighting import box_room

CAM = Camera(160, 120, 79.0)


@pytest.fixture(scope="module")
def home() -> Scene:
    return generate_home(0)


def _poses(scene: Scene) -> list[Pose]:
    lo, hi = scene.bounds
    rng = np.random.default_rng(3)
    out = []
    for _ in range(6):
        x, z = rng.uniform(lo[[0, 2]] + 1.0, hi[[0, 2]] - 1.0)
        out.append(Pose.from_yaw_pitch((float(x), 1.3, float(z)), float(rng.uniform(0, 360)), -10))
    return out


def _reference(r: Renderer, traced: Traced, seed: int) -> np.ndarray:
    hits = traced.hits
    assert r.photo is not None
    shade = r.room_shade(hits, traced.origin, traced.directions)
    g = shade[:, None] * r.photo.factors(seed)[None, :]
    rgb = np.minimum(r.albedo(hits) * g + 0.5, 255.0).astype(np.uint8)
    return rgb.reshape(*traced.depth.shape, 3)


class _Counting(Renderer):
    rays = 0

    def occluded(self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray):  # noqa: ANN201
        self.rays += len(origins)
        return super().occluded(origins, directions, distances)


def test_every_pixel_tracing_its_own_rays_equals_the_reference(home: Scene) -> None:
    r = Renderer(home, lighting="rooms", photo=PhotoVariation(), shadow_stride=1)
    assert len(r.lights) > 1
    same = total = 0
    for i, pose in enumerate(_poses(home)):
        traced = r.trace(CAM, pose)
        got = r.colour(traced, seed=i).astype(int)
        ref = _reference(r, traced, i).astype(int)
        assert np.abs(got - ref).max() <= 1  # float32 rounding of exp and of sums
        same += int((got == ref).all(axis=-1).sum())
        total += got.shape[0] * got.shape[1]
    assert same / total > 0.999


def test_anchors_trace_fewer_rays_and_change_few_pixels(home: Scene) -> None:
    one = _Counting(home, lighting="rooms", photo=PhotoVariation(), shadow_stride=1)
    two = _Counting(
        home, lighting="rooms", photo=PhotoVariation(), lights=one.lights, shadow_stride=2
    )
    changed = total = 0
    for i, pose in enumerate(_poses(home)):
        traced = one.trace(CAM, pose)
        a = one.colour(traced, seed=i).astype(int)
        b = two.colour(traced, seed=i).astype(int)
        changed += int((np.abs(a - b).max(axis=-1) > 2).sum())
        total += a.shape[0] * a.shape[1]
    assert one.rays > 0 and two.rays < 0.5 * one.rays
    assert changed / total < 0.005


def test_a_straight_shadow_edge_is_exact_with_anchors() -> None:
    """The board's square shadow on the floor: a cell whose anchors agree lies on one side of
    a straight edge, so only the shadow's corners could differ from every pixel's own rays."""
    scene = box_room(board=True)
    one = Renderer(scene, lighting="rooms", shadow_stride=1)
    two = Renderer(scene, lighting="rooms", lights=one.lights, shadow_stride=2)
    pose = Pose.from_yaw_pitch((1.0, 2.2, 1.6), 0.0, -60.0)
    traced = one.trace(CAM, pose)
    a = one.colour(traced)
    b = two.colour(traced)
    floor = traced.instance == scene.ids_of(["floor"])[0]
    shadow = (a.astype(int).sum(-1) < np.median(a[floor].astype(int).sum(-1)) - 30) & floor
    assert shadow.sum() > 100  # the shadow is in view
    assert (a != b).any(axis=-1).sum() <= 4


def test_bad_stride_is_one_clear_error() -> None:
    for bad in (0, -2, 1.5):
        with pytest.raises(SimViewError, match="shadow stride"):
            Renderer(box_room(), lighting="rooms", shadow_stride=bad)  # type: ignore[arg-type]


class _Checkered(Renderer):
    """Shadows in a fine checkerboard over the surfaces: anchors and their neighbours disagree
    often, so a pixel's answer depends on which anchors it may use."""

    def occluded(self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray):  # noqa: ANN201
        cells = np.floor(origins[:, 0] * 40) + np.floor(origins[:, 1] * 40)
        return cells % 2 == 0


def test_a_masked_pixel_is_coloured_as_in_the_whole_frame_whatever_the_shadows(home: Scene) -> None:
    r = _Checkered(home, lighting="rooms", photo=PhotoVariation(), shadow_stride=2)
    mask = np.zeros((CAM.height, CAM.width), bool)
    mask[7:61, 13:98] = True  # odd edges: anchors outside the mask decide pixels inside it
    mask[90:111, 101:150] = True
    for i, pose in enumerate(_poses(home)[:3]):
        traced = r.trace(CAM, pose)
        full = r.colour(traced, seed=i)
        part = r.colour(traced, seed=i, mask=mask)
        np.testing.assert_array_equal(part[mask], full[mask])
        assert not part[~mask].any()
