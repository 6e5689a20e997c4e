"""Render benchmark: frames/s of a whole frame (RGB + depth + ids) vs a bare ray cast.

Usage:
    python bench/render.py [--scene DIR] [--views 12] [--passes 3] [--json OUT.json]

Whole frames are timed with the old directional Lambert shading and with the room lighting
(ceiling lights with shadow rays, plus the per-frame camera variation that exploration uses);
``lit_cost`` is the lit frame's time over the directional frame's, measured interleaved in the
same process, which is what exploring and goal-image rendering pay on top of the old renderer.

Scene: ``--scene DIR`` (any HM3D-layout scene), else the default home
(``simview.scene.generate.generate_home(0)``), else a textured box room built here.
Both timings use the same poses in the same run, interleaved, so the ratio is fair even on a
busy machine. Also measures whether splitting one frame's rays over 2 threads speeds embreex up
(it does only if embreex releases the GIL while tracing).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np

from simview.render import Camera, PhotoVariation, Pose, Renderer
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene

SIZES = ((320, 240), (640, 480))


def box_room(seed: int = 0) -> Scene:
    """A 8 m x 6 m textured room with 40 textured or flat pieces of 'furniture'."""
    rng = np.random.default_rng(seed)
    b = MeshBuilder("box-room")
    tex = [
        b.add_material(
            Material(
                np.full(3, 150, np.uint8), texture=rng.integers(0, 256, (256, 256, 3), np.uint8)
            )
        )
        for _ in range(8)
    ]
    flat = [b.add_material(Material(rng.integers(0, 256, 3).astype(np.uint8))) for _ in range(4)]
    b.add_box((0, -0.05, 0), (8, 0.1, 6), b.add_instance("floor"), tex[0], uv_scale=0.5)
    b.add_box((0, 2.65, 0), (8, 0.1, 6), b.add_instance("ceiling"), tex[1], uv_scale=0.5)
    wall = b.add_instance("wall")
    for c, s in [
        ((4.05, 1.3, 0), (0.1, 2.6, 6)),
        ((-4.05, 1.3, 0), (0.1, 2.6, 6)),
        ((0, 1.3, 3.05), (8, 2.6, 0.1)),
        ((0, 1.3, -3.05), (8, 2.6, 0.1)),
    ]:
        b.add_box(c, s, wall, tex[2], uv_scale=0.7)
    for k in range(40):
        iid = b.add_instance(["chair", "table", "couch", "plant"][k % 4])
        pos = (rng.uniform(-3.5, 3.5), 0.0, rng.uniform(-2.5, 2.5))
        mat = tex[3 + k % 5] if k % 3 else flat[k % 4]
        if k % 4 == 3:
            b.add_sphere((pos[0], 0.5, pos[2]), 0.3, iid, mat, rings=12, segments=24)
        else:
            size = rng.uniform(0.3, 1.0, 3)
            b.add_box(
                (pos[0], size[1] / 2, pos[2]),
                size,
                iid,
                mat,
                yaw_deg=float(rng.uniform(0, 90)),
                uv_scale=0.3,
            )
    return b.build()


def load(scene_dir: str | None) -> tuple[Scene, str]:
    if scene_dir:
        from simview.scene.hm3d_io import load_scene

        return load_scene(scene_dir), f"scene {scene_dir}"
    try:
        from simview.scene.generate import generate_home
    except ImportError:
        return box_room(), "fallback box room (simview.scene.generate not available)"
    t = time.perf_counter()
    scene = generate_home(0)
    return scene, f"default home (generate_home(0), {time.perf_counter() - t:.1f} s to generate)"


def poses(scene: Scene, n: int, seed: int = 0) -> list[Pose]:
    """Eye-height poses inside the inner 70% of the bounds, random yaw and small pitch."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * 0.7
    out = []
    for _ in range(n):
        x, z = mid[0] + rng.uniform(-1, 1) * half[0], mid[2] + rng.uniform(-1, 1) * half[2]
        y = min(lo[1] + 1.3, hi[1] - 0.1)
        out.append(Pose.from_yaw_pitch((x, y, z), rng.uniform(0, 360), rng.uniform(-15, 5)))
    return out


