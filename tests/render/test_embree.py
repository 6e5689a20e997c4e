"""Embree called directly (simview/render/embree.py) against embreex's binding of it."""

from __future__ import annotations

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.render import Camera, Pose, Renderer, embree
from simview.scene.generate import generate_home
from simview.scene.types import Scene

pytestmark = pytest.mark.skipif(not embree.available(), reason="no bundled libembree4")


@pytest.fixture(scope="module")
def home() -> Scene:
    return generate_home(1)


@pytest.fixture(scope="module")
def pair(home: Scene) -> tuple[Renderer, Renderer]:
    return Renderer(home, tracer="embree"), Renderer(home, tracer="embreex")


def _rays(scene: Scene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` rays from random points inside the home in random directions (float32)."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    o = rng.uniform(lo + 0.5, hi - 0.5, (n, 3)).astype(np.float32)
    d = rng.normal(size=(n, 3))
    d = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)
    return o, d


def test_backends_are_named(pair: tuple[Renderer, Renderer]) -> None:
    assert pair[0].tracer == "embree"
    assert pair[1].tracer == "embreex"


def test_closest_hits_equal_embreex(pair: tuple[Renderer, Renderer], home: Scene) -> None:
    direct, ref = pair
    for n in (1, 7, 8, 9, 5003):  # packets of 8 with partial ones at the end
        o, d = _rays(home, n, seed=n)
        a, b = direct.cast(o, d), ref.cast(o, d)
        assert ((a.face < 0) == (b.face < 0)).all()
        hit = b.face >= 0
        assert hit.mean() > 0.5 or n < 10
        same = a.face == b.face
        # where the two BVHs disagree it is a tie: a shared edge, or coincident faces (the
        # procedural homes' boxes touch their walls) at the same distance
        assert same.mean() > 0.99
        np.testing.assert_allclose(a.t[hit], b.t[hit], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(a.bary[same & hit], b.bary[same & hit], atol=1e-5)
        assert np.isinf(a.t[~hit]).all()


def test_camera_frames_equal_embreex(pair: tuple[Renderer, Renderer], home: Scene) -> None:
    direct, ref = pair
    cam = Camera(160, 120, 90.0)
    lo, hi = home.bounds
    x, z = 0.5 * (lo[[0, 2]] + hi[[0, 2]])
    for yaw in (0.0, 135.0, 270.0):
        pose = Pose.from_yaw_pitch((float(x), 1.3, float(z)), yaw, -10.0)
        a, b = direct.trace(cam, pose), ref.trace(cam, pose)
        assert (a.instance == b.instance).mean() > 0.9999
        np.testing.assert_allclose(a.depth, b.depth, rtol=1e-5, atol=1e-5)


def test_shared_origin_equals_repeated(pair: tuple[Renderer, Renderer], home: Scene) -> None:
    o, d = _rays(home, 300, seed=4)
    one = pair[0].cast(o[:1], d)
    many = pair[0].cast(np.repeat(o[:1], len(d), axis=0), d)
    assert (one.face == many.face).all()
    np.testing.assert_array_equal(one.t, many.t)


def test_occlusion_equals_embreex(pair: tuple[Renderer, Renderer], home: Scene) -> None:
    direct, ref = pair
    o, d = _rays(home, 2001, seed=5)
    t = ref.cast(o, d).t
    hit = np.isfinite(t)
    for far in (np.where(hit, t * 0.5, 3.0), np.where(hit, t * 1.5, 50.0), np.full(len(d), 1e-4)):
        far = far.astype(np.float32)
        a, b = direct.occluded(o, d, far), ref.occluded(o, d, far)
        assert (a == b).mean() > 0.999
    # before the hit nothing occludes, beyond it the hit surface does
    assert not direct.occluded(o[hit], d[hit], (t[hit] * 0.5).astype(np.float32)).any()
    assert direct.occluded(o[hit], d[hit], (t[hit] * 1.5).astype(np.float32)).mean() > 0.999


def test_empty_and_mismatched_queries(pair: tuple[Renderer, Renderer]) -> None:
    r = pair[0]
    e = np.zeros((0, 3), np.float32)
    assert len(r.cast(e, e).face) == 0
    assert len(r.occluded(e, e, np.zeros(0, np.float32))) == 0
    o = np.zeros((3, 3), np.float32)
    with pytest.raises(ValueError):
        r.cast(o, np.zeros((5, 3), np.float32))
    with pytest.raises(ValueError):
        r.occluded(o, o, np.zeros(2, np.float32))


def test_unknown_tracer_is_one_error(home: Scene) -> None:
    with pytest.raises(SimViewError, match="tracer must be one of"):
        Renderer(home, tracer="optix")


def test_tracer_releases_and_refuses_after_close(home: Scene) -> None:
    tr = embree.Tracer(home.vertices, home.faces, quality="medium")
    o, d = _rays(home, 16, seed=6)
    face, t, _ = tr.intersect(o, d)
    assert (face >= 0).any()
    tr.close()
    tr.close()  # twice is harmless
    with pytest.raises(RuntimeError, match="closed"):
        tr.intersect(o, d)


def test_a_scene_embree_refuses_falls_back_to_embreex(
    home: Scene, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(*_: object, **__: object) -> None:
        raise RuntimeError("Embree refused the buffers")

    monkeypatch.setattr(embree, "Tracer", refuse)
    r = Renderer(home)
    assert r.tracer == "embreex"
    o, d = _rays(home, 50, seed=8)
    assert (r.cast(o, d).face >= 0).any()
