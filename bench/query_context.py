"""`simview query --box --verify` on the demo pool: the product path against the benchmark.

For each home, starting from a finished ``simview demo`` output (``--base``) and the work
directory of a ``bench/context.py --verify context --verify-memories simview --verify-matching
mnn --verify-views 12 --verify-holdout 0.3 --verify-with-context`` run (``--bench``):

1. the demo's SimView memory is saved again with the context features that run embedded, its
   source being that run's exploration with context crops (same obs_ids, same crops);
2. its context verifier is prepared with the settings ``simview register --verify-calibrate
   --verify-on context --verify-candidates same-category`` uses (the run's keypoint cache is
   reused, so no view is described again) and saved with it;
3. the saved memory and verifier are loaded as ``simview query`` loads them, and every pool query
   is answered as a photo with its box: ``answer_queries(memory, goal images, boxes=...,
   selective=load_verifier(...))``.

It prints, per home, the share of pool queries whose top-1 equals the benchmark's, the share
verified, the seconds for the pool, the median seconds of a verified photo and the demo's trials
scored on the answers (``bench.context.score_ids``); results go to ``--out/results.json``::

    python bench/query_context.py --base DEMO --bench CTXBENCH --out DIR [--homes home-0 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.context import score_ids, with_context  # noqa: E402
from simview.eval.config import demo_config  # noqa: E402
from simview.eval.twins import identical_sets  # noqa: E402
from simview.memory.query import answer_queries  # noqa: E402
from simview.memory.store import Memory  # noqa: E402
from simview.memory.verification import (  # noqa: E402
    context_prepare_config,
    load_verifier,
    prepare_verification,
    save_verification,
)
from simview.observe.table import read_queries  # noqa: E402
from simview.scene.hm3d_io import load_scene  # noqa: E402
from simview.verify.keypoints import KeypointMatcher  # noqa: E402

log = logging.getLogger("bench.query_context")
MEMORY = "simview-effnet-lite0-b-s0"


def context_memory(base: Path, bench: Path, home: str, factor: float) -> Memory:
    """The demo's SimView memory with the bench's context features, sourced from its context run."""
    mem = Memory.load(base / "work" / home / "memory" / MEMORY, mmap=False)
    ctx_obs = bench / f"f{factor:g}" / home / "explore-context"
    old = str(mem.header.sources[0].path)
    src = dataclasses.replace(mem.header.sources[0], path=str(ctx_obs))
    ctx = np.load(bench / f"f{factor:g}" / home / f"ctx-{MEMORY}.npy")
    m = with_context(mem, ctx, factor)
    crops = np.asarray([str(c).replace(old, str(ctx_obs), 1) for c in m.crop], object)
    return Memory(
        dataclasses.replace(m.header, sources=(src,)), np.asarray(m.vectors), m.obs_id,
        m.instance_id, crops, m.source, m.source_obs_id, m.instances, context=np.asarray(m.context),
    )  # fmt: skip


def run_home(base: Path, bench: Path, out: Path, home: str, factor: float) -> dict[str, object]:
    hw = base / "work" / home
    mem = context_memory(base, bench, home, factor)
    t0 = time.perf_counter()
    d = mem.save(out / home / "memory")
    cfg = context_prepare_config(mem, "context", "same-category")  # as `simview register`
    cache = bench / f"f{factor:g}" / home / "simview" / "keypoints"
    prep = prepare_verification(mem, cfg, KeypointMatcher(cfg.keypoint_config(), cache_dir=cache))
    save_verification(d, prep, mem)
    t1 = time.perf_counter()
    loaded = Memory.load(d)
    ver = load_verifier(d, loaded)
    if ver is None:
        raise SystemExit(f"{d}: no verifier was saved")
    q = read_queries(hw / "queries")
    photos = [str(p) for p in q.files("image")]
    box = np.stack([q.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
    boxes = [(int(b[0]), int(b[1]), int(b[2]), int(b[3])) for b in box]
    t2 = time.perf_counter()
    ans = answer_queries(loaded, photos, boxes=boxes, selective=ver)
    t3 = time.perf_counter()
    ids = np.asarray([[r.instance_id for r in a.ranking.instances] for a in ans], np.int64)
    weight = json.loads((bench / "results.json").read_text())[f"{home}@{factor:g}"]["simview"][
        "calibration"
    ]["weight"]
    # the bench/context.py run's file: its views, calibrated weight and holdout (0.3 m on the
    # demo), named as bench.context.verify_on_context names it
    tag = f"context-same-category-p6-cosine-mnn-v{cfg.views}-pool0"
    tag += f"-w{weight:g}" if weight else ""
    tag += f"-r{cfg.holdout_radius:g}" if cfg.holdout_radius != 0.75 else ""
    ref = np.load(bench / f"f{factor:g}" / home / "simview" / f"verify-{tag}.npz")["ids"]
    scene = load_scene(base / "homes" / home)
    cats = {i: ins.category for i, ins in scene.instances.items()}
    dc = demo_config()
    verified = [a.seconds for a in ans if a.verified]
    return {
        "photos": len(ans),
        "threshold": ver.cal.threshold,
        "holdout_radius": ver.cal.holdout_radius,
        "verified": round(len(verified) / max(1, len(ans)), 4),
        "top1_equal_bench": round(float(np.mean(ids[:, 0] == ref[:, 0])), 4),
        "prepare_s": round(t1 - t0, 1),
        "answer_s": round(t3 - t2, 1),
        "verified_photo_s_median": round(float(np.median(verified)), 3) if verified else None,
        "score": score_ids(
            ids,
            q.array("instance_id", np.int64),
            cats,
            identical_sets(scene),
            dc.trials,
            dc.queries.per_trial,
            dc.queries.seed,
        ),  # fmt: skip
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="a finished simview demo output")
    ap.add_argument("--bench", type=Path, required=True, help="bench/context.py's --work")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--homes", nargs="+", default=["home-0", "home-1", "home-2"])
    ap.add_argument("--factor", type=float, default=2.0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    res = {h: run_home(args.base, args.bench, args.out, h, args.factor) for h in args.homes}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
