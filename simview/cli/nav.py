"""CLI for the nav stage: ``simview episodes`` and ``simview navigate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    e = sub.add_parser(
        "episodes",
        help="InstanceImageNav-style episodes (start pose, goal instance, goal image)",
        description="Sample episodes on HOME: an observation directory of `simview explore` "
        "(its free space, scene and camera points) or a scene directory (free space computed "
        "with the default robot). Starts lie 1.5-15 m (geodesic) from the goal region: free "
        "cells within 1 m of the object that see it. See docs/navigation.md.",
    )
    e.add_argument("home", type=Path, metavar="HOME", help="observation or scene directory")
    e.add_argument("--out", required=True, type=Path, metavar="EP_DIR", help="output directory")
    e.add_argument("--per-instance", type=int, default=3, help="episodes per goal instance (3)")
    e.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    e.add_argument("--min-distance", type=float, default=1.5, help="min geodesic start, m (1.5)")
    e.add_argument("--max-distance", type=float, default=15.0, help="max geodesic start, m (15)")
    e.add_argument(
        "--queries", type=Path, default=None, help="take goal images from this query dir"
    )
    e.add_argument("--image-size", type=int, default=512, help="rendered goal image side (512)")
    e.add_argument("--overwrite", action="store_true", help="replace a previous episode dir")
    e.set_defaults(func=_episodes)

    n = sub.add_parser(
        "navigate",
        help="retrieve the goal, plan on the free-space map, follow, score SR / SPL",
        description="For each episode: retrieve the goal image's instance from the memory "
        "(optionally verified by keypoints, or by keypoints alone), plan an A* path to a free cell "
        "within 1 m of it that sees it, follow it and stop. Success: within 1 m of the true "
        "object and seeing it. Writes RUN_DIR/results.json and RUN_DIR/episodes.jsonl.",
    )
    n.add_argument("mem_dirs", nargs="+", type=Path, metavar="MEM_DIR", help="one memory per home")
    n.add_argument(
        "--episodes",
        nargs="+",
        required=True,
        type=Path,
        metavar="EP_DIR",
        help="episode directories, one per MEM_DIR, same order",
    )
    n.add_argument("--out", required=True, type=Path, metavar="RUN_DIR", help="run directory")
    n.add_argument("--method", choices=("embedding", "keypoints"), default="embedding")
    n.add_argument("--verify", action="store_true", help="re-rank by keypoint verification")
    n.add_argument("--verify-top", type=int, default=5, help="instances verified (N = 5)")
    n.add_argument("--verify-views", type=int, default=3, help="crops matched per instance (M = 3)")
    n.add_argument("--verify-lambda", type=float, default=1.0, help="weight of the inlier term (1)")
    n.add_argument("--verify-cap", type=int, default=50, help="inlier cap (50)")
    n.add_argument("--features", choices=("aliked", "disk"), default="aliked")
    n.add_argument("--device", default="cpu", help="torch device for matching (cpu)")
    n.add_argument("--feature-cache", default=None, help="directory caching keypoint features")
    n.add_argument("--overwrite", action="store_true", help="replace a previous run")
    n.set_defaults(func=_navigate)


def _episodes(args: argparse.Namespace) -> int:
    from simview.nav.episodes import EpisodeConfig, make_episodes

    cfg = EpisodeConfig(
        per_instance=args.per_instance,
        seed=args.seed,
        min_distance=args.min_distance,
        max_distance=args.max_distance,
        image_size=args.image_size,
    )
    doc = make_episodes(
        args.home, args.out, cfg, queries_dir=args.queries, overwrite=args.overwrite
    )
    print(
        f"{doc['episodes_total']} episodes for {doc['goal_instances'] - len(doc['skipped'])} of "
        f"{doc['goal_instances']} goal instances of {doc['scene']} in {doc['seconds']:.1f} s "
        f"-> {args.out.expanduser().resolve()}"
    )
    if doc["skipped"]:
        print(
            f"simview episodes: note: {len(doc['skipped'])} goal instances skipped", file=sys.stderr
        )
    return 0


def _navigate(args: argparse.Namespace) -> int:
    from simview.nav.navigate import NavConfig, run_navigation

    cfg = NavConfig(
        method=args.method,
        verify=args.verify,
        verify_top=args.verify_top,
        verify_views=args.verify_views,
        verify_lambda=args.verify_lambda,
        verify_cap=args.verify_cap,
        features=args.features,
        device=args.device,
        feature_cache=args.feature_cache,
    )
    doc = run_navigation(
        args.mem_dirs,
        args.episodes,
        args.out,
        cfg,
        overwrite=args.overwrite,
        progress=lambda s: print(s, file=sys.stderr),
    )
    for home, s in list(doc["homes"].items()) + [("all", doc["overall"])]:
        print(
            f"{doc['method']:<17} {home:<12} episodes {s['episodes']:>4}  SR {s['success']:.3f}  "
            f"SPL {s['spl']:.3f}  final dist {s['final_distance']:.2f} m  "
            f"latency {s.get('latency_ms', float('nan')):.0f} ms/query"
        )
    print(f"-> {args.out.expanduser().resolve()}")
    return 0
