"""Verification benchmark: mAP without / with selective, calibrated verification, per home.

Usage:
    python bench/verify.py --work WORK_DIR --scratch DIR [--homes home-0,home-1]
        [--memories effnet-lite0,...] [--per-instance K] [--view-mode diverse|cosine]
        [--geometry auto|fundamental|homography] [--size PX] [--views V] [--top N]
        [--batched] [--matching lightglue|mnn] [--verify-all] [--max-probes P]
        [--feature-cache DIR] [--json OUT.json]

``WORK_DIR`` is a ``simview demo`` / ``evaluate`` work directory (``home-*/memory/<name>/``,
``home-*/qfeat/<name>.npy`` and ``home-*/queries/queries.parquet``). Each memory is copied to
``--scratch`` (the copy gets the verification files; its crop paths still point at the
originals, read only), then:

1. ``prepare``: :func:`simview.memory.verification.prepare_verification` — diverse views,
   their keypoints, probes from held-out memory views, calibration (timed) — saved and reloaded
   (:func:`~simview.memory.verification.load_verifier`: queries use the stored keypoints);
2. the query crops (the pool's, embedded once by the stage cache: ``qfeat``) are ranked by max
   cosine (``global``), then answered by :class:`~simview.verify.selective.SelectiveVerifier`
   (``selective``); with ``--verify-all`` also with every query verified (threshold 1).

Latency of a verified query = its verification wall-clock (query keypoints + pairs + RANSAC; the
stored views' keypoints are cached). mAP is the paper's
(:func:`simview.eval.metrics.mean_average_precision`, top-1). Only the crop condition is
measured here (whole photos / phone-camera queries are not in the demo's stage cache).

Verification on the surroundings (context crops, decided between look-alikes: the setting that
helps on the demo homes, ``register --verify-on context``) is measured by ``bench/context.py
--verify context`` instead, which builds the context crops it needs; with ``--verify-photos K``
it also answers whole rendered photos and the phone camera's photos, cropped and whole, without
and with it (docs/verify.md).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np


def _queries(home: Path, per_instance: int | None) -> tuple[list[str], np.ndarray, np.ndarray]:
    from simview.observe.table import read_queries

    t = read_queries(home / "queries", columns=("instance_id", "crop"))
    crops = [str(p.resolve()) for p in t.files("crop")]
    true = t.array("instance_id", np.int64)
    rows = np.arange(len(true))
    if per_instance:
        seen: dict[int, int] = {}
        keep = []
        for i, k in enumerate(true.tolist()):
            seen[k] = seen.get(k, 0) + 1
            if seen[k] <= per_instance:
                keep.append(i)
        rows = np.asarray(keep, np.int64)
    return crops, true, rows


def run_memory(home: Path, name: str, args: argparse.Namespace) -> dict:
    """Prepare one memory and answer its home's query crops globally and selectively."""
    from simview.eval.metrics import mean_average_precision
    from simview.memory.retrieve import retrieve
    from simview.memory.store import Memory
    from simview.memory.verification import (
        PrepareConfig,
        load_verifier,
        prepare_verification,
        save_verification,
    )

    src = home / "memory" / name
    dst = args.scratch / home.name / name
    if dst.exists():
        shutil.rmtree(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copytree(src, dst)
    mem = Memory.load(dst)
    cfg = PrepareConfig(
        top_n=args.top,
        views=args.views,
        view_mode=args.view_mode,
        geometry=args.geometry,
        size=args.size,
        batched=args.batched,
        max_probes=args.max_probes,
        matching=args.matching,
    )
    from simview.verify.keypoints import KeypointMatcher

    matcher = KeypointMatcher(cfg.keypoint_config(), cache_dir=args.feature_cache)
    t0 = time.perf_counter()
    prep = prepare_verification(mem, cfg, matcher)
    prep_s = time.perf_counter() - t0
    save_verification(dst, prep, mem)
    ver = load_verifier(dst, mem, matcher)
    assert ver is not None
    crops, true, rows = _queries(home, args.per_instance)
    qf = np.load(home / "qfeat" / f"{name}.npy")[rows].astype(np.float32)
    rk = retrieve(mem, qf, top_k=1, n_instances=max(cfg.top_n, 5))
    t = true[rows]
    glob = np.asarray([r.instances[0].instance_id for r in rk], np.int64)
    out = {
        "home": home.name,
        "memory": name,
        "queries": int(len(rows)),
        "prepare_s": prep_s,
        "prepare_parts_s": prep.seconds,
        "calibration": {
            k: v for k, v in prep.calibration.to_json().items() if k != "probe_obs_ids"
        },
        "map_global": float(mean_average_precision(t, glob[:, None])),
        "probes": [asdict(p) for p in prep.probes],
    }
    runs = {"selective": ver.cal}
    if args.verify_all:
        runs["verify_all"] = replace(ver.cal, threshold=1.0 + 1e-9)
    for label, cal in runs.items():
        ver.cal = cal
        ids, secs, verified, changed = [], [], [], 0
        for j, (r, q) in enumerate(zip(rows.tolist(), qf, strict=True)):
            a = ver.answer(crops[r], q, rk[j], batched=args.batched)
            top = int(a.ranking.instances[0].instance_id)
            changed += top != glob[j]
            ids.append(top)
            if a.verified:
                secs.append(a.seconds)
                verified.append(j)
        ids_a = np.asarray(ids, np.int64)
        s = np.asarray(secs) if secs else np.zeros(1)
        out[label] = {
            "map": float(mean_average_precision(t, ids_a[:, None])),
            "share_verified": len(verified) / max(len(rows), 1),
            "answers_changed": int(changed),
            "fixed": int(((ids_a == t) & (glob != t)).sum()),
            "broken": int(((ids_a != t) & (glob == t)).sum()),
            "verified_ms_mean": float(s.mean() * 1000) if secs else None,
            "verified_ms_p50": float(np.median(s) * 1000) if secs else None,
            "verified_ms_p90": float(np.percentile(s, 90) * 1000) if secs else None,
        }
        print(
            f"{home.name} {name:<28} {label:<10} mAP {out['map_global']:.3f} -> "
            f"{out[label]['map']:.3f}  verified {100 * out[label]['share_verified']:.0f}%  "
            f"fixed {out[label]['fixed']} broken {out[label]['broken']}  "
            f"ms/verified {out[label]['verified_ms_mean'] or 0:.0f}",
            flush=True,
        )
    ver.cal = runs["selective"]
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints one line per (home, memory, run) and optionally writes JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--scratch", type=Path, required=True)
    ap.add_argument("--homes", default=None, help="comma-separated home-* names (default all)")
    ap.add_argument("--memories", default=None, help="comma-separated memory names (default all)")
    ap.add_argument("--per-instance", type=int, default=None, help="first K queries per instance")
    ap.add_argument("--view-mode", default="diverse", choices=("diverse", "cosine"))
    ap.add_argument("--geometry", default="auto", choices=("auto", "fundamental", "homography"))
    ap.add_argument("--size", type=int, default=192, help="keypoint image side (0 = native)")
    ap.add_argument("--views", type=int, default=3)
    ap.add_argument("--top", type=int, default=3)
    ap.add_argument("--batched", action="store_true")
    ap.add_argument("--matching", default="mnn", choices=("lightglue", "mnn"))
    ap.add_argument("--max-probes", type=int, default=120, help="held-out views to calibrate on")
    ap.add_argument("--verify-all", action="store_true", help="also verify every query")
    ap.add_argument(
        "--feature-cache",
        type=Path,
        default=None,
        help="on-disk cache of stored crops' keypoints (prepare only; queries never use it)",
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    homes = sorted(p for p in args.work.glob("home-*") if (p / "memory").is_dir())
    if args.homes:
        homes = [h for h in homes if h.name in args.homes.split(",")]
    res = []
    for h in homes:
        names = sorted(p.name for p in (h / "memory").iterdir() if (p / "header.json").is_file())
        if args.memories:
            names = [n for n in names if n in args.memories.split(",")]
        for n in names:
            res.append(run_memory(h, n, args))
    doc = {
        "machine": {"platform": platform.platform(), "python": sys.version.split()[0]},
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "settings": {k: str(v) for k, v in asdict(_ns(args)).items()},
        "results": res,
    }
    if res:
        gains = [r["selective"]["map"] - r["map_global"] for r in res]
        doc["average_gain"] = float(np.mean(gains))
        print(f"average mAP gain (selective): {doc['average_gain']:+.4f} over {len(res)} memories")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


def _ns(args: argparse.Namespace):  # noqa: ANN202
    from dataclasses import make_dataclass

    fields = [(k, object) for k in vars(args)]
    return make_dataclass("Args", fields)(**vars(args))


if __name__ == "__main__":
    sys.exit(main())
