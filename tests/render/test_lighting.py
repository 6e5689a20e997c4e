"""Room lighting: falloff, shadows against an analytic shadow region, light placement, and the
per-frame camera variation (ranges, determinism, switched off by default)."""

from __future__ import annotations

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.observe.explore import ExploreConfig
from simview.observe.queries import QueryConfig
from simview.render import Camera, PhotoVariation, PointLight, Pose, Renderer, ceiling_lights
from simview.render.lighting import (
    KNEE,
    LIGHT_DROP,
    MAX_GAIN,
    MIN_STOREY,
    ROOM_CELL,
    soft_clip,
)
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene

GREY = Material(np.array([128, 128, 128], np.uint8))
CEILING = 2.6
LIGHT = (0.0, 2.3, 0.0)
AMBIENT = 0.3
#: a horizontal board between the light and the floor: x in [0.7, 1.3], y = 1.0, z in [-0.3, 0.3]
BOARD = ((1.0, 1.0, 0.0), (0.6, 0.02, 0.6))


def box_room(
    x: tuple[float, float] = (-3.0, 5.0),
    z: tuple[float, float] = (-3.0, 3.0),
    *,
    board: bool = False,
    ceiling: bool = True,
    rooms: list[dict[str, object]] | None = None,
) -> Scene:
    """A closed grey room (floor top at y = 0, ceiling underside at CEILING), optional board."""
    b = MeshBuilder("lit-room")
    m = b.add_material(GREY)
    cx, cz = (x[0] + x[1]) / 2, (z[0] + z[1]) / 2
    wx, wz = x[1] - x[0], z[1] - z[0]
    b.add_box((cx, -0.05, cz), (wx, 0.1, wz), b.add_instance("floor"), m)
    if ceiling:
        b.add_box((cx, CEILING + 0.05, cz), (wx, 0.1, wz), b.add_instance("ceiling"), m)
    wall = b.add_instance("wall")
    for c, s in (
        ((x[0] - 0.05, 1.3, cz), (0.1, 2.6, wz)),
        ((x[1] + 0.05, 1.3, cz), (0.1, 2.6, wz)),
        ((cx, 1.3, z[0] - 0.05), (wx, 2.6, 0.1)),
        ((cx, 1.3, z[1] + 0.05), (wx, 2.6, 0.1)),
    ):
        b.add_box(c, s, wall, m)
    if board:
        b.add_box(*BOARD, b.add_instance("table"), m)
    scene = b.build()
    if rooms is not None:
        scene.meta["rooms"] = rooms
    return scene


def one_light(scene: Scene, photo: PhotoVariation | None = None) -> Renderer:
    return Renderer(
        scene, lighting="rooms", lights=[PointLight(LIGHT)], ambient=AMBIENT, photo=photo
    )


