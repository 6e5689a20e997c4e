"""CLI for the evaluate stage: ``simview evaluate`` and ``simview demo``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from simview.cli.common import parse_size
from simview.cli.scale import add_ray_flags, apply_device, make_runner
from simview.errors import SimViewError
from simview.eval.config import EvalConfig, demo_config, paper_config
from simview.eval.report import markdown_tables

if TYPE_CHECKING:
    from simview.eval.run import EvalOutcome


def _csv(text: str) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    return items


def _none_or_csv(text: str) -> tuple[str, ...]:
    return () if text.strip().lower() in ("", "none") else _csv(text)


def _add_settings(p: argparse.ArgumentParser) -> None:
    """Options that override the run's settings (default: the demo's; --paper: the paper's)."""
    g = p.add_argument_group("settings (defaults: tuned for the 2-core demo; --paper: the paper's)")
    g.add_argument("--trials", type=int, default=None, help="trials (default 10)")
    g.add_argument(
        "--queries-per-instance", type=int, default=None, help="K queries per instance per trial"
    )
    g.add_argument(
        "--query-pool", type=int, default=None, help="goal images rendered once per instance"
    )
    g.add_argument("--query-seed", type=int, default=None, help="seed of the query pool and draws")
    g.add_argument(
        "--finetune-runs",
        type=int,
        default=None,
        help="fine-tuning seeds per home (0 = one per trial, as the paper)",
    )
    g.add_argument("--finetune-seed", type=int, default=None)
    g.add_argument("--epochs", type=int, default=None, help="fine-tuning epochs")
    g.add_argument(
        "--max-per-instance",
        type=int,
        default=None,
        help="observations per instance for fine-tuning (0 = all)",
    )
    g.add_argument("--spacing", type=float, default=None, help="exploration spacing (m)")
    g.add_argument("--headings", type=int, default=None, help="headings per exploration point")
    g.add_argument("--size", type=parse_size, default=None, help="exploration frame WxH")
    g.add_argument(
        "--pitch",
        type=float,
        nargs="+",
        default=None,
        help="camera pitches in degrees at every exploration heading (evaluate: 0, the paper's "
        "level camera; demo: 0 -45, a second frame looking down)",
    )
    fill = g.add_mutually_exclusive_group()
    fill.add_argument(
        "--fill",
        action="store_const",
        const=True,
        default=None,
        help="also explore free space the grid leaves uncovered (fill points; the demo's default)",
    )
    fill.add_argument(
        "--no-fill",
        dest="fill",
        action="store_const",
        const=False,
        help="no fill points (the grid only, as the paper)",
    )
    g.add_argument(
        "--presets",
        type=_none_or_csv,
        default=None,
        help="presets of the ARI table, e.g. a,b,c,d (none = no ARI)",
    )
    g.add_argument(
        "--query-conditions",
        type=int,
        default=None,
        metavar="N",
        help="queries per instance of the four query conditions (rendered / phone, crop / "
        "whole photo) and the open set ('not in this home'); 0 = off (default 3; "
        "docs/queries.md)",
    )
    v = p.add_argument_group("keypoint verification and navigation (docs/navigation.md)")
    v.add_argument(
        "--verify",
        action="store_true",
        default=None,
        help="add methods-table rows re-ranked by ALIKED + LightGlue verification and the "
        "keypoints-only baseline, on a subset of the queries (slow: seconds per query)",
    )
    v.add_argument(
        "--verify-rows",
        type=_csv,
        default=None,
        help="which verification rows: simview,pretrained,keypoints (default all three)",
    )
    v.add_argument(
        "--verify-queries-per-instance",
        type=int,
        default=None,
        help="queries per goal instance in the verification subset (default 2)",
    )
    v.add_argument("--verify-top", type=int, default=None, help="instances verified (N = 5)")
    v.add_argument(
        "--verify-views", type=int, default=None, help="crops matched per instance (M = 3)"
    )
    v.add_argument(
        "--features",
        choices=("aliked", "disk"),
        default=None,
        help="local features for verification (aliked)",
    )
    v.add_argument(
        "--navigate",
        action="store_true",
        default=None,
        help="InstanceImageNav episodes and navigation (SR, SPL) for every model; with "
        "--verify also SimView + verification",
    )
    v.add_argument(
        "--nav-per-instance", type=int, default=None, help="episodes per goal instance (3)"
    )
    v.add_argument("--nav-seed", type=int, default=None, help="seed of the episodes (0)")
    v.add_argument(
        "--nav-figures",
        type=int,
        default=None,
        help="episode maps per method and home, of successes and of failures each (1)",
    )


