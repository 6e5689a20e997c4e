"""Ray tracer vs analytic cases: depth to planes, ids at projected pixels, FOV edges, colours."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.render import Camera, Pose, Renderer, quat_to_matrix
from simview.render.raycast import LIGHT_DIR
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene

GREY = Material(np.array([128, 128, 128], np.uint8))


def quad_scene(
    corners: np.ndarray, *, material: Material = GREY, uvs=None, name: str = "q"
) -> Scene:
    b = MeshBuilder(name)
    m = b.add_material(material)
    i = b.add_instance("wall")
    uv = np.zeros((4, 2)) if uvs is None else np.asarray(uvs, float)
    b.add_triangles(np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]]), uv, i, m)
    return b.build()


def facing_quad(pose: Pose, dist: float, half: float) -> np.ndarray:
    """(4, 3) corners of a square perpendicular to the optical axis at z-depth ``dist``."""
    r = quat_to_matrix(pose.rotation)
    local = np.array(
        [[-half, half, -dist], [half, half, -dist], [half, -half, -dist], [-half, -half, -dist]]
    )
    return local @ r.T + np.asarray(pose.position)


unit_quat = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False) for _ in range(4)])
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: tuple(q / np.linalg.norm(q)))
)


@settings(max_examples=40, deadline=None)
@given(
    unit_quat,
    st.tuples(*[st.floats(-20, 20, allow_nan=False) for _ in range(3)]),
    st.floats(0.3, 30.0),
    st.sampled_from([(16, 12, 79.0), (9, 21, 120.0), (20, 10, 30.0)]),
)
def test_z_depth_to_a_facing_plane_is_constant(rot, pos, dist: float, cam_spec) -> None:
    """Every pixel, centre or corner, has z-depth = the plane's distance; ray length = d / cos."""
    cam = Camera(*cam_spec)
    pose = Pose(pos, rot)
    half = (
        3
        * dist
        * max(1.0, math.tan(math.radians(cam.hfov_deg / 2)) * max(1, cam.height / cam.width))
    )
    r = Renderer(quad_scene(facing_quad(pose, dist, half)))
    frame = r.render(cam, pose)
    assert np.all(frame.instance == 1)
    np.testing.assert_allclose(frame.depth, dist, rtol=2e-5, atol=1e-5)
    hits, cos = r.cast_camera(cam, pose)
    np.testing.assert_allclose(hits.t, dist / cos, rtol=2e-5, atol=1e-5)


@pytest.mark.parametrize("yaw", [0.0, 37.0, 90.0, -135.0])
def test_box_faces_ids_and_depth_at_projected_pixels(yaw: float) -> None:
    """Boxes at known camera-frame spots: their front-face centres land on the right pixels."""
    cam = Camera(160, 120, 79.0)
    pose = Pose.from_yaw_pitch((0.5, 1.2, -0.3), yaw)
    rot = quat_to_matrix(pose.rotation)
    b = MeshBuilder("boxes")
    m = b.add_material(GREY)
    spots = [
        (-1.5, 0.4, 4.0),
        (0.0, 0.0, 2.5),
        (1.2, -0.6, 6.0),
        (2.0, 0.9, 3.3),
    ]  # (x, y, z-depth)
    size = 0.3
    ids = []
    for x, y, z in spots:
        iid = b.add_instance("box")
        ids.append(iid)
        # box centre half a size behind the face that looks at the camera
        centre_cam = np.array([x, y, -(z + size / 2)])
        b.add_box(centre_cam @ rot.T + pose.position, (size, size, size), iid, m, yaw_deg=yaw)
    frame = Renderer(b.build()).render(cam, pose)
    k = cam.intrinsics()
    for iid, (x, y, z) in zip(ids, spots, strict=True):
        u = k[0, 0] * x / z + k[0, 2]
        v = -k[1, 1] * y / z + k[1, 2]
        col, row = int(u), int(v)
        assert frame.instance[row, col] == iid
        assert frame.depth[row, col] == pytest.approx(z, abs=1e-4)
        # the box covers size * f / z pixels: a pixel a box-width away sees the background
        off = int(math.ceil(size * k[0, 0] / z)) + 1
        assert frame.instance[row, min(col + off, cam.width - 1)] != iid
    assert set(np.unique(frame.instance)) == {0, *ids}
    assert np.all(np.isinf(frame.depth[frame.instance == 0]))
    assert np.all(frame.face[frame.instance == 0] == -1)
    assert np.all(frame.rgb[frame.instance == 0] == 0)


