"""Verification benchmark: query latency and mAP with and without keypoint verification.

Usage:
    python bench/verify.py --memory MEM_DIR --queries QUERY_DIR [--per-instance K] [--limit N]
        [--keypoints-queries K] [--json OUT.json]

Same run, same queries (the query directory's crops, as the evaluation embeds them):

- ``embedding``: embed with the memory's encoder + max-cosine retrieval (latency per query =
  embedding + retrieval time / queries);
- ``embedding+verify``: the same ranking re-ranked by ALIKED + LightGlue + RANSAC on the top 5
  instances × 3 crops (latency adds the per-query verification time, features cached within the
  run, so a query's first sight of a crop pays its extraction);
- ``inliers-first``: the same inlier counts, ranked inliers-first (no extra matching);
- ``keypoints`` (with ``--keypoints-queries K > 0``): the matching-only baseline on the first K
  queries (one per instance, in instance order), 3 views of every instance.

mAP is the paper's (top-1 per query, averaged per instance, then over instances;
``simview.eval.metrics.mean_average_precision``).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints a table and optionally writes JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--memory", type=Path, required=True)
    ap.add_argument("--queries", type=Path, required=True)
    ap.add_argument("--limit", type=int, default=None, help="first N queries only")
    ap.add_argument("--per-instance", type=int, default=None, help="first K queries per instance")
    ap.add_argument("--keypoints-queries", type=int, default=0)
    ap.add_argument("--features", default="aliked", choices=("aliked", "disk"))
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    import pyarrow.parquet as pq

    from simview.eval.metrics import mean_average_precision
    from simview.memory import encoding
    from simview.memory.query import memory_encoder
    from simview.memory.retrieve import retrieve
    from simview.memory.store import Memory
    from simview.verify.keypoints import KeypointConfig, KeypointMatcher
    from simview.verify.rerank import (
        VerifyConfig,
        keypoint_rankings,
        ranked_ids,
        rerank,
        verify_rankings,
    )

    mem = Memory.load(args.memory)
    tab = pq.read_table(args.queries / "queries.parquet").to_pydict()
    crops = [str((args.queries / c).resolve()) for c in tab["crop"]]
    true = np.asarray(tab["instance_id"], np.int64)
    if args.per_instance:
        seen: dict[int, int] = {}
        keep = []
        for i, t in enumerate(true.tolist()):
            seen[t] = seen.get(t, 0) + 1
            if seen[t] <= args.per_instance:
                keep.append(i)
        crops, true = [crops[i] for i in keep], true[keep]
    if args.limit:
        crops, true = crops[: args.limit], true[: args.limit]
    n = len(crops)
    enc = memory_encoder(mem)
    encoding.embed(enc, crops[:2])  # warm-up
    t0 = time.perf_counter()
    q = encoding.embed(enc, crops)
    rk = retrieve(mem, q, top_k=1)
    t_emb = (time.perf_counter() - t0) / n
    vcfg = VerifyConfig()
    matcher = KeypointMatcher(KeypointConfig(features=args.features))
    matcher.features(crops[0])  # model load outside the timing
    matcher.stats = type(matcher.stats)()

    def tick(done: int, total: int) -> None:
        print(f"verified {done}/{total}", file=sys.stderr, flush=True)

    ver = verify_rankings(mem, crops, q, rk, vcfg, matcher, progress=tick)
    t_ver = np.array([v.seconds for v in ver])
    width = 5
    rows = {
        "embedding": (ranked_ids(rk, width), t_emb * 1000, 0.0),
        "embedding+verify": (ranked_ids(ver, width), (t_emb + t_ver.mean()) * 1000, 0.0),
    }
    icfg = replace(vcfg, mode="inliers")
    inl_rank = []
    for v, r in zip(ver, rk, strict=True):
        by_id = {x.instance_id: x.inliers for x in v.instances}
        head = r.instances[: vcfg.top_n]
        order, _ = rerank(
            [x.score for x in r.instances], [by_id[x.instance_id] for x in head], icfg
        )
        inl_rank.append([r.instances[j].instance_id for j in order[:width]])
    rows["inliers-first"] = (np.asarray(inl_rank), rows["embedding+verify"][1], 0.0)
    out = {
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0]},
        "memory": str(args.memory.resolve()),
        "encoder": mem.header.encoder,
        "queries": n,
        "instances_queried": int(len(np.unique(true))),
        "memory_instances": int(len(mem.segment_ids)),
        "verify": asdict(vcfg),
        "keypoints": matcher.describe(),
        "verify_ms_p50": float(np.median(t_ver) * 1000),
        "verify_ms_p90": float(np.percentile(t_ver, 90) * 1000),
        "rows": {},
    }
    if args.keypoints_queries > 0:
        first = {}
        for i, t in enumerate(true.tolist()):
            first.setdefault(t, i)
        sel = sorted(first.values())[: args.keypoints_queries]
        km = KeypointMatcher(KeypointConfig(features=args.features))
        km._cache = matcher._cache  # reuse the extracted features
        kr = keypoint_rankings(mem, [crops[i] for i in sel], 3, km, progress=tick)
        rows["keypoints (subset)"] = (
            ranked_ids(kr, width),
            float(np.mean([r.seconds for r in kr]) * 1000),
            1.0,
        )
        sub_true = true[sel]
        out["keypoints_subset"] = [int(i) for i in sel]
    print(f"{n} queries of {len(np.unique(true))} instances; memory {mem!r}")
    print(f"{'method':<22} {'mAP':>6} {'top-1':>6} {'ms/query':>9}")
    for name, (ids, ms, subset) in rows.items():
        t = sub_true if subset else true
        m = mean_average_precision(t, ids)
        top1 = float((ids[:, 0] == t).mean())
        out["rows"][name] = {"map": m, "top1": top1, "ms_per_query": ms, "queries": int(len(t))}
        print(f"{name:<22} {m:6.3f} {top1:6.3f} {ms:9.1f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
