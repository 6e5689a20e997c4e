import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.nav.astar import astar, distance_field, distance_field_reference, path_length
from simview.nav.metrics import spl, summarise


def test_open_grid_octile_optimal():
    free = np.ones((10, 10), bool)
    path, cost = astar(free, (0, 0), (3, 7))
    assert path[0] == (0, 0) and path[-1] == (3, 7)
    assert math.isclose(cost, 3 * math.sqrt(2) + 4)
    assert math.isclose(path_length(path), cost)


def test_wall_with_gap_forces_detour():
    free = np.ones((5, 7), bool)
    free[:4, 3] = False  # wall with a gap at the bottom row
    path, cost = astar(free, (0, 0), (0, 6))
    assert all(free[r, c] for r, c in path)
    assert (4, 3) in path
    # (0,0)->(4,2): 2 diagonals + 2 straight; the diagonal into the gap would cut the wall's
    # corner, so (4,2)->(4,3)->(4,4) straight; then mirror: 4*sqrt(2) + 6 in all.
    assert math.isclose(cost, 4 * math.sqrt(2) + 6)


def test_no_corner_cutting():
    free = np.array([[1, 0], [0, 1]], bool)
    assert astar(free, (0, 0), (1, 1)) is None


def test_unreachable_and_blocked_endpoints():
    free = np.ones((3, 3), bool)
    free[:, 1] = False
    assert astar(free, (0, 0), (0, 2)) is None
    assert astar(free, (0, 1), (0, 0)) is None


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_astar_equals_dijkstra(seed):
    rng = np.random.default_rng(seed)
    free = rng.random((12, 12)) > 0.3
    cells = np.argwhere(free)
    if len(cells) < 2:
        return
    a, b = (tuple(int(v) for v in cells[i]) for i in rng.choice(len(cells), 2, replace=False))
    d = distance_field(free, [a])
    res = astar(free, a, b)
    if np.isinf(d[b]):
        assert res is None
    else:
        assert res is not None
        path, cost = res
        assert math.isclose(cost, d[b], abs_tol=1e-9)
        assert math.isclose(path_length(path), cost, abs_tol=1e-9)
        for (r0, c0), (r1, c1) in zip(path[:-1], path[1:], strict=True):
            assert max(abs(r0 - r1), abs(c0 - c1)) == 1


def test_spl_hand_cases():
    assert spl(False, 5.0, 5.0) == 0.0
    assert spl(True, 5.0, 5.0) == 1.0
    assert spl(True, 5.0, 10.0) == 0.5
    assert spl(True, 5.0, 4.0) == 1.0  # shorter than shortest (goal region reached early)
    s = summarise([True, False], [0.5, 0.0], [0.4, 3.0])
    assert s["success"] == 0.5 and s["spl"] == 0.25 and math.isclose(s["final_distance"], 1.7)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 4))
def test_distance_field_equals_python_dijkstra(seed, n_sources):
    rng = np.random.default_rng(seed)
    shape = tuple(int(v) for v in rng.integers(1, 16, 2))
    free = rng.random(shape) > 0.35
    sources = [tuple(int(v) for v in rng.integers(-1, max(shape) + 1, 2)) for _ in range(n_sources)]
    got = distance_field(free, sources)
    want = distance_field_reference(free, sources)
    np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], atol=1e-9)