def timed(fn, *args) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of one call."""
    c, t = time.process_time(), time.perf_counter()
    fn(*args)
    return time.perf_counter() - t, time.process_time() - c


def bench_size(
    r: Renderer, lit: Renderer, cam: Camera, views: list[Pose], passes: int
) -> dict[str, float]:
    r.render(cam, views[0])  # warm up (and cache the camera's rays)
    lit.render(cam, views[0], seed=0)
    cast = np.zeros(2)
    full = np.zeros(2)
    lit_t = np.zeros(2)
    for k in range(passes):
        for i, p in enumerate(views):  # interleaved, so load changes hit all alike
            cast += timed(r.cast_camera, cam, p)
            full += timed(r.render, cam, p)
            lit_t += timed(partial(lit.render, seed=(k, i)), cam, p)
    hit_share = [float((r.cast_camera(cam, p)[0].face >= 0).mean()) for p in views]
    n = passes * len(views)
    return {
        "cast_fps": n / cast[0],
        "frame_fps": n / full[0],
        "ratio": cast[0] / full[0],
        "lit_fps": n / lit_t[0],
        "lit_cost": lit_t[0] / full[0],
        "lit_cost_cpu": lit_t[1] / full[1],
        "cast_fps_cpu": n / cast[1],
        "frame_fps_cpu": n / full[1],
        "ratio_cpu": cast[1] / full[1],
        "cpu_per_wall": (cast[1] + full[1]) / (cast[0] + full[0]),
        "mrays_per_s": n * cam.width * cam.height / cast[0] / 1e6,
        "hit_share": float(np.mean(hit_share)),
    }


def gil_released(r: Renderer, cam: Camera, pose: Pose) -> float:
    """Share of a pure-Python loop's standalone speed it keeps while another thread casts rays.

    Near 0 means the cast holds the GIL; well above 0 means embreex releases it.
    """
    import threading

    from simview.render.camera import quat_to_matrix

    d = cam.ray_directions().reshape(-1, 3) @ quat_to_matrix(pose.rotation).T.astype(np.float32)
    d = np.ascontiguousarray(d, np.float32)
    o = np.ascontiguousarray(np.broadcast_to(np.asarray(pose.position, np.float32), d.shape))
    done = threading.Event()

    def work() -> None:
        for _ in range(3):
            r.cast(o, d)
        done.set()

    th = threading.Thread(target=work)
    t0 = time.perf_counter()
    th.start()
    busy = 0
    while not done.is_set():
        busy += 1
    th.join()
    el = time.perf_counter() - t0
    alone, t0 = 0, time.perf_counter()
    ev = threading.Event()
    while time.perf_counter() - t0 < el:
        alone += 1
        ev.is_set()
    return busy / max(alone, 1)


def bench_threads(r: Renderer, cam: Camera, views: list[Pose], passes: int) -> dict[str, float]:
    """One frame's rays in one call vs split in two halves cast on 2 threads."""
    rays = []
    for p in views:
        from simview.render.camera import quat_to_matrix

        d = cam.ray_directions().reshape(-1, 3) @ quat_to_matrix(p.rotation).T.astype(np.float32)
        o = np.broadcast_to(np.asarray(p.position, np.float32), d.shape).copy()
        rays.append((o, np.ascontiguousarray(d, np.float32)))
    pool = ThreadPoolExecutor(2)

    def split(o: np.ndarray, d: np.ndarray) -> None:
        h = len(d) // 2
        a = pool.submit(r.cast, o[:h], d[:h])
        b = pool.submit(r.cast, o[h:], d[h:])
        a.result()
        b.result()

    split(*rays[0])
    t1 = t2 = 0.0
    c1 = c2 = 0.0
    for _ in range(passes):
        for o, d in rays:
            c, t = time.process_time(), time.perf_counter()
            r.cast(o, d)
            t1 += time.perf_counter() - t
            c1 += time.process_time() - c
            c, t = time.process_time(), time.perf_counter()
            split(o, d)
            t2 += time.perf_counter() - t
            c2 += time.process_time() - c
    pool.shutdown()
    return {
        "one_thread_s": t1,
        "two_threads_s": t2,
        "speedup": t1 / t2,
        "cpu_per_wall_1": c1 / t1,
        "cpu_per_wall_2": c2 / t2,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--scene", default=None, help="HM3D-layout scene directory (default: the default home)"
    )
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--passes", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args(argv)

    scene, what = load(args.scene)
    textured = sum(m.texture is not None for m in scene.materials)
    print(
        f"{what}: {len(scene.faces)} triangles, "
        f"{len(scene.materials)} materials ({textured} textured)"
    )
    t = time.perf_counter()
    r = Renderer(scene)
    print(
        f"BVH build + per-face tables: {time.perf_counter() - t:.2f} s; "
        f"cpus visible: {os.cpu_count()}"
    )
    t = time.perf_counter()
    lit = Renderer(scene, lighting="rooms", photo=PhotoVariation())
    print(
        f"room lighting: {len(lit.lights)} ceiling lights, placed and built in "
        f"{time.perf_counter() - t:.2f} s"
    )
    views = poses(scene, args.views)
    results: dict[str, object] = {
        "scene": what,
        "triangles": int(len(scene.faces)),
        "lights": len(lit.lights),
    }
    for w, h in SIZES:
        res = bench_size(r, lit, Camera(w, h, 79.0), views, args.passes)
        results[f"{w}x{h}"] = res
        print(
            f"{w}x{h}: bare cast {res['cast_fps']:.1f} frames/s "
            f"({res['mrays_per_s']:.2f} Mrays/s), whole frame {res['frame_fps']:.1f} frames/s, "
            f"ratio whole/bare {res['ratio']:.0%} wall, "
            f"{res['ratio_cpu']:.0%} CPU time (CPU/wall {res['cpu_per_wall']:.2f}; "
            f"hits {res['hit_share']:.0%} of pixels)"
        )
        print(
            f"{w}x{h}: lit (room lights + shadows) {res['lit_fps']:.1f} frames/s, "
            f"cost x{res['lit_cost']:.2f} of the directional frame wall "
            f"(x{res['lit_cost_cpu']:.2f} CPU time)"
        )
    th = bench_threads(r, Camera(640, 480, 79.0), views, args.passes)
    th["gil_loop_share"] = gil_released(r, Camera(640, 480, 79.0), views[0])
    results["threads_640x480"] = th
    print(
        f"640x480 rays split over 2 threads: speedup x{th['speedup']:.2f} "
        f"(CPU time / wall time: 1 thread {th['cpu_per_wall_1']:.2f}, "
        f"2 threads {th['cpu_per_wall_2']:.2f}); "
        f"a Python loop keeps {th['gil_loop_share']:.0%} of its speed during a cast "
        f"({'GIL released' if th['gil_loop_share'] > 0.2 else 'GIL held'})"
    )
    # the floor is judged on CPU time, which a busy shared machine does not distort
    floor_ok = all(results[f"{w}x{h}"]["ratio_cpu"] >= 0.5 for w, h in SIZES)  # type: ignore[index]
    print(f"floor (whole frame >= 50% of bare cast, CPU time): {'met' if floor_ok else 'NOT met'}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0 if floor_ok else 1


if __name__ == "__main__":
    sys.exit(main())
