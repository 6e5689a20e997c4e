"""``explore --frames-only``: posed RGB-D frames in the observe-frames format."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.data.frames import read_frames, read_intrinsics
from simview.observe.explore import ExploreConfig
from simview.observe.record import DepthNoise, depth_mm, record_frames
from simview.render.camera import Camera, Pose
from simview.render.raycast import Renderer

sys.path.insert(0, str(Path(__file__).parents[1] / "mapping"))
from rooms import room  # noqa: E402

CFG = ExploreConfig(
    spacing=1.5, headings=4, width=64, height=48, hfov=80.0, lighting="directional",
    photo_variation=False, workers=1,
)  # fmt: skip


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("rec") / "frames"
    doc = record_frames(room([((0.0, 0.3, 0.0), (0.5, 0.6, 0.5), (200, 0, 0))]), out, CFG)
    return out, doc


def test_frames_read_back_as_recorded(recorded: tuple[Path, dict]) -> None:
    out, doc = recorded
    frames = read_frames(out)  # default convention opencv, world yup
    k = read_intrinsics(out / "intrinsics.json")
    assert len(frames) == doc["frames"] == doc["points"] * CFG.headings
    assert (k.width, k.height) == (64, 48) and k.cx == pytest.approx(31.5)
    assert not (out / "crops").exists()
    cam = Camera(64, 48, 80.0)
    r = Renderer(room([((0.0, 0.3, 0.0), (0.5, 0.6, 0.5), (200, 0, 0))]), lighting="directional")
    for fr in frames[:3]:
        # the pose read back (OpenCV on disk -> SimView) renders the recorded depth again
        m = fr.matrix
        pose = Pose.look_at(tuple(m[:3, 3]), tuple(m[:3, 3] - m[:3, 2]))
        want = depth_mm(r.render(cam, pose).depth.astype(np.float64))
        got = np.asarray(Image.open(out / "depth" / f"{fr.rgb.stem}.png"))
        assert got.dtype == np.uint16
        assert np.mean(np.abs(got.astype(np.int64) - want) <= 2) > 0.99
        assert np.asarray(Image.open(fr.rgb)).shape == (48, 64, 3)
    assert json.loads((out / "frames.json").read_text())["depth_scale"] == 1000.0


def test_depth_noise_is_seeded_and_grows_with_depth() -> None:
    z = np.full((200, 200), 1.0)
    z[:, 100:] = 4.0
    n = DepthNoise(scale=1.0)
    a, b = n.apply(z, (0, 7)), n.apply(z, (0, 7))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, n.apply(z, (0, 8)))
    s_near, s_far = np.std(a[:, :100] - 1.0), np.std(a[:, 100:] - 4.0)
    assert s_near == pytest.approx(0.0012 + 0.0019 * 0.36, rel=0.1)
    assert s_far == pytest.approx(0.0012 + 0.0019 * 3.6**2, rel=0.1)
    drop = DepthNoise(scale=0.0, dropout=0.5).apply(z, (1, 1))
    assert 0.45 < np.mean(~np.isfinite(drop)) < 0.55
    assert np.all(depth_mm(np.array([[np.inf, 70.0, 1.2344]])) == [[0, 0, 1234]])


def test_the_same_frames_whatever_the_workers(tmp_path: Path) -> None:
    scene = room([((0.0, 0.3, 0.0), (0.5, 0.6, 0.5), (200, 0, 0))])
    noise = DepthNoise(scale=1.0, dropout=0.01)
    record_frames(scene, tmp_path / "one", CFG, noise=noise)
    record_frames(scene, tmp_path / "two", dataclasses.replace(CFG, workers=2), noise=noise)
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*.png"))
    assert len(files) >= 2 * 8  # rgb + depth, several frames: the pool ran (2 x workers tasks)
    for f in files:
        assert (tmp_path / "one" / f).read_bytes() == (tmp_path / "two" / f).read_bytes(), f
