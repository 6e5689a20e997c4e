"""Shortest paths on an 8-connected occupancy grid (A*).

The grid is the free-space map of :mod:`simview.observe.freespace`: ``True`` = a cell where the
robot (its radius already accounted for) fits. Moves go to the 8 neighbours; a diagonal move
costs √2 cells and is allowed only when both orthogonal neighbours are free, so a path never
cuts a corner of an obstacle. Costs are in cells; multiply by the cell size for metres.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

_SQRT2 = math.sqrt(2.0)
_MOVES = [
    (-1, 0, 1.0),
    (1, 0, 1.0),
    (0, -1, 1.0),
    (0, 1, 1.0),
    (-1, -1, _SQRT2),
    (-1, 1, _SQRT2),
    (1, -1, _SQRT2),
    (1, 1, _SQRT2),
]


def _octile(a: tuple[int, int], b: tuple[int, int]) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return (dr + dc) + (_SQRT2 - 2.0) * min(dr, dc)


def astar(
    free: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> tuple[list[tuple[int, int]], float] | None:
    """Optimal 8-connected path from ``start`` to ``goal`` (cells as (row, col)).

    Args:
        free: (R, C) bool grid, True = traversable.
        start: start cell.
        goal: goal cell.

    Returns:
        (cells from start to goal inclusive, length in cells), or None when unreachable or an
        end point is not free.
    """
    rows, cols = free.shape
    for r, c in (start, goal):
        if not (0 <= r < rows and 0 <= c < cols) or not free[r, c]:
            return None
    if start == goal:
        return [start], 0.0
    g = {start: 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    heap: list[tuple[float, float, tuple[int, int]]] = [(_octile(start, goal), 0.0, start)]
    closed: set[tuple[int, int]] = set()
    while heap:
        _, gc, cur = heapq.heappop(heap)
        if cur in closed:
            continue
        if cur == goal:
            path = [cur]
            while path[-1] in parent:
                path.append(parent[path[-1]])
            return path[::-1], gc
        closed.add(cur)
        r, c = cur
        for dr, dc, w in _MOVES:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or not free[nr, nc]:
                continue
            if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                continue
            ng = gc + w
            nxt = (nr, nc)
            if ng < g.get(nxt, math.inf) - 1e-12:
                g[nxt] = ng
                parent[nxt] = cur
                heapq.heappush(heap, (ng + _octile(nxt, goal), ng, nxt))
    return None


def distance_field(free: np.ndarray, sources: list[tuple[int, int]]) -> np.ndarray:
    """Geodesic distance in cells from the nearest source to every cell (Dijkstra, same moves).

    Runs SciPy's compiled Dijkstra on the grid graph (4 orthogonal edges of cost 1, diagonal
    edges of cost √2 where both orthogonal neighbours are free); :func:`distance_field_reference`
    is the plain-Python version it is tested against.

    Returns:
        (R, C) float64 distances; inf where unreachable or not free.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    free = np.asarray(free, dtype=bool)
    rows, cols = free.shape
    dist = np.full(free.shape, np.inf)
    src = [r * cols + c for r, c in sources if 0 <= r < rows and 0 <= c < cols and free[r, c]]
    if not src:
        return dist
    idx = np.arange(rows * cols).reshape(rows, cols)
    heads, tails, weights = [], [], []
    for dr, dc, w in _MOVES:
        if dr < 0 or (dr == 0 and dc < 0):
            continue  # each undirected edge once: moves (0, 1), (1, -1), (1, 0), (1, 1)
        r0, r1 = 0, rows - dr
        c0, c1 = max(0, -dc), cols - max(0, dc)
        a = free[r0:r1, c0:c1]
        b = free[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        ok = a & b
        if dr and dc:  # no corner cutting: both orthogonal neighbours free
            ok &= free[r0 + dr : r1 + dr, c0:c1] & free[r0:r1, c0 + dc : c1 + dc]
        heads.append(idx[r0:r1, c0:c1][ok])
        tails.append(idx[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
        weights.append(np.full(int(ok.sum()), w))
    u, v, cost = np.concatenate(heads), np.concatenate(tails), np.concatenate(weights)
    graph = coo_matrix((cost, (u, v)), shape=(rows * cols, rows * cols)).tocsr()
    d = dijkstra(graph, directed=False, indices=sorted(set(src)), min_only=True)
    dist = d.reshape(rows, cols)
    dist[~free] = np.inf
    return dist


def distance_field_reference(free: np.ndarray, sources: list[tuple[int, int]]) -> np.ndarray:
    """Plain-Python Dijkstra with the same moves as :func:`astar` (reference for tests)."""
    rows, cols = free.shape
    dist = np.full(free.shape, np.inf)
    heap: list[tuple[float, int, int]] = []
    for r, c in sources:
        if 0 <= r < rows and 0 <= c < cols and free[r, c]:
            dist[r, c] = 0.0
            heap.append((0.0, r, c))
    heapq.heapify(heap)
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc, w in _MOVES:
            nr, nc = r + dr, c + dc
            if not (0 <= nr < rows and 0 <= nc < cols) or not free[nr, nc]:
                continue
            if dr and dc and not (free[r + dr, c] and free[r, c + dc]):
                continue
            nd = d + w
            if nd < dist[nr, nc] - 1e-12:
                dist[nr, nc] = nd
                heapq.heappush(heap, (nd, nr, nc))
    return dist


def path_length(cells: list[tuple[int, int]]) -> float:
    """Length in cells of a polyline through cell centres."""
    return float(
        sum(
            math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(cells[:-1], cells[1:], strict=True)
        )
    )