def _pole(
    b: MeshBuilder, m: int, theta0: float, theta1: float, dist: float, *, vertical: bool
) -> int:
    """A thin panel at z-depth ``dist`` covering view angles [theta0, theta1] (radians)."""
    iid = b.add_instance("pole")
    a, c = dist * math.tan(theta0), dist * math.tan(theta1)
    lo, hi = -0.3 * dist, 0.3 * dist
    if vertical:
        quad = [(a, hi, -dist), (c, hi, -dist), (c, lo, -dist), (a, lo, -dist)]
    else:
        quad = [(lo, c, -dist), (hi, c, -dist), (hi, a, -dist), (lo, a, -dist)]
    b.add_triangles(np.array(quad), np.array([[0, 1, 2], [0, 2, 3]]), np.zeros((4, 2)), iid, m)
    return iid


@pytest.mark.parametrize("hfov", [60.0, 79.0, 110.0])
def test_fov_edges(hfov: float) -> None:
    """A sliver just inside the FOV shows in the outermost pixels; just outside, nowhere."""
    cam = Camera(64, 48, hfov)
    f = cam.focal
    pose = Pose.from_yaw_pitch((0, 0, 0), 0)
    b = MeshBuilder("fov")
    m = b.add_material(GREY)
    half_h = math.atan((cam.width / 2) / f)  # image edge = hfov / 2
    half_v = math.atan((cam.height / 2) / f)
    last_h = math.atan((cam.width / 2 - 0.5) / f)  # outermost pixel centres
    last_v = math.atan((cam.height / 2 - 0.5) / f)
    eps_h = 0.2 * (half_h - last_h)
    eps_v = 0.2 * (half_v - last_v)
    inside_r = _pole(b, m, last_h - eps_h, last_h + eps_h, 5.0, vertical=True)
    inside_l = _pole(b, m, -last_h - eps_h, -last_h + eps_h, 5.0, vertical=True)
    outside_r = _pole(b, m, half_h + 1e-3, half_h + 0.2, 5.0, vertical=True)
    inside_top = _pole(b, m, last_v - eps_v, last_v + eps_v, 4.0, vertical=False)
    outside_bottom = _pole(b, m, -half_v - 0.2, -half_v - 1e-3, 4.0, vertical=False)
    inst = Renderer(b.build()).render(cam, pose).instance
    mid_r, mid_c = cam.height // 2, cam.width // 2
    assert inst[mid_r, -1] == inside_r and inst[mid_r, -2] != inside_r
    assert inst[mid_r, 0] == inside_l and inst[mid_r, 1] != inside_l
    assert inst[0, mid_c] == inside_top and inst[1, mid_c] != inside_top
    seen = set(np.unique(inst).tolist())
    assert outside_r not in seen and outside_bottom not in seen


def test_texture_orientation_and_vertex_colour_interpolation() -> None:
    """UV (0, 0) is the texture's top-left texel (glTF); vertex colours interpolate linearly."""
    tex = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    corners = np.array([[-1, 1, -1], [1, 1, -1], [1, -1, -1], [-1, -1, -1]], float)
    uvs = [(0, 0), (1, 0), (1, 1), (0, 1)]
    scene = quad_scene(corners, material=Material(np.zeros(3, np.uint8), texture=tex), uvs=uvs)
    cam = Camera(40, 40, 90.0)  # the quad fills exactly the view at z = -1
    rgb = Renderer(scene, shading=False).render(cam, Pose.from_yaw_pitch((0, 0, 0), 0)).rgb
    assert tuple(rgb[5, 5]) == (255, 0, 0) and tuple(rgb[5, 34]) == (0, 255, 0)
    assert tuple(rgb[34, 5]) == (0, 0, 255) and tuple(rgb[34, 34]) == (255, 255, 255)

    # vertex colours: red channel grows linearly with x from 0 (x=-1) to 200 (x=+1)
    vc_scene = quad_scene(corners)
    vc_scene.vertex_colors = np.array(
        [[0, 50, 0], [200, 50, 0], [200, 50, 0], [0, 50, 0]], np.uint8
    )
    rgb = Renderer(vc_scene, shading=False).render(cam, Pose.from_yaw_pitch((0, 0, 0), 0)).rgb
    d = cam.ray_directions()
    x_hit = d[..., 0] / -d[..., 2]
    np.testing.assert_allclose(rgb[..., 0], 100.0 * (x_hit + 1.0), atol=1.0)
    assert np.all(rgb[..., 1] == 50)


