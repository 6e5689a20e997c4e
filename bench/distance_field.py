"""Benchmark the navigation distance field: SciPy's Dijkstra vs the plain-Python reference.

Times :func:`simview.nav.astar.distance_field` (compiled ``scipy.sparse.csgraph.dijkstra`` on
the grid graph) against :func:`~simview.nav.astar.distance_field_reference` (``heapq``) on a
home's free-space map, in one process, alternating, from a single source cell and from a goal
region of cells, and checks they agree. By default the map of the default home (seed 0) is
computed first (a few seconds)::

    python bench/distance_field.py [--free-space DIR_OR_NPY] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--free-space", type=Path, default=None, help="free_space.npy or its directory")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)

    from simview.nav.astar import distance_field, distance_field_reference
    from simview.observe.freespace import FreeSpace, compute_free_space

    if args.free_space is not None:
        fs = FreeSpace.load(args.free_space)
    else:
        from simview.scene.generate import generate_home

        fs = compute_free_space(generate_home(0))
    grid = fs.grid
    cells = np.argwhere(grid)
    rng = np.random.default_rng(0)
    single = [tuple(int(v) for v in cells[rng.integers(len(cells))])]
    centre = cells[rng.integers(len(cells))]
    region = [tuple(int(v) for v in c) for c in cells if np.abs(c - centre).max() <= 5]
    out: dict[str, object] = {"grid": list(grid.shape), "free_cells": int(grid.sum())}
    for name, src in (("single source", single), (f"region of {len(region)} cells", region)):
        fast, ref = [], []
        for _ in range(args.rounds):
            t = time.perf_counter()
            a = distance_field(grid, src)
            fast.append(time.perf_counter() - t)
            t = time.perf_counter()
            b = distance_field_reference(grid, src)
            ref.append(time.perf_counter() - t)
            fin = np.isfinite(b)
            assert np.array_equal(fin, np.isfinite(a)) and np.allclose(a[fin], b[fin], atol=1e-9)
        f, r = float(np.median(fast)), float(np.median(ref))
        out[name] = {"scipy_s": round(f, 4), "python_s": round(r, 3), "speedup": round(r / f, 1)}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
