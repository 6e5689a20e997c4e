"""CLI for the memory stage: ``simview register`` and ``simview query``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from simview.errors import SimViewError

if TYPE_CHECKING:
    from simview.memory.store import Memory
    from simview.nav.goal import GoalContext
    from simview.nav.locate import Found, FoundInstance


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "register",
        help="embed observation crops into an instance memory",
        description="Embed every crop of one or more observation directories (same scene) and "
        "store the vectors per instance in MEM_DIR (written atomically).",
    )
    p.add_argument("obs_dirs", nargs="+", type=Path, metavar="OBS_DIR")
    p.add_argument("--out", required=True, type=Path, metavar="MEM_DIR", help="memory directory")
    p.add_argument(
        "--encoder",
        default=None,
        help="encoder spec (default effnet-lite0; with --append the memory's own)",
    )
    p.add_argument("--weights", type=Path, default=None, help="weights file for the encoder")
    p.add_argument("--append", action="store_true", help="add to the memory in MEM_DIR")
    p.add_argument("--overwrite", action="store_true", help="replace the memory in MEM_DIR")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto")
    p.add_argument("--dtype", choices=("float32", "float16"), default="float32")
    p.add_argument(
        "--no-calibrate",
        action="store_true",
        help="skip the 'is it in this home' calibration (answers are then uncalibrated)",
    )
    p.add_argument(
        "--verify-calibrate",
        action="store_true",
        help="also choose verification views, cache their keypoints and fit selective "
        "verification on held-out memory views (needs the verify extra; about a minute)",
    )
    p.add_argument(
        "--verify-on",
        choices=("object", "context", "surroundings"),
        default="object",
        help="what --verify-calibrate matches: the object crops (default), the observations' "
        "context crops (explore --context; tells identical objects apart by what is around "
        "them) or those with the object blacked out (docs/verify.md)",
    )
    p.add_argument(
        "--verify-candidates",
        choices=("all", "same-category"),
        default="all",
        help="which of the top candidates --verify-calibrate decides between: all (default) or "
        "only those of the top-1's category (look-alikes; docs/verify.md)",
    )
    p.set_defaults(func=_register)

    c = sub.add_parser(
        "calibrate",
        help="calibrate a memory's 'is it in this home' confidence",
        description="Fit the confidence that a query's object is in this home from the memory's "
        "own views (held-out blocks of each instance against the memory without them, and with "
        "their instance removed) and store it as MEM_DIR/calibration.json (docs/queries.md).",
    )
    c.add_argument("mem_dir", type=Path, metavar="MEM_DIR")
    c.add_argument("--seed", type=int, default=0, help="seed of the held-out draws (0)")
    c.add_argument("--folds", type=int, default=3, help="blocks per instance, one held out (3)")
    c.add_argument("--views", type=int, default=4, help="held-out views per instance (4)")
    c.add_argument("--operating-point", type=float, default=0.5, help="confidence of 'found' (0.5)")
    c.set_defaults(func=_calibrate)

    q = sub.add_parser(
        "query",
        help="retrieve the instance shown in query images",
        description="Embed each image with the memory's encoder (as recorded in its header), "
        "rank the instances by max cosine similarity and place a navigation goal. With --verify "
        "the top instances are re-ranked by keypoint matching (ALIKED + LightGlue + RANSAC): "
        "score' = cosine + min(inliers, 50) / 50 (docs/navigation.md); a memory registered "
        "with --verify-calibrate is instead verified selectively, only when its calibrated "
        "confidence is low, with the combination fitted on its own views (docs/verify.md).",
    )
    q.add_argument("mem_dir", type=Path, metavar="MEM_DIR")
    q.add_argument("images", nargs="+", type=Path, metavar="IMAGE")
    q.add_argument("--top-k", type=int, default=5, help="ranked instances to show")
    q.add_argument("--json", action="store_true", help="one JSON object per image")
    q.add_argument("--no-goal", action="store_true", help="skip navigation goals")
    q.add_argument("--weights", type=Path, default=None, help="weights instead of the recorded")
    q.add_argument("--batch-size", type=int, default=64)
    q.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto")
    q.add_argument(
        "--crop",
        choices=("auto", "full", "given"),
        default=None,
        help="how a photo is cut: auto (default; the whole photo and candidate regions, each "
        "instance scored by its best region), full (the image as given, one region), given "
        "(the --box); docs/queries.md",
    )
    q.add_argument(
        "--box",
        default=None,
        metavar="X0,Y0,X1,Y1",
        help="the object's box in pixels of the upright photo (implies --crop given)",
    )
    v = q.add_argument_group("keypoint verification")
    v.add_argument("--verify", action="store_true", help="re-rank by keypoint verification")
    v.add_argument("--verify-top", type=int, default=5, help="instances verified (N = 5)")
    v.add_argument("--verify-views", type=int, default=3, help="crops matched per instance (M = 3)")
    v.add_argument("--verify-lambda", type=float, default=1.0, help="weight of the inlier term (1)")
    v.add_argument("--verify-cap", type=int, default=50, help="inlier count that saturates (50)")
    v.add_argument("--features", choices=("aliked", "disk"), default="aliked")
    v.add_argument("--device", default="cpu", help="torch device for matching (cpu)")
    q.set_defaults(func=_query)


def _register(args: argparse.Namespace) -> int:
    from simview.io import check_output, output_lock

    if args.batch_size < 1:
        raise SimViewError(f"--batch-size must be >= 1, got {args.batch_size}")
    out = args.out.expanduser().resolve()
    exists = (out / "header.json").is_file()
    if exists and not (args.append or args.overwrite):
        raise SimViewError(
            f"{out} already holds a memory; pass --append to add observations or --overwrite"
        )
    if args.append and args.overwrite:
        raise SimViewError("--append and --overwrite exclude each other")
    if args.verify_on != "object" and not args.verify_calibrate:
        raise SimViewError(f"--verify-on {args.verify_on} needs --verify-calibrate")
    if args.verify_candidates != "all" and not args.verify_calibrate:
        raise SimViewError(f"--verify-candidates {args.verify_candidates} needs --verify-calibrate")
    # Lock --out and prove it can be written before any embedding (a long run must not fail at
    # its end); the save below takes the same lock again.
    with output_lock(out, "memory directory"):
        check_output(out, overwrite=True, marker="header.json", what="memory directory")
        mem = _build_or_append(args, out, exists)
        if args.verify_on != "object":
            from simview.memory.verification import verification_images

            verification_images(mem, args.verify_on)  # no context crops: refused before saving
        note = _calibrate_memory(mem) if not args.no_calibrate else "uncalibrated (--no-calibrate)"
        path = mem.save(out)
    h = mem.header
    print(
        f"{path}: {h.count} vectors of {h.n_instances} instances "
        f"({h.encoder}, d={h.dim}, {h.dtype}, {len(h.sources)} source(s)); {note}"
    )
    if args.verify_calibrate:
        from simview.memory.verification import (
            PrepareConfig,
            context_prepare_config,
            prepare_verification,
            save_verification,
        )

        if args.verify_on == "object":
            cfg = PrepareConfig(candidates=args.verify_candidates)
        else:  # the settings context verification was measured with (docs/verify.md)
            cfg = context_prepare_config(mem, args.verify_on, args.verify_candidates)
        prep = prepare_verification(mem, cfg)
        save_verification(path, prep, mem)
        c = prep.calibration
        print(
            f"{path}: verification calibrated on {c.probes} held-out views: top-1 "
            f"{c.accuracy_global:.3f} -> {c.accuracy_selective:.3f} verifying "
            f"{100 * c.share_verified:.0f}% (threshold {c.threshold:.3f}; matching {c.images})"
        )
    return 0


def _calibrate_memory(mem: Memory) -> str:
    """Calibrate ``mem`` in place when it can be; one line saying what happened."""
    from simview.memory.calibrate import calibrate

    try:
        mem.calibration = calibrate(mem)
    except SimViewError as e:
        return f"uncalibrated ({e})"
    c = mem.calibration
    return f"calibrated: found at score >= {c.threshold:.4f} (AUROC {c.auroc:.3f} on its own views)"


def _calibrate(args: argparse.Namespace) -> int:
    from simview.io import output_lock
    from simview.memory.calibrate import CalibrationConfig, calibrate
    from simview.memory.files import save_calibration
    from simview.memory.store import Memory

    cfg = CalibrationConfig(
        folds=args.folds,
        per_instance=args.views,
        seed=args.seed,
        operating_point=args.operating_point,
    )
    out = args.mem_dir.expanduser().resolve()
    mem = Memory.load(out)
    cal = calibrate(mem, cfg)
    with output_lock(out, "memory directory"):
        path = save_calibration(out, cal)
    print(
        f"{path}: found at score >= {cal.threshold:.4f} (confidence >= {cal.operating_point}); "
        f"{cal.positives} held-out views, AUROC {cal.auroc:.3f} on the memory's own views"
    )
    return 0


def _build_or_append(args: argparse.Namespace, out: Path, exists: bool) -> Memory:
    from simview.memory import encoding
    from simview.memory.store import Memory

    kw = {"batch_size": args.batch_size, "precision": args.precision, "progress": True}
    if args.append and exists:
        old = Memory.load(out)
        spec = args.encoder or old.header.encoder_spec
        weights = args.weights
        if weights is None and args.encoder is None and old.header.weights:
            weights = Path(old.header.weights)
        enc = encoding.build_encoder(spec, weights=weights)
        mem = old.append(args.obs_dirs, enc, **kw)  # type: ignore[arg-type]
    else:
        spec = args.encoder or "effnet-lite0"
        enc = encoding.build_encoder(spec, weights=args.weights)
        mem = Memory.build(
            args.obs_dirs,
            enc,
            encoder_spec=spec,
            weights=args.weights,
            dtype=args.dtype,
            **kw,  # type: ignore[arg-type]
        )
    return mem


def _fmt(v: tuple[float, float, float] | None) -> str:
    return "-" if v is None else "(" + ", ".join(f"{c:.2f}" for c in v) + ")"


def _scores(r: FoundInstance) -> str:
    """``score S`` of a ranked instance; with its cosine and inliers once verified."""
    if not r.verified:
        return f"score {r.score:.4f}"
    if r.inliers is None:
        return f"score {r.score:.4f} (cosine, not verified)"
    return f"score {r.score:.4f} (cosine {r.cosine:.4f}, {r.inliers} inliers)"


def _verdict(f: Found) -> str:
    """The answer's lead: 'not in this home ... closest:' below the operating point."""
    return "" if f.found else "not in this home as far as I know — closest: "


