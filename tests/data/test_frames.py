"""Recorded frames (rgb/, TUM poses.txt or poses.json, intrinsics.json, depth/) → observations."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.cli.main import main
from simview.data.frames import CV_TO_GL, FramesConfig, Intrinsics, cast_ids, observe_frames
from simview.data.scannet import SCANNET_TO_SIMVIEW
from simview.errors import SimViewError
from simview.observe.crops import CropConfig, crop_square, detect
from simview.observe.table import read_table
from simview.render import Camera, Pose, Renderer, matrix_to_quat
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material

CAM = Camera(64, 48, 70.0)
CROPS = CropConfig(min_area=20, min_side=4)
CFG = FramesConfig(crops=CROPS)
VIEWS = [
    ((0.0, 1.2, 1.5), (1.0, 0.45, -1.0)),
    ((2.0, 1.0, 1.5), (-1.0, 0.4, 1.0)),
    ((-2.0, 1.5, -1.5), (1.0, 0.4, 1.0)),
]
STAMPS = ["1305031102.175304", "1305031102.211214", "1305031102.243211"]


def poses():
    return [Pose.look_at(p, t) for p, t in VIEWS]


def cv_matrix(pose: Pose) -> np.ndarray:
    """OpenCV camera-to-world (camera looks along +z, y down) of one of our poses."""
    m = pose.matrix()
    m[:3, :3] = m[:3, :3] @ CV_TO_GL  # diag(1, -1, -1) is its own inverse
    return m


def tum_line(ts: str, m: np.ndarray) -> str:
    q = matrix_to_quat(m[:3, :3])
    t = m[:3, 3]
    return f"{ts} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}"


def write_frames(d: Path, room, *, depth=None, tum=True) -> Path:
    (d / "rgb").mkdir(parents=True)
    r = Renderer(room)
    lines = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for ts, pose in zip(STAMPS, poses(), strict=True):
        f = r.render(CAM, pose)
        Image.fromarray(f.rgb).save(d / "rgb" / f"{ts}.png")
        lines.append(tum_line(ts, cv_matrix(pose)))
        if depth is not None:
            (d / "depth").mkdir(exist_ok=True)
            z = depth(f.depth)
            mm = np.where(np.isfinite(z), np.round(z * 1000.0), 0).astype(np.uint16)
            Image.fromarray(mm).save(d / "depth" / f"{ts}.png")
    if tum:
        (d / "poses.txt").write_text("\n".join(lines) + "\n")
    k = {"fx": CAM.focal, "fy": CAM.focal, "cx": (CAM.width - 1) / 2, "cy": (CAM.height - 1) / 2,
         "width": CAM.width, "height": CAM.height}  # fmt: skip
    (d / "intrinsics.json").write_text(json.dumps(k))
    return d


def expected_rows(room, drop=None):
    """Rows from the ray-traced truth: detect() on render_ids at each pose."""
    r = Renderer(room)
    cats = {i: s.category for i, s in room.instances.items()}
    out = []
    for fid, pose in enumerate(poses()):
        ids = r.render_ids(CAM, pose)
        if drop is not None:
            ids = np.where(drop, 0, ids)
        out += [(fid, d.instance_id, d.bbox, d.mask_area) for d in detect(ids, cats, CROPS)]
    return out


def rows(out: Path):
    t = read_table(out, check_crops=True).to_pylist()
    return t, [
        (r["frame_id"], r["instance_id"], (r["x0"], r["y0"], r["x1"], r["y1"]), r["mask_area"])
        for r in t
    ]


def test_tum_frames_match_ray_traced_truth(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room)
    out = observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG)
    t, got = rows(out)
    want = expected_rows(room)
    assert got == want and len(want) >= 4
    assert {r["instance_id"] for r in t} == {3, 4}  # walls / floor skipped
    for r in t:
        pose = poses()[r["frame_id"]]
        assert (r["pos_x"], r["pos_y"], r["pos_z"]) == pytest.approx(pose.position, abs=1e-5)
        q = np.array([r["qx"], r["qy"], r["qz"], r["qw"]])
        assert abs(float(q @ np.array(pose.rotation))) == pytest.approx(
            1.0, abs=1e-5
        )  # same rotation
        assert r["hfov"] == pytest.approx(70.0, abs=1e-4)
        rgb = np.asarray(Image.open(fr / "rgb" / f"{STAMPS[r['frame_id']]}.png"))
        crop = np.asarray(Image.open(out / r["crop"]))
        from simview.observe.crops import square_box

        np.testing.assert_array_equal(
            crop, crop_square(rgb, square_box((r["x0"], r["y0"], r["x1"], r["y1"])))
        )
    inst = json.loads((out / "instances.json").read_text())
    assert [i["id"] for i in inst["instances"]] == sorted(room.instances)
    src = json.loads((out / "sources.json").read_text())
    assert [s["rgb"] for s in src] == [f"rgb/{STAMPS[r['frame_id']]}.png" for r in t]


def test_poses_json_opengl_and_zup_world_give_the_same(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room, tum=False)
    (fr / "poses.json").write_text(json.dumps([p.matrix().tolist() for p in poses()]))
    _, gl = rows(
        observe_frames(
            fr, room_dir, tmp_path / "a", cfg=FramesConfig(convention="opengl", crops=CROPS)
        )
    )
    # the same poses in a z-up world (ScanNet's), keyed by file name
    a_inv = SCANNET_TO_SIMVIEW.T
    zup = {}
    for ts, p in zip(STAMPS, poses(), strict=True):
        m = cv_matrix(p)
        m[:3, :3], m[:3, 3] = a_inv @ m[:3, :3], a_inv @ m[:3, 3]
        zup[f"{ts}.png"] = m.tolist()
    (fr / "poses.json").write_text(json.dumps(zup))
    _, z = rows(
        observe_frames(fr, room_dir, tmp_path / "b", cfg=FramesConfig(world="zup", crops=CROPS))
    )
    assert gl == z == expected_rows(room)


def test_tum_timestamps_pick_the_nearest_pose(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room)
    lines = (fr / "poses.txt").read_text().splitlines()
    far = np.eye(4)
    far[:3, 3] = (100.0, 100.0, 100.0)  # poses that would see nothing
    extra = [tum_line("1305031102.193000", far), tum_line("1305031102.300000", far)]
    (fr / "poses.txt").write_text("\n".join(lines[:3] + extra[:1] + lines[3:] + extra[1:]) + "\n")
    _, got = rows(observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG))
    assert got == expected_rows(room)


def test_depth_check_drops_disagreeing_pixels(room_dir: Path, room, tmp_path: Path):
    good = write_frames(tmp_path / "good", room, depth=lambda z: z)
    _, got = rows(observe_frames(good, room_dir, tmp_path / "o1", cfg=CFG))
    assert got == expected_rows(room)
    left = np.zeros((CAM.height, CAM.width), bool)
    left[:, : CAM.width // 2] = True

    def moved(z):
        return np.where(left, z + 0.5, z)  # something stands 0.5 m off in the left half

    bad = write_frames(tmp_path / "bad", room, depth=moved)
    out = observe_frames(bad, room_dir, tmp_path / "o2", cfg=CFG)
    _, got = rows(out)
    assert got == expected_rows(room, drop=left)
    assert json.loads((out / "summary.json").read_text())["pixels_dropped_by_depth"] > 0


def test_given_masks(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room)
    (tmp_path / "masks").mkdir()
    r = Renderer(room)
    for ts, pose in zip(STAMPS, poses(), strict=True):
        Image.fromarray(r.render_ids(CAM, pose).astype(np.uint16)).save(
            tmp_path / "masks" / f"{ts}.png"
        )
    _, got = rows(
        observe_frames(fr, room_dir, tmp_path / "obs", masks_dir=tmp_path / "masks", cfg=CFG)
    )
    assert got == expected_rows(room)


def test_full_intrinsics_analytic_box(tmp_path: Path):
    """fx != fy and an off-centre principal point: the box of a face-on box is the projection."""
    b = MeshBuilder("onebox")
    m = b.add_material(Material(np.array([200, 200, 0], np.uint8)))
    iid = b.add_instance("chair")
    a, bb, c, d, depth = -0.3, 0.5, -0.2, 0.4, 2.0  # front face x in [a, bb], y in [c, d] at z = -2
    b.add_box(((a + bb) / 2, (c + d) / 2, -depth - 0.25), (bb - a, d - c, 0.5), iid, m)
    scene = b.build()
    k = Intrinsics(fx=40.0, fy=50.0, cx=20.3, cy=14.7, width=48, height=36)
    ids, z = cast_ids(Renderer(scene), k, np.eye(4))
    ys, xs = np.nonzero(ids == iid)
    x0, x1 = math.ceil(k.cx + k.fx * a / depth), math.floor(k.cx + k.fx * bb / depth) + 1
    y0, y1 = math.ceil(k.cy - k.fy * d / depth), math.floor(k.cy - k.fy * c / depth) + 1
    assert (xs.min(), xs.max() + 1, ys.min(), ys.max() + 1) == (x0, x1, y0, y1)
    assert len(xs) == (x1 - x0) * (y1 - y0)
    np.testing.assert_allclose(z[ids == iid], depth, atol=1e-5)  # z-depth, not ray length
    # a principal point shifted by whole pixels shifts the image by as many pixels
    k2 = Intrinsics(fx=40.0, fy=50.0, cx=20.3 + 5, cy=14.7, width=48, height=36)
    ids2, _ = cast_ids(Renderer(scene), k2, np.eye(4))
    np.testing.assert_array_equal(ids2[:, 5:], ids[:, :-5])


def test_bad_rotation_in_tum(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room)
    lines = (fr / "poses.txt").read_text().splitlines()
    lines[3] = f"{STAMPS[1]} 0 1 0 0.5 0.5 0.5 0.9"  # |q| = 1.14
    (fr / "poses.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(SimViewError, match=r"poses\.txt:4: quaternion .* not a rotation"):
        observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG)


@pytest.mark.parametrize(("scale", "needle"), [(2.0, "not orthonormal"), (-1.0, "determinant -1")])
def test_bad_matrix_in_json(room_dir: Path, room, tmp_path: Path, scale, needle):
    fr = write_frames(tmp_path / "frames", room, tum=False)
    ms = [p.matrix() for p in poses()]
    ms[1][:3, :3] *= scale
    (fr / "poses.json").write_text(json.dumps([m.tolist() for m in ms]))
    with pytest.raises(SimViewError, match=rf"poses\.json: pose \[1\]: .*{needle}"):
        observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG)


def test_image_of_the_wrong_size(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room)
    Image.new("RGB", (32, 24)).save(fr / "rgb" / f"{STAMPS[2]}.png")
    with pytest.raises(SimViewError) as e:
        observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG)
    msg = str(e.value)
    assert f"{STAMPS[2]}.png" in msg and "poses.txt:5" in msg and "32x24" in msg and "64x48" in msg
    assert not (tmp_path / "obs").exists()  # checked before anything is written


def test_missing_depth_and_count_mismatch(room_dir: Path, room, tmp_path: Path):
    fr = write_frames(tmp_path / "frames", room, depth=lambda z: z)
    (fr / "depth" / f"{STAMPS[0]}.png").unlink()
    with pytest.raises(SimViewError, match=f"no depth image {STAMPS[0]}.png"):
        observe_frames(fr, room_dir, tmp_path / "obs", cfg=CFG)
    fr2 = write_frames(tmp_path / "f2", room, tum=False)
    (fr2 / "poses.json").write_text(json.dumps([np.eye(4).tolist()]))
    with pytest.raises(SimViewError, match="1 poses for 3 images"):
        observe_frames(fr2, room_dir, tmp_path / "o2", cfg=CFG)


def test_cli(room_dir: Path, room, tmp_path: Path, capsys):
    fr = write_frames(tmp_path / "frames", room)
    args = ["observe-frames", str(fr), "--scene", str(room_dir), "--out", str(tmp_path / "obs"),
            "--min-area", "20", "--min-side", "4"]  # fmt: skip
    assert main(args) == 0
    assert f"{len(expected_rows(room))} crops" in capsys.readouterr().out
    (fr / "intrinsics.json").write_text(json.dumps({"fx": 1.0}))
    assert main([*args[:-4], "--overwrite"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("simview observe-frames: error:")
        and "intrinsics.json" in err
        and "\n" not in err
    )