def floor_points(r: Renderer, cam: Camera, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world points of the pixels that see the floor, and their flat pixel indices."""
    hits, _ = r.cast_camera(cam, pose)
    dirs = r._world_rays(cam, pose)[0]
    idx = np.flatnonzero(r._face_instance[hits.face] == 1)
    pts = np.asarray(pose.position) + hits.t[idx, None] * dirs[idx]
    return pts, idx


def test_the_floor_under_the_light_is_brighter_than_a_corner() -> None:
    r = one_light(box_room())
    cam = Camera(64, 64, 120.0)
    pose = Pose.from_yaw_pitch((0.0, 2.0, 0.0), 0.0, -89.0)
    rgb = r.render(cam, pose).rgb.reshape(-1, 3).astype(int)
    pts, idx = floor_points(r, cam, pose)
    horiz = np.hypot(pts[:, 0] - LIGHT[0], pts[:, 2] - LIGHT[2])
    under = rgb[idx[horiz < 0.2], 0]
    far = rgb[idx[horiz > 2.8], 0]
    assert len(under) and len(far)
    assert under.min() > far.max() + 20
    # straight under the light: ambient + I / d², through the soft clip
    expect = soft_clip(np.array([AMBIENT + 3.5 / LIGHT[1] ** 2]))[0]
    assert abs(np.median(under) - 128 * expect) < 3
    assert far.min() > 128 * AMBIENT  # lit, not black, in the corners


def test_a_board_casts_the_analytic_shadow_on_the_floor() -> None:
    """Floor points whose segment to the light crosses the board get ambient only."""
    scene = box_room(board=True)
    r = one_light(scene)
    cam = Camera(160, 120, 90.0)
    pose = Pose.from_yaw_pitch((-1.5, 2.0, 0.0), -90.0, -50.0)  # looks along +x and down
    rgb = r.render(cam, pose).rgb.reshape(-1, 3).astype(int)
    pts, idx = floor_points(r, cam, pose)
    # project each floor point towards the light onto the board's plane y = 1.0
    (bx, by, bz), (sx, _, sz) = BOARD
    s = (by - 0.0) / (LIGHT[1] - 0.0)
    px = pts[:, 0] + s * (LIGHT[0] - pts[:, 0])
    pz = pts[:, 2] + s * (LIGHT[2] - pts[:, 2])
    ex = np.maximum(np.abs(px - bx) - sx / 2, np.abs(pz - bz) - sz / 2)  # < 0: inside the board
    inside, outside = ex < -0.03, ex > 0.03
    near = np.hypot(pts[:, 0] - 1.8, pts[:, 2]) < 1.2  # compare with lit floor nearby
    assert inside.sum() > 50 and (outside & near).sum() > 50
    shadow = rgb[idx[inside], 0]
    lit = rgb[idx[outside & near], 0]
    assert np.all(np.abs(shadow - round(128 * AMBIENT)) <= 1)
    assert lit.min() > shadow.max() + 8
    # without the board the same floor is lit
    plain = one_light(box_room()).render(cam, pose).rgb.reshape(-1, 3).astype(int)
    assert plain[idx[inside], 0].min() > shadow.max() + 15


def test_ids_and_depth_do_not_depend_on_the_lighting() -> None:
    scene = box_room(board=True)
    cam = Camera(48, 36, 79.0)
    pose = Pose.from_yaw_pitch((-1.0, 1.3, 1.0), -60.0, -20.0)
    frames = [
        Renderer(scene, lighting=mode).render(cam, pose)
        for mode in ("rooms", "directional", "none")
    ]
    frames.append(
        Renderer(scene, lighting="rooms", photo=PhotoVariation()).render(cam, pose, seed=3)
    )
    frames.append(Renderer(scene, shading=False).render(cam, pose))
    for f in frames[1:]:
        np.testing.assert_array_equal(f.depth, frames[0].depth)
        np.testing.assert_array_equal(f.instance, frames[0].instance)
        np.testing.assert_array_equal(f.face, frames[0].face)
    assert not np.array_equal(frames[0].rgb, frames[1].rgb)
    np.testing.assert_array_equal(frames[2].rgb, frames[4].rgb)  # shading=False is "none"


def test_the_same_seed_gives_the_same_pixels() -> None:
    scene = box_room(board=True)
    cam = Camera(48, 36, 79.0)
    pose = Pose.from_yaw_pitch((-1.0, 1.3, 1.0), -60.0, -20.0)
    a = Renderer(scene, lighting="rooms", photo=PhotoVariation())
    b = Renderer(scene, lighting="rooms", photo=PhotoVariation())
    np.testing.assert_array_equal(a.render(cam, pose, seed=7).rgb, b.render(cam, pose, seed=7).rgb)
    np.testing.assert_array_equal(
        a.render(cam, pose, seed=(1, 2)).rgb, b.render(cam, pose, seed=(1, 2)).rgb
    )
    assert not np.array_equal(a.render(cam, pose, seed=7).rgb, a.render(cam, pose, seed=8).rgb)
    assert a.lights == b.lights


def test_exposure_and_white_balance_stay_in_their_ranges() -> None:
    photo = PhotoVariation()
    f = np.stack([photo.factors(s) for s in range(400)])
    lo = photo.exposure[0] * photo.white_balance[0]
    hi = photo.exposure[1] * photo.white_balance[1]
    assert f.min() >= lo - 1e-6 and f.max() <= hi + 1e-6
    assert f.max() - f.min() > 0.2  # it does vary
    # per channel ratios reflect white balance only: within [0.95 / 1.05, 1.05 / 0.95]
    ratio = f[:, 0] / f[:, 1]
    assert ratio.min() >= 0.95 / 1.05 - 1e-6 and ratio.max() <= 1.05 / 0.95 + 1e-6
    with pytest.raises(SimViewError):
        PhotoVariation(exposure=(1.2, 0.8))


def test_the_variation_scales_the_lit_colour_and_is_off_by_default() -> None:
    scene = box_room()
    cam = Camera(32, 24, 60.0)
    pose = Pose.from_yaw_pitch((0.0, 1.3, 2.0), 0.0, -10.0)
    base = one_light(scene).render(cam, pose)
    assert np.array_equal(base.rgb, one_light(scene).render(cam, pose, seed=5).rgb)  # off
    varied = one_light(scene, photo=PhotoVariation()).render(cam, pose, seed=5).rgb
    gain = PhotoVariation().factors(5)
    want = np.minimum(base.rgb.astype(float) * gain, 255)
    assert np.abs(varied.astype(float) - want).max() <= 1.5  # the two roundings
    # albedo only stays albedo only
    flat = Renderer(scene, lighting="none", photo=PhotoVariation())
    assert np.array_equal(flat.render(cam, pose, seed=5).rgb, flat.render(cam, pose).rgb)


def test_soft_clip_is_identity_below_the_knee_and_bounded() -> None:
    s = np.linspace(0, 20, 2001)
    out = soft_clip(s)
    below = s <= KNEE
    np.testing.assert_allclose(out[below], s[below])
    assert np.all(np.diff(out) >= 0) and out.max() <= MAX_GAIN
    assert soft_clip(np.array([KNEE + 0.1]))[0] < KNEE + 0.1


def test_lights_sit_under_each_rooms_ceiling() -> None:
    scene = box_room(x=(-3.0, 5.0), z=(-2.0, 2.0), rooms=[{"rect": [-3.0, -2.0, 5.0, 2.0]}])
    lights = Renderer(scene, lighting="rooms").lights
    nx = int(np.ceil(8.0 / ROOM_CELL))  # 8 m x 4 m: split along x only
    assert nx == 2 and len(lights) == nx
    xs = sorted(lt.position[0] for lt in lights)
    np.testing.assert_allclose(xs, [-3.0 + (i + 0.5) * 8.0 / nx for i in range(nx)])
    for lt in lights:
        assert lt.position[1] == pytest.approx(CEILING - LIGHT_DROP, abs=1e-3)
        assert lt.position[2] == pytest.approx(0.0)


def test_lights_on_a_grid_without_room_records() -> None:
    scene = box_room()
    lights = ceiling_lights(scene, Renderer(scene).cast_distances)
    assert lights
    for lt in lights:
        x, y, z = lt.position
        assert -3.0 <= x <= 5.0 and -3.0 <= z <= 3.0
        assert y == pytest.approx(CEILING - LIGHT_DROP, abs=1e-3)
    # a scan without a ceiling: lights under the top of its bounds (the walls' top)
    open_top = box_room(ceiling=False)
    top = float(open_top.bounds[1][1])
    for lt in ceiling_lights(open_top, Renderer(open_top).cast_distances):
        assert lt.position[1] == pytest.approx(top - LIGHT_DROP, abs=1e-3)


def test_two_storeys_get_a_light_each_and_floor_y_picks_one() -> None:
    b = MeshBuilder("two-storeys")
    m = b.add_material(GREY)
    for y in (0.0, 3.0, 6.0):  # ground floor, first floor / ground ceiling, roof
        b.add_box((0.0, y - 0.1, 0.0), (4.0, 0.2, 4.0), b.add_instance("floor"), m)
    scene = b.build()
    ys = sorted({round(lt.position[1], 3) for lt in Renderer(scene, lighting="rooms").lights})
    assert ys == pytest.approx([2.8 - LIGHT_DROP, 5.8 - LIGHT_DROP], abs=1e-3)
    assert 2.8 >= MIN_STOREY
    scene.meta["rooms"] = [{"rect": [-2.0, -2.0, 2.0, 2.0], "floor_y": 3.0}]
    (only,) = Renderer(scene, lighting="rooms").lights
    assert only.position[1] == pytest.approx(5.8 - LIGHT_DROP, abs=1e-3)


def test_bad_lighting_settings_are_refused() -> None:
    scene = box_room()
    with pytest.raises(SimViewError, match="lighting"):
        Renderer(scene, lighting="studio")
    with pytest.raises(SimViewError, match="lighting"):
        ExploreConfig(lighting="studio")
    with pytest.raises(SimViewError, match="lighting"):
        QueryConfig(lighting="studio")
    with pytest.raises(SimViewError):
        PointLight((0.0, float("nan"), 0.0))
    assert ExploreConfig().lighting == "rooms" and ExploreConfig().photo_variation
    assert QueryConfig().lighting == "rooms" and QueryConfig().photo_variation


def test_colouring_only_a_mask_gives_the_same_pixels_there() -> None:
    scene = box_room(board=True)
    r = Renderer(scene, lighting="rooms", photo=PhotoVariation())
    cam = Camera(40, 30, 79.0)
    pose = Pose.from_yaw_pitch((-1.0, 1.3, 1.0), -60.0, -20.0)
    full = r.render(cam, pose, seed=4)
    mask = np.zeros((30, 40), bool)
    mask[5:20, 10:33] = True
    part = r.colour(r.trace(cam, pose), seed=4, mask=mask)
    np.testing.assert_array_equal(part[mask], full.rgb[mask])
    assert not part[~mask].any()
