"""Colour-pass benchmark: the compiled lit colour pass against its NumPy reference.

Usage:
    python bench/shading.py [--scene DIR] [--points 8] [--strides 1 2 3] [--json OUT.json]

Frames are exploration frames of one home at the paper's settings (640x480, 12 headings, points
picked evenly over the 0.30 m grid), each traced once; then, interleaved per frame in this
process, the pixels the crops read (``simview explore``'s mask) are coloured by

- ``numpy``: the reference, ``Renderer.albedo`` × ``Renderer.room_shade`` × the frame's gain
  (every pixel traces its own shadow rays, one Embree call per light), as frames were coloured
  before simview/render/shading.py;
- ``stride S``: :func:`simview.render.shading.shade_rooms` with shadow rays at anchors every S
  pixels (1: every pixel's own).

It reports CPU ms per frame (this process), shadow rays per frame, the ratio to ``numpy``, and
the share of crop pixels that differ from the reference (by more than 0 and by more than 2
levels); ``stride 2 (embreex)`` is the renderer's default pass with its rays queried through
embreex's binding instead of Embree called directly (:mod:`simview.render.embree`). Beside it,
each frame's primary rays are cast interleaved by embreex in Embree's robust mode, by embreex in
the default traversal, and by Embree called directly (the renderer's default): CPU ms and, against
embreex's default, the share of rays whose hit face or instance differs and how many hit in one
and miss in the other. Scene: ``--scene DIR``, else the default home generated in a temporary
directory.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from simview.observe.crops import detect
from simview.observe.explore import (
    ExploreConfig,
    exploration_points,
    explore_renderer,
    frame_seed,
    frame_tasks,
)
from simview.observe.freespace import compute_floors
from simview.render import Camera, Renderer
from simview.render.raycast import Traced
from simview.scene.hm3d_io import load_scene


class Counting(Renderer):
    """A renderer that counts its shadow rays."""

    rays = 0

    def occluded(self, origins: np.ndarray, directions: np.ndarray, distances: np.ndarray):  # noqa: ANN201, D102
        self.rays += len(origins)
        return super().occluded(origins, directions, distances)


def reference(r: Renderer, traced: Traced, seed: tuple[int, int], sel: np.ndarray) -> np.ndarray:
    """(n, 3) uint8: the NumPy colour pass on the selected pixels."""
    hits = traced.hits
    sub = type(hits)(hits.t[sel], hits.face[sel], hits.bary[sel])
    assert r.photo is not None
    shade = r.room_shade(sub, traced.origin, traced.directions[sel])
    g = shade[:, None] * r.photo.factors(seed)[None, :]
    return np.minimum(r.albedo(sub) * g + 0.5, 255.0).astype(np.uint8)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scene", default=None, help="scene directory (default: generate home 0)")
    p.add_argument("--points", type=int, default=8, help="exploration points (x 12 headings)")
    p.add_argument("--strides", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--json", default=None)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene_dir = Path(args.scene) if args.scene else Path(tmp) / "home-0"
        if not args.scene:
            cmd = [sys.executable, "-m", "simview", "scene", "generate", "--seed", "0"]
            subprocess.run([*cmd, "--out", str(scene_dir)], check=True, capture_output=True)
        scene = load_scene(scene_dir)
    cfg = ExploreConfig()
    base = explore_renderer(scene, cfg)
    kinds = {"numpy": Counting(scene, lighting="rooms", photo=base.photo, lights=base.lights)}
    for s in args.strides:
        kinds[f"stride {s}"] = Counting(
            scene, lighting="rooms", photo=base.photo, lights=base.lights, shadow_stride=s
        )
    floors = compute_floors(scene, cfg.free_space)
    pts = exploration_points(floors[0], cfg.spacing)
    ids = np.linspace(0, len(pts) - 1, args.points).round().astype(int)
    tasks = frame_tasks(pts, ids, floors[0].floor_y, cfg)
    cam = Camera(cfg.width, cfg.height, cfg.hfov)
    cats = {i: ins.category for i, ins in scene.instances.items()}
    kinds["stride 2 (embreex)"] = Counting(
        scene, lighting="rooms", photo=base.photo, lights=base.lights, tracer="embreex"
    )
    ex = kinds["stride 2 (embreex)"]
    assert base.tracer == "embree" and ex.tracer == "embreex" and ex._emb is not None
    robust = rtcs.EmbreeScene(robust=True)
    TriangleMesh(
        robust,
        np.ascontiguousarray(scene.vertices, np.float32),
        np.ascontiguousarray(scene.faces, np.int32),
    )
    cast = {"robust": 0.0, "default": 0.0, "direct": 0.0}
    rays = 0
    face_diff = {"robust": 0, "direct": 0}
    inst_diff = dict.fromkeys(face_diff, 0)
    hit_miss = dict.fromkeys(face_diff, 0)
    cpu = dict.fromkeys(kinds, 0.0)
    changed = {k: [0, 0] for k in kinds}
    pixels = frames = 0
    for r in kinds.values():  # warm up: compile or load the kernels, cache the camera's rays
        r.colour(r.trace(cam, tasks[0].pose), seed=(0, 0))
        r.rays = 0
    for task in tasks:
        dirs, origins, _ = base._posed_rays(cam, task.pose)
        got = {}
        for name in ("robust", "default", "direct"):
            c = time.process_time()
            if name == "robust":
                got[name] = robust.run(origins, dirs, output=1)["primID"]
            else:
                got[name] = (base if name == "direct" else ex).cast(origins, dirs).face
            cast[name] += time.process_time() - c
        rays += len(dirs)
        fi = base._face_instance
        for name in face_diff:
            d = got[name] != got["default"]
            face_diff[name] += int(d.sum())
            inst_diff[name] += int((fi[got[name][d]] != fi[got["default"][d]]).sum())
            hit_miss[name] += int(((got[name] < 0) != (got["default"] < 0)).sum())
        traced = base.trace(cam, task.pose)
        dets = detect(traced.instance, cats, cfg.crops)
        if not dets:
            continue
        mask = np.zeros(traced.instance.shape, bool)
        for det in dets:
            x0, y0, x1, y1 = det.square
            mask[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = True
        sel = np.flatnonzero(mask.reshape(-1))
        seed = frame_seed(cfg, task.frame_id)
        frames += 1
        pixels += len(sel)
        ref = None
        for name, r in kinds.items():
            c = time.process_time()
            if name == "numpy":
                got = reference(r, traced, seed, sel)
                ref = got.astype(int)
            else:
                got = r.colour(traced, seed=seed, mask=mask).reshape(-1, 3)[sel]
            cpu[name] += time.process_time() - c
            assert ref is not None
            d = np.abs(got.astype(int) - ref).max(axis=1)
            changed[name][0] += int((d > 0).sum())
            changed[name][1] += int((d > 2).sum())
    out = {
        "primary_cast": {
            **{f"cpu_ms_per_frame_{k}": 1000 * v / len(tasks) for k, v in cast.items()},
            "ratio_default_to_robust": cast["default"] / max(cast["robust"], 1e-9),
            "ratio_direct_to_default": cast["direct"] / max(cast["default"], 1e-9),
            **{
                f"{name}_vs_default": {
                    "rays_on_another_face": face_diff[name] / max(rays, 1),
                    "rays_on_another_instance": inst_diff[name] / max(rays, 1),
                    "rays_hit_in_one_missed_in_other": hit_miss[name],
                }
                for name in face_diff
            },
        },
        "frames": frames,
        "crop_pixels_per_frame": pixels / max(frames, 1),
        "kinds": {
            name: {
                "cpu_ms_per_frame": 1000 * cpu[name] / max(frames, 1),
                "ratio_to_numpy": cpu[name] / max(cpu["numpy"], 1e-9),
                "shadow_rays_per_frame": r.rays / max(frames, 1),
                "pixels_changed": changed[name][0] / max(pixels, 1),
                "pixels_changed_over_2_levels": changed[name][1] / max(pixels, 1),
            }
            for name, r in kinds.items()
        },
    }
    pc = out["primary_cast"]
    print(
        f"primary cast, {len(tasks)} frames, CPU ms a frame: embreex robust "
        f"{pc['cpu_ms_per_frame_robust']:.1f}, embreex default {pc['cpu_ms_per_frame_default']:.1f}"
        f" (x{pc['ratio_default_to_robust']:.2f}), Embree direct "
        f"{pc['cpu_ms_per_frame_direct']:.1f} (x{pc['ratio_direct_to_default']:.2f} of default)"
    )
    for name in face_diff:
        v = pc[f"{name}_vs_default"]
        print(
            f"  {name} vs embreex default: rays on another face {v['rays_on_another_face']:.2e}, "
            f"another instance {v['rays_on_another_instance']:.2e}, "
            f"hit in one and missed in the other {v['rays_hit_in_one_missed_in_other']}"
        )
    print(f"{frames} frames, {out['crop_pixels_per_frame']:.0f} crop pixels a frame")
    print("| colour pass | CPU ms / frame | × numpy | shadow rays / frame | changed | > 2 levels |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, k in out["kinds"].items():
        print(
            f"| {name} | {k['cpu_ms_per_frame']:.1f} | {k['ratio_to_numpy']:.2f} | "
            f"{k['shadow_rays_per_frame']:,.0f} | {k['pixels_changed']:.2e} | "
            f"{k['pixels_changed_over_2_levels']:.2e} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