def _conf(f: Found) -> str:
    reg = "" if f.region is None else "region " + ",".join(str(v) for v in f.region) + " "
    if f.confidence is None:
        return reg + "confidence uncalibrated "
    return reg + f"confidence {f.confidence:.2f} "


def _query(args: argparse.Namespace) -> int:
    from simview.memory.store import Memory
    from simview.nav.goal import goal_context
    from simview.nav.locate import locate
    from simview.observe.regions import parse_box

    if args.top_k < 1:
        raise SimViewError(f"--top-k must be >= 1, got {args.top_k}")
    crop = args.crop or ("given" if args.box is not None else "auto")
    if crop == "given" and args.box is None:
        raise SimViewError("--crop given needs --box x0,y0,x1,y1 (pixels of the upright photo)")
    if args.box is not None and crop != "given":
        raise SimViewError(f"--box is only used with --crop given, not --crop {crop}")
    boxes = None if args.box is None else [parse_box(args.box)] * len(args.images)
    verify = matcher = None
    if args.verify:
        from simview.verify.keypoints import KeypointConfig, KeypointMatcher
        from simview.verify.rerank import VerifyConfig

        verify = VerifyConfig(
            top_n=args.verify_top,
            per_instance=args.verify_views,
            lam=args.verify_lambda,
            cap=args.verify_cap,
        )
        matcher = KeypointMatcher(KeypointConfig(features=args.features, device=args.device))
    mem = Memory.load(args.mem_dir)
    selective = None
    if args.verify:
        from simview.memory.verification import load_verifier

        selective = load_verifier(args.mem_dir, mem)  # calibrated on the memory's own views
        if selective is not None:
            verify = matcher = None
    # Goals are placed after retrieval succeeded (a bad image fails before the scene loads).
    ctx: GoalContext | None = None
    note = ""

    def goals(instance_id: int) -> tuple[float, float, float] | None:
        nonlocal ctx, note
        if ctx is None and not note:
            ctx, note = goal_context(mem)
        return None if ctx is None else ctx.goal(instance_id)

    found = locate(
        mem,
        args.images,
        goals=None if args.no_goal else goals,
        top_k=args.top_k,
        weights=args.weights,
        batch_size=args.batch_size,
        precision=args.precision,
        verify=verify,
        matcher=matcher,
        crop=crop,
        boxes=boxes,
        selective=selective,
    )
    lines = []
    for f in found:
        best = f.best
        if args.json:
            lines.append(json.dumps(f.to_json()))
        else:
            lines.append(
                f"{f.image}: {_verdict(f)}instance {best.instance_id} ({best.category}) "
                f"{_scores(best)} position {_fmt(best.position)} goal {_fmt(f.goal)} "
                f"{_conf(f)}({f.seconds * 1000:.0f} ms)"
            )
            for rank, r in enumerate(f.ranking[1:], start=2):
                lines.append(f"  {rank}. instance {r.instance_id} ({r.category}) {_scores(r)}")
    if note and not args.no_goal:
        print(f"simview query: note: {note}", file=sys.stderr)
    print("\n".join(lines))
    return 0
