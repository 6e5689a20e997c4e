"""TSDF fusion of posed RGB-D frames: geometry of a synthetic box room, and bad frames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rooms import ROOM, record, room

from simview.data.frames import FramesConfig, read_frames
from simview.errors import SimViewError
from simview.mapping.fusion import FusionConfig, extrinsic, fuse_frames, keyframes

VOXEL = 0.04


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record(room([]), tmp_path_factory.mktemp("box") / "frames", spacing=1.5, headings=6)


def test_box_room_is_recovered_within_a_voxel(frames: Path) -> None:
    m = fuse_frames(frames, FusionConfig(voxel=VOXEL, keyframe_distance=0))
    hx, hz = ROOM[0] / 2, ROOM[2] / 2
    v = m.vertices
    # distance of every fused vertex to the nearest of the six planes of the room
    d = np.min(
        np.abs(np.stack([v[:, 0] - hx, v[:, 0] + hx, v[:, 1], v[:, 1] - ROOM[1],
                         v[:, 2] - hz, v[:, 2] + hz], axis=1)), axis=1,
    )  # fmt: skip
    assert np.quantile(d, 0.99) <= VOXEL, np.quantile(d, 0.99)
    lo, hi = v.min(0), v.max(0)
    np.testing.assert_allclose(lo, [-hx, 0.0, -hz], atol=VOXEL)
    np.testing.assert_allclose(hi, [hx, ROOM[1], hz], atol=VOXEL)
    assert m.colors.shape == v.shape and m.colors.dtype == np.uint8
    assert m.frames == m.frames_given == len(json.loads((frames / "poses.json").read_text()))


def test_extrinsic_maps_the_camera_centre_to_the_origin(frames: Path) -> None:
    fr = read_frames(frames)[3]
    e = extrinsic(fr.matrix)
    c = fr.matrix[:3, 3]
    np.testing.assert_allclose(e[:3, :3] @ c + e[:3, 3], 0.0, atol=1e-9)
    ahead = c - fr.matrix[:3, 2]  # one metre along the view (SimView cameras look along -z)
    np.testing.assert_allclose(e[:3, :3] @ ahead + e[:3, 3], [0, 0, 1], atol=1e-9)  # OpenCV +z


def test_keyframes_skip_only_near_and_parallel_views(frames: Path) -> None:
    fr = read_frames(frames)
    assert keyframes(fr, 0.0, 20.0) == fr
    same = [fr[0], fr[0], fr[1]]
    kept = keyframes(same, 0.5, 20.0)
    assert [f.index for f in kept] == [fr[0].index, fr[1].index]  # headings differ by 60°


def _copy(frames: Path, tmp: Path) -> Path:
    out = tmp / "frames"
    shutil.copytree(frames, out)
    return out


def test_frames_without_poses(frames: Path, tmp_path: Path) -> None:
    f = _copy(frames, tmp_path)
    (f / "poses.json").unlink()
    with pytest.raises(SimViewError, match="no poses.txt"):
        fuse_frames(f)


def test_pose_that_is_not_a_rotation(frames: Path, tmp_path: Path) -> None:
    f = _copy(frames, tmp_path)
    poses = json.loads((f / "poses.json").read_text())
    poses[2][0][0] *= 2.0
    (f / "poses.json").write_text(json.dumps(poses))
    with pytest.raises(SimViewError, match=r"pose \[2\]"):
        fuse_frames(f)


def test_depth_in_metres_is_detected(frames: Path, tmp_path: Path) -> None:
    f = _copy(frames, tmp_path)
    for p in (f / "depth").iterdir():
        mm = np.asarray(Image.open(p)).astype(np.float64)
        Image.fromarray(np.round(mm / 1000.0).astype(np.uint16)).save(p)
    with pytest.raises(SimViewError, match="looks like metres"):
        fuse_frames(f)


def test_depth_in_a_finer_unit_is_detected(frames: Path, tmp_path: Path) -> None:
    with pytest.raises(SimViewError, match="finer unit"):
        fuse_frames(frames, FusionConfig(frames=FramesConfig(depth_scale=5.0)))


def test_rgb_and_depth_of_different_sizes(frames: Path, tmp_path: Path) -> None:
    f = _copy(frames, tmp_path)
    p = sorted((f / "depth").iterdir())[1]
    Image.fromarray(np.zeros((60, 80), np.uint16)).save(p)
    with pytest.raises(SimViewError, match="80x60"):
        fuse_frames(f)


def test_empty_reconstruction(frames: Path, tmp_path: Path) -> None:
    with pytest.raises(SimViewError, match="empty"):
        fuse_frames(frames, FusionConfig(max_depth=0.05, keyframe_distance=0))


@pytest.mark.slow
def test_tum_layout_fuses_like_our_own(frames: Path, tmp_path: Path) -> None:
    from simview.render.camera import matrix_to_quat

    tum = tmp_path / "tum"
    shutil.copytree(frames, tum)
    poses = json.loads((tum / "poses.json").read_text())
    (tum / "poses.json").unlink()
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for i, m in enumerate(np.array(poses)):
        q = matrix_to_quat(m[:3, :3])
        lines.append(f"{i * 0.033:.3f} {m[0, 3]} {m[1, 3]} {m[2, 3]} {q[0]} {q[1]} {q[2]} {q[3]}")
    (tum / "poses.txt").write_text("\n".join(lines) + "\n")
    for p in (tum / "depth").iterdir():  # TUM RGB-D: 5000 units per metre
        mm = np.asarray(Image.open(p)).astype(np.int64)
        Image.fromarray(np.minimum(mm * 5, 65535).astype(np.uint16)).save(p)
    cfg = FusionConfig(voxel=VOXEL, keyframe_distance=0)
    ours = fuse_frames(frames, cfg)
    theirs = fuse_frames(tum, FusionConfig(voxel=VOXEL, keyframe_distance=0,
                                           frames=FramesConfig(depth_scale=5000.0)))  # fmt: skip
    assert abs(len(theirs.faces) - len(ours.faces)) <= 0.01 * len(ours.faces)
    np.testing.assert_allclose(theirs.vertices.min(0), ours.vertices.min(0), atol=VOXEL / 4)
    np.testing.assert_allclose(theirs.vertices.max(0), ours.vertices.max(0), atol=VOXEL / 4)
