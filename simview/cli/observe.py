"""CLI for the observe stage: ``simview explore`` and ``simview queries``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from simview.cli.common import parse_size
from simview.errors import SimViewError
from simview.io import check_output

# Stage modules are imported inside the commands so that `simview --help` stays fast.
if TYPE_CHECKING:
    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig
    from simview.observe.freespace import FreeSpaceConfig
    from simview.observe.phone import PhoneConfig
    from simview.scene.types import Scene

_SCENE_HELP = (
    "scene directory (NAME.glb + NAME.semantic.glb + NAME.semantic.txt), or home:SEED for the "
    "procedural home generate_home(SEED)"
)


def load_scene_spec(spec: str) -> tuple[Scene, Path | None]:
    """Load ``home:SEED`` (procedural) or a scene path; returns (scene, directory or None)."""
    from simview.errors import SimViewError

    if spec.startswith("home:"):
        from simview.scene.generate import generate_home

        try:
            seed = int(spec.split(":", 1)[1])
        except ValueError:
            raise SimViewError(f"scene {spec!r}: expected home:SEED with an integer seed") from None
        return generate_home(seed), None
    from simview.scene.hm3d_io import load_scene

    p = Path(spec)
    if not p.exists():
        raise SimViewError(f"scene {p} does not exist; pass a scene directory or home:SEED")
    return load_scene(p), (p if p.is_dir() else p.parent)


def _csv(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", metavar="SCENE_DIR", help=_SCENE_HELP)
    p.add_argument("--out", required=True, help="output directory (must be empty)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace a previous run's outputs in --out"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument(
        "--min-area", type=int, default=400, help="min mask area in pixels (default 400)"
    )
    p.add_argument(
        "--min-side", type=int, default=24, help="min shorter box side in pixels (default 24)"
    )
    p.add_argument(
        "--skip-categories",
        type=_csv,
        default=("wall", "floor", "ceiling", "door", "unknown"),
        help="comma list of categories never cropped (default wall,floor,ceiling,door,unknown)",
    )
    p.add_argument(
        "--cell", type=float, default=0.05, help="free-space cell in metres (default 0.05)"
    )
    p.add_argument(
        "--robot-radius", type=float, default=0.18, help="robot radius in metres (default 0.18)"
    )
    p.add_argument(
        "--robot-height", type=float, default=1.41, help="robot height in metres (default 1.41)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "explore",
        help="free-space map, exploration points, ray-traced crops -> observation directory",
        description="Explore a scene on a grid over free space and crop every visible instance.",
    )
    _add_common(p)
    p.add_argument(
        "--spacing", type=float, default=0.30, help="point spacing in metres (default 0.30)"
    )
    p.add_argument(
        "--camera-height", type=float, default=1.31, help="camera height above the floor, m (1.31)"
    )
    p.add_argument("--headings", type=int, default=12, help="yaw angles per point (default 12)")
    p.add_argument(
        "--pitch", type=float, nargs="+", default=[0.0], help="pitch angles in degrees (default 0)"
    )
    p.add_argument(
        "--hfov", type=float, default=79.0, help="horizontal field of view, degrees (default 79)"
    )
    p.add_argument(
        "--size", type=parse_size, default=(640, 480), help="WIDTHxHEIGHT (default 640x480)"
    )
    p.add_argument(
        "--max-points", type=int, default=None, help="visit a seeded random subset of N points"
    )
    p.add_argument(
        "--fill",
        action="store_true",
        help="also visit free space the grid leaves uncovered (narrow strips between furniture "
        "and walls): no free cell farther than one spacing from a point",
    )
    p.add_argument(
        "--frames-only",
        action="store_true",
        help="record posed RGB-D frames (rgb/, 16-bit depth/ in mm, poses.json, intrinsics.json) "
        "instead of crops: the input of simview map and observe-frames",
    )
    p.add_argument(
        "--depth-noise",
        type=float,
        default=0.0,
        help="with --frames-only: scale of the seeded depth noise (1 = Kinect v1; default 0)",
    )
    p.add_argument(
        "--context",
        type=float,
        nargs="?",
        const=2.0,
        default=None,
        metavar="FACTOR",
        help="also write context crops grown FACTOR times the crop side (2.0 when no FACTOR)",
    )
    p.set_defaults(func=_explore)

    q = sub.add_parser(
        "queries",
        help="InstanceImageNav-style goal images of every goal-category instance",
        description="Render K goal images per goal-category instance (512x512, HFOV 60-120).",
    )
    _add_common(q)
    q.add_argument(
        "--per-instance", type=int, default=10, help="goal images per instance (default 10)"
    )
    q.add_argument(
        "--obs", default=None, help="observation directory: use its free space and camera points"
    )
    q.add_argument(
        "--spacing", type=float, default=0.30, help="exploration grid to avoid without --obs (0.30)"
    )
    q.add_argument("--size", type=int, default=512, help="goal image side in pixels (default 512)")
    q.add_argument(
        "--max-attempts", type=int, default=400, help="candidate views per instance at most (400)"
    )
    q.add_argument(
        "--camera",
        choices=("render", "phone"),
        default="render",
        help="render: the rendered goal images (the paper's); phone: the same images as a "
        "phone takes them (noise, blur, exposure, white balance, vignetting, JPEG; "
        "docs/queries.md)",
    )
    q.add_argument(
        "--phone-off",
        default="",
        metavar="EFFECT[,EFFECT]",
        help="phone effects switched off: blur, vignette, exposure, noise, white_balance, jpeg",
    )
    from simview.cli.data import add_iin_argument

    add_iin_argument(q)  # --from-iin EPISODES.json.gz and --up y|z
    q.set_defaults(func=_queries)


def _phone_config(args: argparse.Namespace) -> PhoneConfig | None:
    """The phone camera of ``--camera phone`` (seeded by --seed), None for rendered images."""
    if args.camera != "phone":
        if args.phone_off:
            raise SimViewError("--phone-off needs --camera phone")
        return None
    from simview.observe.phone import PhoneConfig

    off = [e.strip() for e in args.phone_off.split(",") if e.strip()]
    return PhoneConfig(seed=args.seed).without(*off)


def _fs_and_crops(args: argparse.Namespace) -> tuple[FreeSpaceConfig, CropConfig]:
    from simview.observe.crops import CropConfig
    from simview.observe.freespace import FreeSpaceConfig

    fs = FreeSpaceConfig(
        cell=args.cell, robot_radius=args.robot_radius, robot_height=args.robot_height
    )
    cr = CropConfig(
        skip_categories=args.skip_categories, min_area=args.min_area, min_side=args.min_side
    )
    return fs, cr


def _explore(args: argparse.Namespace) -> int:
    from simview.observe.explore import ExploreConfig, explore
    from simview.observe.table import OBS_TABLE, RUN_ENTRIES

    fs_cfg, crop_cfg = _fs_and_crops(args)
    cfg = ExploreConfig(
        spacing=args.spacing,
        camera_height=args.camera_height,
        headings=args.headings,
        pitches=tuple(args.pitch),
        hfov=args.hfov,
        width=args.size[0],
        height=args.size[1],
        max_points=args.max_points,
        seed=args.seed,
        workers=args.workers,
        free_space=fs_cfg,
        crops=crop_cfg,
        context=args.context,
        fill=args.fill,
    )
    if args.frames_only:
        return _record(args, cfg)
    # Fail fast, before loading the scene (nothing is created: the run is staged beside --out).
    check_output(args.out, overwrite=args.overwrite, marker=OBS_TABLE, owned=RUN_ENTRIES)
    scene, scene_dir = load_scene_spec(args.scene)
    res = explore(
        scene,
        args.out,
        cfg,
        scene_dir=scene_dir,
        overwrite=args.overwrite,
        progress=not args.no_progress,
    )
    print(res.line())
    _print_floors(res.summary)
    return 0


def _record(args: argparse.Namespace, cfg: ExploreConfig) -> int:
    from simview.observe.record import FRAME_ENTRIES, DepthNoise, record_frames

    noise = DepthNoise(scale=args.depth_noise) if args.depth_noise else None
    check_output(args.out, overwrite=args.overwrite, marker="poses.json", owned=FRAME_ENTRIES)
    scene, scene_dir = load_scene_spec(args.scene)
    doc = record_frames(
        scene, args.out, cfg, noise=noise, scene_dir=scene_dir, overwrite=args.overwrite
    )
    print(
        f"recorded {doc['frames']} RGB-D frames at {doc['points']} points in {doc['seconds']} s "
        f"-> {args.out}"
    )
    return 0


def _print_floors(summary: dict[str, object]) -> None:
    """One line per floor of a several-floor run (``summary.json``'s ``floors``)."""
    floors = summary.get("floors")
    if not isinstance(floors, list):
        return
    for f in floors:
        counts = ", ".join(
            f"{f[k]} {k.replace('_', ' ')}"
            for k in ("points", "frames", "queries", "exploration_points")
            if k in f
        )
        print(f"  floor {f['floor']} (y {round(f['floor_y'], 2) + 0.0:.2f} m): {counts}")


def _queries(args: argparse.Namespace) -> int:
    if args.from_iin is not None:
        from simview.cli.data import run_iin

        return run_iin(args)
    from simview.observe.queries import QueryConfig, make_queries
    from simview.observe.table import QUERY_TABLE, RUN_ENTRIES

    fs_cfg, crop_cfg = _fs_and_crops(args)
    cfg = QueryConfig(
        per_instance=args.per_instance,
        seed=args.seed,
        size=args.size,
        max_attempts=args.max_attempts,
        workers=args.workers,
        spacing=args.spacing,
        free_space=fs_cfg,
        crops=crop_cfg,
    )
    phone = _phone_config(args)
    owned = RUN_ENTRIES if phone is None else (*RUN_ENTRIES, "images/*.jpg")
    check_output(args.out, overwrite=args.overwrite, marker=QUERY_TABLE, owned=owned)
    scene, scene_dir = load_scene_spec(args.scene)
    kw = {"scene_dir": scene_dir, "obs_dir": args.obs, "progress": not args.no_progress}
    if phone is None:
        s = make_queries(scene, args.out, cfg, overwrite=args.overwrite, **kw)  # type: ignore[arg-type]
    else:
        import tempfile

        from simview.observe.phone import derive_phone_queries

        parent = Path(args.out).expanduser().resolve().parent
        parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".rendered-", dir=parent) as tmp:
            s = make_queries(scene, Path(tmp) / "q", cfg, **kw)  # type: ignore[arg-type]
            derive_phone_queries(Path(tmp) / "q", args.out, phone, overwrite=args.overwrite)
    short = s["shortfall"]
    print(
        f"{s['queries']} queries for {s['instances']} instances in {s['seconds']:.1f} s; "
        f"{len(short)} instances got fewer than {s['per_instance']} "  # type: ignore[arg-type]
        f"(see summary.json) -> {args.out}"
    )
    _print_floors(s)
    return 0
