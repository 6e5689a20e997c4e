"""CLI for the scene stage: ``simview scene generate | info | render``."""

from __future__ import annotations

import argparse
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from simview.cli.common import parse_size, parse_vec3, positive
from simview.cli.data import add_scannet_parser
from simview.errors import SimViewError

if TYPE_CHECKING:
    from simview.render import Pose
    from simview.scene.types import Scene

#: A view is refused when more than this share of its pixels is empty, too near or back-facing.
MAX_BAD_SHARE = 0.5
#: Depth (metres) under which a pixel counts as "inside geometry".
NEAR_M = 0.05


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this stage's subcommands."""
    p = sub.add_parser("scene", help="generate, inspect and render HM3D-layout scenes")
    ss = p.add_subparsers(dest="scene_command", metavar="SUBCOMMAND")

    g = ss.add_parser("generate", help="write a procedural home in the HM3D layout")
    g.add_argument("--seed", type=int, default=0, help="random seed (same seed, same files)")
    g.add_argument("--out", type=Path, required=True, help="output directory")
    g.add_argument("--name", default=None, help="scene name (default: the generator's)")
    g.add_argument(
        "--storeys",
        type=int,
        choices=(1, 2),
        default=1,
        help="1, or 2 for a second storey on a floor slab over the first (no stairs)",
    )
    g.add_argument(
        "--furniture",
        choices=("sh3d", "procedural"),
        default=None,
        help="Sweet Home 3D models (`simview assets fetch`) or procedural pieces "
        "(default: sh3d when the library is there)",
    )
    g.set_defaults(func=_generate)

    i = ss.add_parser("info", help="instances per category, floor area, floors, triangles, bounds")
    i.add_argument("scene", type=Path, help="scene directory or one of its files")
    i.add_argument("--up", choices=("y", "z"), default="y", help="up axis of the files (HM3D: z)")
    i.add_argument(
        "--no-floors",
        action="store_true",
        help="skip the floor levels (they need the free-space map: seconds on a large scene)",
    )
    i.set_defaults(func=_info)

    r = ss.add_parser("render", help="ray-trace one view to PNG (RGB, depth, instances)")
    r.add_argument("scene", type=Path, help="scene directory or one of its files")
    r.add_argument(
        "--position", type=parse_vec3, required=True, help="camera X,Y,Z in metres (y up)"
    )
    r.add_argument(
        "--yaw", type=float, required=True, help="degrees; 0 looks along -z, 90 along -x"
    )
    r.add_argument("--pitch", type=float, default=0.0, help="degrees, positive looks up")
    r.add_argument("--hfov", type=float, default=79.0, help="horizontal field of view in degrees")
    r.add_argument("--size", type=parse_size, default=(640, 480), help="WIDTHxHEIGHT")
    r.add_argument("--out", type=Path, required=True, help="RGB image path (.png)")
    r.add_argument("--depth", type=Path, default=None, help="16-bit PNG of z-depth in millimetres")
    r.add_argument("--instances", type=Path, default=None, help="PNG of instance colours")
    r.add_argument(
        "--lighting",
        choices=("rooms", "directional", "none"),  # simview.render.LIGHTING_MODES
        default="rooms",
        help="ceiling lights with shadows (default), one directional light, or albedo only",
    )
    r.add_argument("--no-shading", action="store_true", help="albedo only (= --lighting none)")
    r.add_argument(
        "--photo-seed",
        type=int,
        default=None,
        help="vary exposure and white balance as a photographed frame, seeded by this number",
    )
    r.add_argument("--up", choices=("y", "z"), default="y", help="up axis of the files (HM3D: z)")
    r.add_argument("--no-check", action="store_true", help="skip the inside-geometry check")
    r.set_defaults(func=_render)

    im = ss.add_parser("import", help="convert a scan from another format to the HM3D layout")
    isub = im.add_subparsers(dest="import_format", metavar="FORMAT", required=True)
    add_scannet_parser(isub)

    p.set_defaults(func=partial(_print_help, p))


