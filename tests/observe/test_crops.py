import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.observe.crops import CropConfig, crop_square, detect, mask_boxes, square_box


@st.composite
def frame_and_box(draw):
    w = draw(st.integers(1, 60))
    h = draw(st.integers(1, 60))
    x0 = draw(st.integers(0, w - 1))
    y0 = draw(st.integers(0, h - 1))
    x1 = draw(st.integers(x0 + 1, w))
    y1 = draw(st.integers(y0 + 1, h))
    return w, h, (x0, y0, x1, y1)


@given(frame_and_box())
@settings(max_examples=300, deadline=None)
def test_square_box_is_square_centred_and_contains_box(fb):
    _, _, box = fb
    x0, y0, x1, y1 = box
    sx0, sy0, sx1, sy1 = square_box(box)
    side = max(x1 - x0, y1 - y0)
    assert sx1 - sx0 == side and sy1 - sy0 == side
    assert sx0 <= x0 and sy0 <= y0 and sx1 >= x1 and sy1 >= y1
    # centred: the margins on the two sides differ by at most one pixel
    assert 0 <= (sx1 - x1) - (x0 - sx0) <= 1
    assert 0 <= (sy1 - y1) - (y0 - sy0) <= 1


@given(frame_and_box(), st.integers(0, 2**31 - 1))
@settings(max_examples=300, deadline=None)
def test_crop_is_square_with_black_padding_outside_frame(fb, seed):
    w, h, box = fb
    rng = np.random.default_rng(seed)
    rgb = rng.integers(1, 256, size=(h, w, 3), dtype=np.uint8)  # no black pixel in the frame
    sq = square_box(box)
    crop = crop_square(rgb, sq)
    side = sq[2] - sq[0]
    assert crop.shape == (side, side, 3)
    # brute force: every crop pixel is the frame pixel it covers, or black outside the frame
    for cy in range(side):
        for cx in range(side):
            fx, fy = sq[0] + cx, sq[1] + cy
            if 0 <= fx < w and 0 <= fy < h:
                assert (crop[cy, cx] == rgb[fy, fx]).all()
            else:
                assert (crop[cy, cx] == 0).all()


@given(st.integers(8, 50), st.integers(8, 50), st.data())
@settings(max_examples=200, deadline=None)
def test_boxes_at_every_border_are_flagged_truncated(w, h, data):
    # a rectangle of id 5 anywhere, including touching any border
    x0 = data.draw(st.integers(0, w - 1))
    x1 = data.draw(st.integers(x0 + 1, w))
    y0 = data.draw(st.integers(0, h - 1))
    y1 = data.draw(st.integers(y0 + 1, h))
    inst = np.zeros((h, w), np.int32)
    inst[y0:y1, x0:x1] = 5
    dets = detect(inst, {5: "chair"}, CropConfig(min_area=1, min_side=1))
    assert len(dets) == 1
    d = dets[0]
    assert d.bbox == (x0, y0, x1, y1)
    assert d.mask_area == (x1 - x0) * (y1 - y0)
    assert d.truncated == (x0 == 0 or y0 == 0 or x1 == w or y1 == h)
    rgb = np.full((h, w, 3), 7, np.uint8)
    crop = crop_square(rgb, d.square)
    assert crop.shape[0] == crop.shape[1] == max(x1 - x0, y1 - y0)


@given(st.integers(0, 2**31 - 1))
@settings(max_examples=60, deadline=None)
def test_mask_boxes_equal_brute_force(seed):
    rng = np.random.default_rng(seed)
    inst = rng.integers(0, 6, size=(17, 23)).astype(np.int32) * rng.integers(0, 2, size=(17, 23))
    inst = inst.astype(np.int32)
    got = mask_boxes(inst, min_area=3)
    want = {}
    for i in range(1, 6):
        ys, xs = np.nonzero(inst == i)
        if len(ys) >= 3:
            want[i] = ((xs.min(), ys.min(), xs.max() + 1, ys.max() + 1), len(ys))
    assert got == want


def test_filters_skip_structural_unknown_small_and_thin():
    inst = np.zeros((100, 100), np.int32)
    inst[10:40, 10:40] = 1  # wall → skipped
    inst[50:80, 50:80] = 2  # chair → kept
    inst[0:30, 60:90] = 3  # not in the map → unknown → skipped
    inst[85:100, 0:5] = 4  # 75 px < min area
    inst[45:95, 20:30] = 6  # 500 px but 10 px wide < min side
    cats = {1: "wall", 2: "chair", 4: "tv", 6: "plant"}
    cfg = CropConfig(min_area=100, min_side=12)
    assert [d.instance_id for d in detect(inst, cats, cfg)] == [2]
    cfg2 = CropConfig(skip_categories=(), min_area=1, min_side=1)
    assert [d.instance_id for d in detect(inst, cats, cfg2)] == [1, 2, 3, 4, 6]
    assert detect(inst, cats, cfg2, only=4)[0].truncated  # touches bottom and left borders


def test_square_box_rejects_empty():
    with pytest.raises(ValueError):
        square_box((3, 3, 3, 5))
