"""Context crops follow the crop geometry rules: square, centred, black outside the frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simview.observe.context import context_box, context_crop, surroundings
from simview.observe.crops import square_box


@given(
    x0=st.integers(-50, 300),
    y0=st.integers(-50, 300),
    w=st.integers(1, 200),
    h=st.integers(1, 200),
    f=st.floats(1.0, 4.0),
)
def test_context_box_is_square_and_contains_the_crop(x0, y0, w, h, f) -> None:
    box = (x0, y0, x0 + w, y0 + h)
    sq = square_box(box)
    cx0, cy0, cx1, cy1 = context_box(box, f)
    side = cx1 - cx0
    assert side == cy1 - cy0
    assert side == max(sq[2] - sq[0], round(f * (sq[2] - sq[0])))
    assert cx0 <= sq[0] and cy0 <= sq[1] and cx1 >= sq[2] and cy1 >= sq[3]
    # centred: the margins on either side differ by at most one pixel
    assert abs((sq[0] - cx0) - (cx1 - sq[2])) <= 1
    assert abs((sq[1] - cy0) - (cy1 - sq[3])) <= 1


def test_factor_one_is_the_square_crop() -> None:
    box = (10, 20, 30, 70)
    assert context_box(box, 1.0) == square_box(box)


@pytest.mark.parametrize("f", [0.5, float("nan"), float("inf")])
def test_bad_factor(f) -> None:
    with pytest.raises(ValueError, match="context factor"):
        context_box((0, 0, 4, 4), f)


def test_box_at_the_frame_corner_is_padded_black() -> None:
    rgb = np.full((60, 80, 3), 200, np.uint8)
    box = (0, 0, 10, 10)  # touches the top-left corner
    out = context_crop(rgb, box, 3.0, max_side=None)
    assert out.shape == (30, 30, 3)
    x0, y0, _, _ = context_box(box, 3.0)
    assert (x0, y0) == (-10, -10)
    assert np.all(out[:10] == 0) and np.all(out[:, :10] == 0)  # outside the frame: black
    assert np.all(out[10:, 10:] == 200)  # inside: the frame's pixels


def test_box_at_the_bottom_right_border() -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    box = (54, 40, 64, 48)  # touches the right and bottom edges
    x0, y0, x1, y1 = context_box(box, 2.0)
    out = context_crop(rgb, box, 2.0, max_side=None)
    assert out.shape == (y1 - y0, x1 - x0, 3)
    inside = out[: 48 - y0, : 64 - x0]
    np.testing.assert_array_equal(inside, rgb[y0:, x0:])
    assert np.all(out[48 - y0 :] == 0) and np.all(out[:, 64 - x0 :] == 0)


def test_large_context_is_shrunk_to_max_side() -> None:
    rgb = np.full((400, 400, 3), 7, np.uint8)
    out = context_crop(rgb, (100, 100, 300, 300), 2.0, max_side=128)
    assert out.shape == (128, 128, 3) and out.dtype == np.uint8
    assert np.all(out[40:88, 40:88] == 7)  # the centre is the frame


@pytest.mark.parametrize("max_side", [None, 64])
def test_surroundings_blacks_out_only_the_object_square(max_side) -> None:
    rng = np.random.default_rng(0)
    frame = rng.integers(1, 256, (240, 320, 3), dtype=np.uint8)  # no black pixel in the frame
    box = (100, 80, 160, 120)  # square box: (100, 70, 160, 130), side 60; context side 120
    ctx = context_crop(frame, box, 2.0, max_side)
    out = surroundings(ctx, box, 2.0)
    assert out.shape == ctx.shape and ctx.min() > 0  # the context box lies inside the frame
    black = (out == 0).all(axis=2)
    k = ctx.shape[0] / 120
    # the object's square: from 30 to 90 in the context box, scaled
    a0, a1 = int(np.floor(30 * k)), int(np.ceil(90 * k))
    assert black[a0:a1, a0:a1].all()
    assert black.sum() == (a1 - a0) ** 2  # nothing else
    keep = ~black
    assert (out[keep] == ctx[keep]).all()
    if max_side is None:
        assert (out[:30] == frame[70 - 30 : 70, 100 - 30 : 160 + 30]).all()


def test_surroundings_of_a_box_at_the_border_keeps_the_black_padding() -> None:
    frame = np.full((100, 100, 3), 200, np.uint8)
    box = (0, 0, 20, 20)
    out = surroundings(context_crop(frame, box, 3.0), box, 3.0)
    assert out.shape == (60, 60, 3)
    assert (out[:20] == 0).all() and (out[:, :20] == 0).all()  # outside the frame
    assert (out[20:40, 20:40] == 0).all()  # the object
    assert (out[40:, 40:] == 200).all()  # what surrounds it


def test_surroundings_refuses_a_non_square_crop() -> None:
    with pytest.raises(ValueError, match="square RGB"):
        surroundings(np.zeros((10, 12, 3), np.uint8), (0, 0, 5, 5), 2.0)


def test_explore_with_context_keeps_the_crops_and_cuts_context_from_the_frame(room, tmp_path):
    """Same rows and crops as without context; each context crop is the frame's (re-rendered)."""
    from PIL import Image

    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig, explore, explore_renderer, frame_seed
    from simview.observe.freespace import compute_free_space
    from simview.observe.table import read_observations
    from simview.render import Camera, Pose

    fs = compute_free_space(room)
    small = dict(width=160, height=120, crops=CropConfig(min_area=60, min_side=8))
    base = ExploreConfig(spacing=0.6, headings=4, max_points=4, workers=1, **small)
    ctx = ExploreConfig(spacing=0.6, headings=4, max_points=4, workers=1, context=2.0, **small)
    explore(room, tmp_path / "a", base, free_space=fs)
    explore(room, tmp_path / "b", ctx, free_space=fs)
    a, b = read_observations(tmp_path / "a"), read_observations(tmp_path / "b")
    assert "context" not in a.column_names and len(a) == len(b) > 0
    for col in ("obs_id", "instance_id", "frame_id", "x0", "y0", "x1", "y1", "crop"):
        assert a.values(col) == b.values(col)
    for pa_, pb in zip(a.files("crop"), b.files("crop"), strict=True):
        ia, ib = np.asarray(Image.open(pa_)), np.asarray(Image.open(pb))
        assert ia.shape == ib.shape and np.abs(ia.astype(int) - ib).max() <= 1
    assert set(b.values("context_factor")) == {2.0}
    r = explore_renderer(room, ctx)
    cam = Camera(ctx.width, ctx.height, ctx.hfov)
    rows = b.table.to_pylist()
    for row, path in list(zip(rows, b.files("context"), strict=True))[:6]:
        pose = Pose(
            (row["pos_x"], row["pos_y"], row["pos_z"]), (row["qx"], row["qy"], row["qz"], row["qw"])
        )
        fr = r.render(cam, pose, seed=frame_seed(ctx, row["frame_id"]))
        want = context_crop(fr.rgb, (row["x0"], row["y0"], row["x1"], row["y1"]), 2.0)
        got = np.asarray(Image.open(path).convert("RGB"))
        assert got.shape == want.shape and np.abs(got.astype(int) - want).max() <= 1
