"""Benchmark `simview explore`: frames/s and crops/s on a seeded subset of exploration points.

    python bench/explore.py [--scene home:0 | SCENE_DIR] [--max-points 24] [--workers 2]

Prints one line per measurement and an estimate of the full run (all points) at that rate.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time

from simview.cli.observe import load_scene_spec
from simview.observe.explore import ExploreConfig, exploration_points, explore
from simview.observe.freespace import compute_free_space


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument(
        "--scene", default="home:0", help="scene directory or home:SEED (default home:0)"
    )
    p.add_argument("--max-points", type=int, default=24)
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    t = time.perf_counter()
    scene, scene_dir = load_scene_spec(args.scene)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    fs = compute_free_space(scene)
    t_fs = time.perf_counter() - t
    n_points = len(exploration_points(fs, 0.30))
    print(
        f"scene {scene.name}: {len(scene.faces)} triangles, {len(scene.instances)} instances, "
        f"load {t_load:.2f} s; free space {fs.area_m2:.1f} m² ({fs.shape[0]}x{fs.shape[1]} cells) "
        f"in {t_fs:.2f} s; {n_points} points at 0.30 m -> {n_points * 12} frames at defaults"
    )
    for w in args.workers:
        cfg = ExploreConfig(max_points=args.max_points, seed=args.seed, workers=w)
        with tempfile.TemporaryDirectory() as d:
            res = explore(scene, d, cfg, free_space=fs, scene_dir=scene_dir)
        s = res.summary
        est = n_points * 12 / s["frames_per_s"] + t_fs  # type: ignore[operator]
        print(
            f"workers={w}: {res.frames} frames 640x480, {res.crops} crops: "
            f"{s['frames_per_s']:.2f} frames/s, {s['crops_per_s']:.2f} crops/s; "
            f"full default run ~ {est / 60:.1f} min"
        )
        print(
            json.dumps(
                {
                    "workers": w,
                    "frames": res.frames,
                    "crops": res.crops,
                    "frames_per_s": s["frames_per_s"],
                    "crops_per_s": s["crops_per_s"],
                }
            )
        )


if __name__ == "__main__":
    main()
