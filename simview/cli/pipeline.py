"""CLI: ``simview pipeline HOME --out DIR`` (explore, register, fine-tune, re-register)."""

from __future__ import annotations

import argparse
from pathlib import Path

from simview.cli.observe import load_scene_spec

#: (spacing m, headings, width, height) of the demo's exploration
#: (``simview.eval.config.ExploreSettings``), the default here.
DEMO_EXPLORE = (0.6, 8, 320, 240)
#: The paper's (SimView §IV; ``ExploreConfig``'s own defaults), with ``--paper``.
PAPER_EXPLORE = (0.30, 12, 640, 480)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``simview pipeline``."""
    p = sub.add_parser(
        "pipeline",
        help="explore, register, fine-tune and re-register a home in one resumable run",
        description="Explore HOME and embed its crops while it renders (pretrained memory in "
        "DIR/memory as soon as exploration ends), fine-tune SimView (DIR/finetune), then "
        "re-register by running only the fine-tuned tail on the stored frozen-trunk outputs "
        "(DIR/simview-memory). Seconds per stage in DIR/timings.json. Run it again after a "
        "kill to resume. See docs/pipeline.md.",
    )
    p.add_argument("home", metavar="HOME", help="scene directory, or home:SEED (procedural)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="run directory")
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's exploration (0.30 m grid, 12 headings, 640x480); default the demo's "
        "(0.6 m, 8 headings, 320x240)",
    )
    p.add_argument("--max-points", type=int, default=None, help="visit a seeded subset of N")
    p.add_argument("--workers", type=int, default=2, help="render processes (default 2)")
    p.add_argument("--seed", type=int, default=0, help="exploration and fine-tuning seed (0)")
    p.add_argument("--encoder", default="effnet-lite0", help="encoder spec (effnet-lite0)")
    p.add_argument("--epochs", type=int, default=10, help="fine-tuning epochs (demo: 10)")
    p.add_argument(
        "--max-per-instance", type=int, default=24, help="fine-tuning crops per instance (24)"
    )
    p.add_argument("--bank-size", type=int, default=4, help="cached views per crop (demo: 4)")
    p.add_argument("--no-prune", action="store_true", help="embed every crop")
    p.add_argument("--prune-radius", type=float, default=0.35, help="metres (default 0.35)")
    p.add_argument("--prune-angle", type=float, default=1.0, help="degrees (default 1)")
    p.add_argument("--prune-iou", type=float, default=0.80, help="box IoU (default 0.80)")
    p.add_argument(
        "--trunk-dtype", choices=("float16", "float32"), default="float16", help="trunk storage"
    )
    p.add_argument("--batch-size", type=int, default=32, help="crops per forward pass (32)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_pipeline)


def _pipeline(args: argparse.Namespace) -> int:
    from simview.errors import SimViewError
    from simview.observe.explore import ExploreConfig
    from simview.observe.prune import PruneConfig
    from simview.pipeline import PipelineConfig, run_pipeline
    from simview.train.config import FinetuneConfig

    if args.batch_size < 1:
        raise SimViewError(f"--batch-size must be >= 1, got {args.batch_size}")
    spacing, headings, width, height = PAPER_EXPLORE if args.paper else DEMO_EXPLORE
    ecfg = ExploreConfig(
        spacing=spacing,
        headings=headings,
        width=width,
        height=height,
        max_points=args.max_points,
        seed=args.seed,
        workers=args.workers,
    )
    fcfg = FinetuneConfig(
        encoder=args.encoder,
        epochs=args.epochs,
        max_per_instance=args.max_per_instance,
        bank_size=args.bank_size,
        seed=args.seed,
        progress=not args.no_progress,
    )
    prune = (
        None
        if args.no_prune
        else PruneConfig(radius=args.prune_radius, angle=args.prune_angle, iou=args.prune_iou)
    )
    cfg = PipelineConfig(
        explore=ecfg,
        finetune=fcfg,
        prune=prune,
        batch_size=args.batch_size,
        trunk_dtype=args.trunk_dtype,
    )
    scene, scene_dir = load_scene_spec(args.home)
    res = run_pipeline(scene, args.out, cfg, scene_dir=scene_dir, progress=not args.no_progress)
    st = res.timings["stages"]
    e = st.get("explore_register", {})
    print(
        f"pretrained memory {res.memory} after {res.timings.get('to_memory', float('nan')):.1f} s "
        f"({e.get('embedded', '?')} of {e.get('crops', '?')} crops embedded, "
        f"{e.get('pruned', '?')} near-duplicates pruned)"
    )
    print(
        f"SimView memory {res.simview_memory} after "
        f"{res.timings.get('to_simview_memory', float('nan')):.1f} s "
        f"(timings: {res.out / 'timings.json'})"
    )
    return 0
