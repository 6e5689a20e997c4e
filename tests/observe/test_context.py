"""Context crops follow the crop geometry rules: square, centred, black outside the frame."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from simview.observe.context import context_box, context_crop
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