def test_lambert_shading_of_a_flat_face() -> None:
    corners = np.array(
        [[-1, 1, -1], [1, 1, -1], [1, -1, -1], [-1, -1, -1]], float
    )  # normal +z, fills the view
    scene = quad_scene(corners, material=Material(np.array([200, 100, 40], np.uint8)))
    cam, pose = Camera(8, 8, 60.0), Pose.from_yaw_pitch((0, 0, 0), 0)
    for ambient in (0.2, 0.45, 1.0):
        rgb = Renderer(scene, ambient=ambient).render(cam, pose).rgb
        shade = ambient + (1 - ambient) * abs(LIGHT_DIR[2])
        expect = np.clip(np.round(np.array([200, 100, 40]) * shade), 0, 255)
        assert np.all(np.abs(rgb.reshape(-1, 3).astype(int) - expect) <= 1)
    flat = Renderer(scene, shading=False).render(cam, pose).rgb
    assert np.all(flat.reshape(-1, 3) == [200, 100, 40])


def _brute_force(tri: np.ndarray, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Möller–Trumbore over every (ray, triangle) pair: nearest t and face (-1 = none)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = np.cross(d[:, None, :], e2[None])
    det = np.einsum("fk,rfk->rf", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o[:, None, :] - tri[None, :, 0]
    u = np.einsum("rfk,rfk->rf", s, p) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("rk,rfk->rf", d, q) * inv
    t = np.einsum("fk,rfk->rf", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    t = np.where(hit, t, np.inf)
    face = np.argmin(t, axis=1)
    best = t[np.arange(len(o)), face]
    return best, np.where(np.isfinite(best), face, -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cast_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 60
    centres = rng.uniform(-3, 3, (n, 1, 3))
    tri = centres + rng.normal(0, 0.6, (n, 3, 3))
    b = MeshBuilder("soup")
    m = b.add_material(GREY)
    for k in range(n):
        b.add_triangles(tri[k], np.array([[0, 1, 2]]), np.zeros((3, 2)), b.add_instance("t"), m)
    r = Renderer(b.build())
    o = rng.uniform(-5, 5, (400, 3))
    aim = tri.mean(axis=1)[rng.integers(0, n, 400)] + rng.normal(0, 0.3, (400, 3))
    d = np.where(rng.random((400, 1)) < 0.8, aim - o, rng.normal(size=(400, 3)))  # most rays hit
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = r.cast(o, d)
    t_ref, f_ref = _brute_force(tri.astype(np.float32).astype(np.float64), o, d)
    # grazing rays may hit or miss an edge differently in float32 and float64: allow 1%
    assert (np.isfinite(t_ref) != np.isfinite(hits.t)).mean() < 0.01
    clear = np.isfinite(t_ref) & np.isfinite(hits.t)
    assert clear.sum() > 120
    np.testing.assert_allclose(hits.t[clear], t_ref[clear], rtol=1e-4, atol=1e-4)
    agree = hits.face[clear] == f_ref[clear]
    assert agree.mean() > 0.98  # coplanar ties are the only allowed difference
    # barycentrics reproduce the hit point
    f, u, v = hits.face[clear], hits.bary[clear, 0], hits.bary[clear, 1]
    tv = tri.astype(np.float64)[f]
    pt = (1 - u - v)[:, None] * tv[:, 0] + u[:, None] * tv[:, 1] + v[:, None] * tv[:, 2]
    np.testing.assert_allclose(pt, o[clear] + hits.t[clear, None] * d[clear], atol=1e-3)


def test_render_ids_matches_render_and_misses() -> None:
    b = MeshBuilder("two")
    m = b.add_material(GREY)
    b.add_box((-0.6, 0, -3), (1, 1, 1), b.add_instance("a"), m)
    b.add_box((0.6, 0, -3), (1, 1, 1), b.add_instance("b"), m)
    r = Renderer(b.build())
    cam, pose = Camera(48, 32, 79.0), Pose.from_yaw_pitch((0, 0, 0), 0)
    frame = r.render(cam, pose)
    np.testing.assert_array_equal(r.render_ids(cam, pose), frame.instance)
    assert frame.rgb.shape == (32, 48, 3) and frame.depth.dtype == np.float32
    # looking away sees nothing at all
    back = r.render(cam, Pose.from_yaw_pitch((0, 0, 0), 180))
    assert np.all(back.instance == 0) and np.all(np.isinf(back.depth)) and np.all(back.rgb == 0)


def test_cast_broadcasts_one_origin_and_checks_lengths() -> None:
    r = Renderer(quad_scene(np.array([[-1, 1, -2], [1, 1, -2], [1, -1, -2], [-1, -1, -2]], float)))
    d = np.array([[0, 0, -1], [0, 0, 1]], np.float32)
    hits = r.cast(np.zeros((1, 3)), d)
    assert hits.t[0] == pytest.approx(2.0) and np.isinf(hits.t[1]) and hits.face[1] == -1
    with pytest.raises(ValueError):
        r.cast(np.zeros((3, 3)), d)
