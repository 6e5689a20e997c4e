"""The number validators: each returns a plain value or raises one SimViewError line naming it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simview import validate
from simview.errors import SimViewError


def one_line_error(fn, *args, name="the parameter", **kw) -> str:
    with pytest.raises(SimViewError) as e:
        fn(*args, **kw)
    msg = str(e.value)
    assert name in msg and "\n" not in msg
    return msg


@pytest.mark.parametrize(
    "bad", [math.inf, -math.inf, math.nan, "1.0", None, True, [1.0], 10**400, np.float64("nan")]
)
def test_finite_refuses_non_finite_and_non_numbers(bad):
    one_line_error(validate.finite, bad, "--spacing", name="--spacing")


def test_finite_accepts_numbers_and_returns_float():
    for v in (0, 3, -2.5, np.float32(1.5), np.int64(7)):
        out = validate.finite(v, "x")
        assert type(out) is float and out == float(v)


def test_positive_non_negative_in_range():
    assert validate.positive(0.5, "x") == 0.5
    one_line_error(validate.positive, 0.0, "--yaw", name="--yaw")
    one_line_error(validate.positive, math.inf, "--yaw", name="--yaw")
    assert validate.non_negative(0, "x") == 0.0
    one_line_error(validate.non_negative, -1e-9, "x", name="x")
    assert validate.in_range(180, "hfov", 0, 180) == 180.0
    msg = one_line_error(
        validate.in_range, 180, "hfov", 0, 180, lo_open=True, hi_open=True, unit="degrees",
        name="hfov",
    )  # fmt: skip
    assert "(0, 180) degrees" in msg
    one_line_error(validate.in_range, 0, "hfov", 0, 180, lo_open=True, name="hfov")


def test_integer():
    assert validate.integer(512.0, "h") == 512 and type(validate.integer(512.0, "h")) is int
    assert validate.integer(np.int32(3), "h") == 3
    for bad in (1.5, "3", True, None, math.inf, math.nan):
        one_line_error(validate.integer, bad, "h", name="h")
    one_line_error(validate.integer, 0, "h", min_value=1, name="h")
    one_line_error(validate.integer, 11, "h", max_value=10, name="h")


def test_frame_size_has_an_upper_bound():
    assert validate.frame_size(640, 480) == (640, 480)
    assert validate.frame_size(4096, 4096) == (4096, 4096)
    side = validate.MAX_FRAME_SIDE
    assert validate.frame_size(side, validate.MAX_FRAME_PIXELS // side) == (side, 2048)
    for w, h in ((side + 1, 1), (1, side + 1), (4097, 4096), (0, 10), (10, -1), (64.5, 48)):
        one_line_error(validate.frame_size, w, h, "--size", name="--size")
    # the 74 GiB case of an episode file: refused before anything is allocated
    msg = one_line_error(validate.frame_size, 100_000, 100_000, "image_dimensions", name="image_")
    assert "limit" in msg


def test_vector_and_quaternion():
    assert validate.vector([1, 2, 3], 3, "p") == (1.0, 2.0, 3.0)
    assert validate.vector(np.array([1.0, 2.0]), 2, "p") == (1.0, 2.0)
    for bad in ([1, 2], [1, 2, math.nan], [1, "2", 3], "abc", None, {"x": 1}):
        one_line_error(validate.vector, bad, 3, "position", name="position")
    q = validate.unit_quaternion([0, 0, 0, 1.0005], "rotation")
    assert math.isclose(math.sqrt(sum(v * v for v in q)), 1.0)
    one_line_error(validate.unit_quaternion, [0, 0.5, 0, 0.5], "rotation", name="rotation")


def test_rotation_matrix():
    c, s = math.cos(0.3), math.sin(0.3)
    r = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    np.testing.assert_allclose(validate.rotation_matrix(r, "R"), r)
    assert "not orthonormal" in one_line_error(
        validate.rotation_matrix, np.eye(3) * 2, "R", name="R"
    )
    assert "determinant -1" in one_line_error(
        validate.rotation_matrix, np.diag([1.0, 1.0, -1.0]), "R", name="R"
    )
    one_line_error(validate.rotation_matrix, np.full((3, 3), np.nan), "R", name="R")
    one_line_error(validate.rotation_matrix, np.eye(4), "R", name="R")


def test_number_array():
    np.testing.assert_array_equal(validate.number_array([[1, 2], [3, 4]], "m"), [[1, 2], [3, 4]])
    for bad in ([[1, 2], [3]], [["a"]], [[None]], [[True, False]], [[math.inf]]):
        one_line_error(validate.number_array, bad, "m", name="m")
    one_line_error(validate.number_array, [1, 2], "m", shape=(2, 2), name="m")


def test_int_array():
    out = validate.int_array([1, 2.0, 3], "segIndices")
    assert out.dtype == np.int64 and out.tolist() == [1, 2, 3]
    assert validate.int_array([], "s").tolist() == []
    for bad in ([1.5], ["1"], [None], [[1, 2]], [True], [10**30], [math.nan], 7):
        one_line_error(validate.int_array, bad, "segIndices", name="segIndices")
    msg = one_line_error(validate.int_array, [0, 5, -1], "faces", min_value=0, name="faces[2]")
    assert "-1" in msg
    one_line_error(validate.int_array, [0, 9], "faces", max_value=8, name="faces[1]")


ANY_JSON = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=3), children)
    ),
    max_leaves=12,
)


@settings(max_examples=150, deadline=None)
@given(ANY_JSON)
def test_every_validator_returns_or_raises_simview_error(value):
    checks = [
        lambda v: validate.finite(v, "x"),
        lambda v: validate.positive(v, "x"),
        lambda v: validate.in_range(v, "x", 0, 1),
        lambda v: validate.integer(v, "x", min_value=0),
        lambda v: validate.vector(v, 3, "x"),
        lambda v: validate.unit_quaternion(v, "x"),
        lambda v: validate.rotation_matrix(v, "x"),
        lambda v: validate.number_array(v, "x"),
        lambda v: validate.int_array(v, "x", min_value=0),
        lambda v: validate.frame_size(v, v, "x"),
    ]
    for check in checks:
        try:
            check(value)
        except SimViewError as e:
            assert "\n" not in str(e)


def test_project_errors_are_one_line_whatever_they_quote():
    from simview.errors import SimViewError

    e = SimViewError("cannot read x (ArrowInvalid: bad\n  footer\r\nmore)")
    assert str(e) == "cannot read x (ArrowInvalid: bad footer more)"
    assert str(SimViewError("plain")) == "plain"