#: Settings flag (argparse dest) → (stage record of EvalConfig, "" = the config itself; field).
_FLAGS = {
    "trials": ("", "trials"),
    "queries_per_instance": ("queries", "per_trial"),
    "query_pool": ("queries", "pool"),
    "query_seed": ("queries", "seed"),
    "finetune_seed": ("finetune", "seed"),
    "epochs": ("finetune", "epochs"),
    "spacing": ("explore", "spacing"),
    "headings": ("explore", "headings"),
    "size": ("explore", "size"),
    "fill": ("explore", "fill"),
    "presets": ("ari", "presets"),
    "verify": ("verify", "enabled"),
    "verify_rows": ("verify", "rows"),
    "verify_queries_per_instance": ("verify", "queries_per_instance"),
    "verify_top": ("verify", "top"),
    "verify_views": ("verify", "views"),
    "features": ("verify", "features"),
    "navigate": ("nav", "enabled"),
    "nav_per_instance": ("nav", "per_instance"),
    "nav_seed": ("nav", "seed"),
    "nav_figures": ("nav", "figures"),
}


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The settings flags given, as changes for :meth:`EvalConfig.replace`."""
    o: dict[str, Any] = {}

    def put(section: str, name: str, value: Any) -> None:
        if section:
            o.setdefault(section, {})[name] = value
        else:
            o[name] = value

    if getattr(args, "pitch", None) is not None:
        put("explore", "pitches", tuple(float(p) for p in args.pitch))
    for dest, (section, name) in _FLAGS.items():
        v = getattr(args, dest, None)
        if v is not None:
            put(section, name, v)
    if getattr(args, "finetune_runs", None) is not None:
        put("finetune", "runs", None if args.finetune_runs == 0 else args.finetune_runs)
    if getattr(args, "max_per_instance", None) is not None:
        mpi = args.max_per_instance
        put("finetune", "max_per_instance", None if mpi == 0 else mpi)
    if getattr(args, "query_conditions", None) is not None:
        put("conditions", "enabled", args.query_conditions > 0)
        put("conditions", "per_instance", max(1, args.query_conditions))
    if getattr(args, "presets", None) is not None and not args.presets:
        put("ari", "pretrained", False)
    return o


def _print_outcome(outcome: EvalOutcome, started: float) -> None:
    md = markdown_tables(outcome.results)
    first = md.split("\n### ")[0]
    print()
    print(first.strip())
    print()
    print(f"report:  {outcome.paths['report']}")
    print(f"results: {outcome.paths['results']}")
    print(f"tables:  {outcome.paths['tables']}")
    print(
        f"done in {time.perf_counter() - started:.0f} s (stage timings: {outcome.paths['timings']})"
    )


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    # the evaluation reaches torch (training, encoders); imported here so that `simview --help`
    # and the other commands stay fast
    from simview.eval.run import evaluate
    from simview.train.presets import get_preset

    t0 = time.perf_counter()
    o = _overrides(args)
    if args.encoders is not None:
        o["encoders"] = args.encoders
    ft = o.setdefault("finetune", {})
    if args.backbones is not None:
        ft["backbones"] = args.backbones
    if args.finetune is not None:
        ft["preset"] = None if args.finetune.lower() == "none" else args.finetune.lower()
    if ft.get("preset"):
        get_preset(ft["preset"])
    try:
        cfg = paper_config(**o) if args.paper else EvalConfig().replace(**o)
    except TypeError as e:  # pragma: no cover - a programming error in the mapping above
        raise SimViewError(f"bad settings: {e}") from None
    built = _built_map(args)
    apply_device(args)
    runner = make_runner(args)
    outcome = evaluate(
        args.homes,
        args.out,
        cfg,
        overwrite=args.overwrite,
        progress=_say,
        built_map=built,
        runner=runner,
    )
    _print_outcome(outcome, t0)
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from simview.eval.demo import run_demo  # torch, as in _cmd_evaluate

    t0 = time.perf_counter()
    cfg = demo_config(**_overrides(args))
    built = _built_map(args)
    apply_device(args)
    runner = make_runner(args)
    outcome = run_demo(
        args.out,
        seeds=args.seeds,
        furniture=args.furniture,
        two_storeys=args.two_storeys,
        cfg=cfg,
        overwrite=args.overwrite,
        progress=_say,
        runner=runner,
        built_map=built,
    )
    _print_outcome(outcome, t0)
    return 0


def _seeds(text: str) -> tuple[int, ...]:
    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must look like 0,1,2, got {text!r}") from None


def _add_map_flags(p: argparse.ArgumentParser) -> None:
    """``--map``, ``--voxel``, ``--depth-noise`` (evaluate and demo)."""
    p.add_argument(
        "--map",
        choices=("gt", "built"),
        default="gt",
        help="built: also build each home's map from its own RGB-D frames and score every "
        "method on it beside the ground-truth map (docs/mapping.md); default gt",
    )
    p.add_argument(
        "--voxel", type=float, default=0.03, help="with --map built: TSDF voxel in metres (0.03)"
    )
    p.add_argument(
        "--depth-noise",
        type=float,
        default=0.0,
        help="with --map built: scale of the recorded depth's noise model (0 = exact; 1 = Kinect)",
    )


def _built_map(args: argparse.Namespace) -> Any:
    """The ``BuiltMapSettings`` of ``--map built`` (validated), or None for ``--map gt``."""
    if args.map != "built":
        return None
    from simview.eval.built import BuiltMapSettings
    from simview.validate import in_range, non_negative

    in_range(args.voxel, "--voxel", 0.002, 0.5, unit="metres")
    non_negative(args.depth_noise, "--depth-noise")
    return BuiltMapSettings(voxel=args.voxel, depth_noise=args.depth_noise)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "evaluate",
        help="the paper's evaluation: mAP over trials, error analysis, ARI, figures, report",
        description="Explore, render queries, register, fine-tune and retrieve on each home "
        "(reusing up-to-date outputs under REPORT_DIR/work), then write report.html, "
        "results.json and tables.md. --verify adds keypoint-verification rows, --navigate the "
        "InstanceImageNav table (SR, SPL) and episode maps.",
    )
    p.add_argument(
        "--homes",
        nargs="+",
        type=Path,
        required=True,
        metavar="DIR",
        help="scene directories (HM3D layout) or work directories (explore/ + queries/)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="REPORT_DIR")
    p.add_argument(
        "--encoders",
        type=_csv,
        default=None,
        help="comma-separated encoders (default: every registered encoder; missing weights "
        "give a row naming the file); simview:PATH evaluates a given checkpoint",
    )
    p.add_argument(
        "--finetune",
        default=None,
        metavar="PRESET",
        help="SimView preset fine-tuned from each backbone (default b; none = no fine-tuning)",
    )
    p.add_argument(
        "--backbones",
        type=_csv,
        default=None,
        help="backbones to fine-tune (default: every encoder run with weights present)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing report")
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's settings: full exploration, 100 epochs, one fine-tune per trial, "
        "ARI of presets a-d (hours on a CPU)",
    )
    _add_map_flags(p)
    _add_settings(p)
    add_ray_flags(p)
    p.set_defaults(func=_cmd_evaluate)

    d = sub.add_parser(
        "demo",
        help="the main job: generate 3 homes, explore, fine-tune SimView, evaluate, report",
        description="Generate the default homes (seeds 0,1,2), explore them, render query "
        "pools, register with effnet-lite0, fine-tune SimView (preset b), evaluate over 10 "
        "trials and write the report. About 40 minutes on a 2-core CPU; re-running reuses "
        "finished stages. --navigate (a few minutes more) and --verify (about an hour more on "
        "2 cores) add the verification and navigation tables.",
    )
    d.add_argument("--out", type=Path, required=True, metavar="DIR")
    d.add_argument("--seeds", type=_seeds, default=(0, 1, 2), help="home seeds (default 0,1,2)")
    d.add_argument(
        "--furniture",
        choices=("sh3d", "procedural"),
        default=None,
        help="Sweet Home 3D models or procedural pieces (default: sh3d when `simview assets "
        "fetch` has put the library in place, else procedural)",
    )
    d.add_argument(
        "--two-storeys",
        type=_seeds,
        default=(2,),
        metavar="SEEDS",
        help="seeds whose homes have two storeys (default 2; 'none' for none)",
    )
    d.add_argument(
        "--overwrite", action="store_true", help="use a non-empty directory that is not a demo's"
    )
    _add_map_flags(d)
    _add_settings(d)
    add_ray_flags(d)
    d.set_defaults(func=_cmd_demo)
