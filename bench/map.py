"""Benchmark ``simview map``: fusion frames/s and segmentation time on a home's exploration.

Records the exploration's posed RGB-D frames of a home first (``explore --frames-only`` at the
explorer's defaults: 0.30 m grid, 12 headings, 640x480; not timed, kept in ``--frames``), then
times TSDF fusion (keyframes at the default 0.55 m / 20°) and segmentation::

    python bench/map.py --scene SCENE_DIR [--frames DIR] [--voxel 0.03] [--spacing 0.30]
        [--headings 12] [--size 640x480] [--keyframe-distance 0.55]

Prints one JSON record: frames, frames fused, fusion frames/s, extraction and segmentation
seconds, triangles, instances per category, and whether fusion + segmentation stayed within
the 5-minute budget.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

BUDGET_S = 300.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="home:0", help="scene directory or home:SEED")
    ap.add_argument("--frames", type=Path, default=Path("bench-frames"))
    ap.add_argument("--voxel", type=float, default=0.03)
    ap.add_argument("--spacing", type=float, default=0.30)
    ap.add_argument("--headings", type=int, default=12)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--keyframe-distance", type=float, default=0.55)
    args = ap.parse_args(argv)

    from simview.cli.observe import load_scene_spec
    from simview.mapping.build import scene_of, segment_fused
    from simview.mapping.fusion import FusionConfig, fuse_frames
    from simview.mapping.segment import SegmentConfig
    from simview.observe.explore import ExploreConfig
    from simview.observe.record import record_frames

    w, h = (int(x) for x in args.size.split("x"))
    t_rec = None
    if not (args.frames / "poses.json").is_file():
        scene, scene_dir = load_scene_spec(args.scene)
        t0 = time.perf_counter()
        cfg = ExploreConfig(spacing=args.spacing, headings=args.headings, width=w, height=h)
        record_frames(scene, args.frames, cfg, scene_dir=scene_dir)
        t_rec = time.perf_counter() - t0
    t0 = time.perf_counter()
    mesh = fuse_frames(
        args.frames, FusionConfig(voxel=args.voxel, keyframe_distance=args.keyframe_distance)
    )
    seg, t_seg = segment_fused(mesh, args.voxel, SegmentConfig())
    total = time.perf_counter() - t0
    built = scene_of("bench", mesh, seg)
    counts: dict[str, int] = {}
    for ins in built.instances.values():
        counts[ins.category] = counts.get(ins.category, 0) + 1
    print(
        json.dumps(
            {
                "scene": args.scene,
                "frames": mesh.frames_given,
                "frames_fused": mesh.frames,
                "size": [w, h],
                "voxel": args.voxel,
                "record_s": None if t_rec is None else round(t_rec, 1),
                "fusion_s": round(mesh.seconds, 1),
                "fusion_frames_per_s": round(mesh.frames_per_s, 2),
                "extract_s": round(mesh.extract_seconds, 1),
                "segment_s": round(t_seg, 1),
                "fuse_and_segment_s": round(total, 1),
                "within_budget": total <= BUDGET_S,
                "triangles": int(len(built.faces)),
                "instances": dict(sorted(counts.items())),
            },
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
