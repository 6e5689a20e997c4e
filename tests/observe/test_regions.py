import pytest
from hypothesis import given
from hypothesis import strategies as st

from simview.errors import SimViewError
from simview.observe.regions import (
    DEFAULT_REGIONS,
    RegionConfig,
    candidate_regions,
    check_box,
    parse_box,
)


@given(st.integers(1, 3000), st.integers(1, 3000))
def test_regions_lie_inside_the_image_whole_image_first_no_duplicates(w, h):
    regs = candidate_regions(w, h)
    assert regs[0] == (0, 0, w, h)
    assert len(set(regs)) == len(regs) <= DEFAULT_REGIONS
    for x0, y0, x1, y1 in regs:
        assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
    for x0, y0, x1, y1 in regs[1:]:
        assert x1 - x0 == y1 - y0  # the candidate regions are squares


def test_default_set_has_twenty_regions_and_covers_the_corners():
    regs = candidate_regions(512, 384)
    assert len(regs) == DEFAULT_REGIONS == 20
    # the offset squares reach into each quadrant
    centres = [((x0 + x1) / 2, (y0 + y1) / 2) for x0, y0, x1, y1 in regs[4:]]
    assert any(cx < 200 and cy < 150 for cx, cy in centres)
    assert any(cx > 312 and cy > 234 for cx, cy in centres)


def test_region_config_refuses_bad_scales():
    with pytest.raises(SimViewError, match="scales"):
        RegionConfig(centred=(1.5,))
    with pytest.raises(SimViewError, match="shift"):
        RegionConfig(shift=0.6)


def test_boxes_parse_clip_and_refuse_outside():
    assert parse_box(" 1, 2,30 ,40") == (1, 2, 30, 40)
    for bad in ("1,2,3", "a,b,c,d", "1,2,3,4,5", ""):
        with pytest.raises(SimViewError, match="x0,y0,x1,y1"):
            parse_box(bad)
    assert check_box((-10, -5, 50, 60), 40, 30, "p.jpg") == (0, 0, 40, 30)
    with pytest.raises(SimViewError, match="outside the 40x30 image"):
        check_box((50, 0, 60, 10), 40, 30, "p.jpg")
    with pytest.raises(SimViewError, match="empty"):
        check_box((5, 5, 5, 9), 40, 30, "p.jpg")