def _print_help(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """``simview scene`` without a subcommand: its help, exit status 2."""
    parser.print_help()
    return 2


def _generate(args: argparse.Namespace) -> int:
    from simview.scene.assets.library import default_furniture
    from simview.scene.generate import generate_home
    from simview.scene.hm3d_io import write_scene
    from simview.scene.home_config import HomeConfig

    try:  # before the notice below and the generation: a bad --out fails first
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SimViewError(f"cannot create output directory {args.out}: {e}") from None
    furniture = args.furniture or default_furniture()
    scene = generate_home(args.seed, HomeConfig(furniture=furniture, storeys=args.storeys))
    if args.name:
        scene = replace(scene, name=args.name)
    out = write_scene(scene, args.out)
    print(
        f"wrote {scene.name} ({len(scene.faces)} triangles, "
        f"{len(scene.instances)} instances) to {out}"
    )
    return 0


def _info(args: argparse.Namespace) -> int:
    from simview.scene.hm3d_io import load_scene, summarize_scene

    scene = load_scene(args.scene, up=args.up)
    s = summarize_scene(scene)
    lo, hi = s.bounds_min, s.bounds_max
    print(f"scene      {scene.name}")
    print(
        f"triangles  {s.triangles}  (vertices {s.vertices}, materials {s.materials}, "
        f"textured {s.textured})"
    )
    print(
        f"bounds     min ({lo[0]:.2f}, {lo[1]:.2f}, {lo[2]:.2f})  "
        f"max ({hi[0]:.2f}, {hi[1]:.2f}, {hi[2]:.2f}) m"
    )
    print(f"floor area {s.floor_area_m2:.1f} m^2")
    if not args.no_floors:
        _print_floors(scene)
    print(
        f"instances  {sum(s.instances_per_category.values())}  "
        f"(unknown-id triangles {s.unknown_triangles})"
    )
    width = max((len(c) for c in s.instances_per_category), default=8)
    for cat, n in sorted(s.instances_per_category.items(), key=lambda kv: (-kv[1], kv[0])):
        print(f"  {cat:<{width}}  {n}")
    return 0


def _print_floors(scene: Scene) -> None:
    """The floor levels the free-space map finds: height and free area of each."""
    from simview.observe.freespace import compute_floors

    try:
        floors = compute_floors(scene)
    except SimViewError as e:
        print(f"floors     none ({e})")
        return
    print(f"floors     {len(floors)}  (free space of the default robot)")
    for f in floors:
        print(f"  floor {f.floor}  y {round(f.floor_y, 2) + 0.0:.2f} m  free {f.area_m2:.1f} m^2")


def _render(args: argparse.Namespace) -> int:
    from simview.render import Camera, PhotoVariation, Pose, Renderer
    from simview.render.images import bad_pixel_share, depth_mm, instance_colors, save_png
    from simview.scene.hm3d_io import load_scene

    w, h = args.size
    positive(args.hfov, "--hfov")
    for what, path in (
        ("--out", args.out),
        ("--depth", args.depth),
        ("--instances", args.instances),
    ):
        if path is not None and path.suffix.lower() != ".png":
            raise SimViewError(f"{what} must be a .png path, got {path}")
    cam = Camera(w, h, args.hfov)
    scene = load_scene(args.scene, up=args.up)
    pose = Pose.from_yaw_pitch(args.position, args.yaw, args.pitch)
    _check_inside_bounds(scene, pose)
    photo = PhotoVariation() if args.photo_seed is not None else None
    lighting = "none" if args.no_shading else args.lighting
    frame = Renderer(scene, lighting=lighting, photo=photo).render(cam, pose, seed=args.photo_seed)
    if not args.no_check:
        share = bad_pixel_share(scene, cam, pose, frame, NEAR_M)
        if share > MAX_BAD_SHARE:
            p = pose.position
            raise SimViewError(
                f"pose ({p[0]:g}, {p[1]:g}, {p[2]:g}) looks inside geometry or out of the scene: "
                f"{share:.0%} of pixels see nothing, are nearer than {NEAR_M * 100:.0f} cm or "
                "see the inside of a surface; move the camera into free space (or pass --no-check)"
            )
    outputs = [(args.out, frame.rgb)]
    if args.depth is not None:
        outputs.append((args.depth, depth_mm(frame.depth)))
    if args.instances is not None:
        outputs.append((args.instances, instance_colors(scene, frame.instance)))
    for path, image in outputs:
        try:
            save_png(path, image)
        except OSError as e:
            raise SimViewError(f"cannot write {path}: {e}") from None
    ids = {int(i) for i in frame.instance.reshape(-1)} - {0}
    print(f"wrote {args.out} ({w}x{h}, {len(ids)} instances visible)")
    return 0


def _check_inside_bounds(scene: Scene, pose: Pose) -> None:
    lo, hi = scene.bounds
    p = pose.position
    if any(not (lo[k] <= p[k] <= hi[k]) for k in range(3)):
        raise SimViewError(
            f"camera position ({p[0]:g}, {p[1]:g}, {p[2]:g}) is outside the scene bounds "
            f"({lo[0]:.2f}..{hi[0]:.2f}, {lo[1]:.2f}..{hi[1]:.2f}, {lo[2]:.2f}..{hi[2]:.2f}); "
            "`simview scene info` prints them"
        )
