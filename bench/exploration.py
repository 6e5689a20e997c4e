"""How the robot explores: a camera looking down, fill points, and what they do to retrieval.

    python bench/exploration.py --base DEMO_OUT --work DIR [--homes home-0 home-1 home-2]
        [--variants base p45 fillp45] [--pretrained]

Starts from a finished ``simview demo`` output (``--base``: its homes, query pools, query
features and fine-tuned checkpoints) and, per home and exploration variant:

1. explores the home with the demo's settings (0.6 m grid, 8 headings, 320x240) changed by the
   variant, with context crops (factor 2, docs/context.md):

   - ``base``: the demo's exploration (level camera, the paper's setting);
   - ``p30`` / ``p45``: a second frame at every heading pitched 30 / 45 degrees down;
   - ``fill``: fill points where the grid leaves free space uncovered
     (:func:`simview.observe.explore.exploration_points`);
   - ``fillp30`` / ``fillp45``: both;

2. registers the crops and their context crops with the demo's SimView checkpoint (fine-tuned on
   the demo's level-camera exploration: not fine-tuned again here) and, with ``--pretrained``,
   with the pretrained encoder (object crops only);
3. scores the demo's trials on the home's query pool (K = 10 queries per instance, 10 trials;
   the pool is the demo's, so query cameras were kept away from the demo's points, not from a
   variant's fill points): mAP and the twins' same-category share (goals in an identical set,
   :func:`simview.eval.twins.twin_scores`), object only and with the calibrated context weight.

With ``--verify`` it also answers every pool query with selective verification on context
crops over the object + context ranking (the README's best row at the level camera:
``bench/context.py --verify context --verify-matching mnn --verify-views 6 --verify-holdout
0.3 --verify-with-context``, i.e. :func:`bench.context.verify_on_context`), calibrated on the
variant's own memory (row ``simview + context, verified``; ~0.2 s a memory row to prepare).

Memories are cached under ``WORK/<home>/<variant>-mem`` (``<variant>-pretrained-mem``), the
explorations under ``WORK/<home>/<variant>``, the verification under
``WORK/<home>/<variant>-verify``; results go to ``WORK/results.json``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.context import pool_contexts, verify_on_context  # noqa: E402
from simview.eval.config import demo_config  # noqa: E402
from simview.eval.pool import pool_context_crops  # noqa: E402
from simview.eval.scoring import rank_pool  # noqa: E402
from simview.eval.twins import identical_sets, twin_scores  # noqa: E402
from simview.memory.context import calibrate, rank_with_context  # noqa: E402
from simview.memory.encoding import build_encoder, embed  # noqa: E402
from simview.memory.store import Memory  # noqa: E402
from simview.observe.explore import ExploreConfig, explore  # noqa: E402
from simview.observe.table import read_observations, read_queries  # noqa: E402
from simview.scene.hm3d_io import load_scene  # noqa: E402

log = logging.getLogger("bench.exploration")

#: variant → (pitches, fill)
VARIANTS: dict[str, tuple[tuple[float, ...], bool]] = {
    "base": ((0.0,), False),
    "p30": ((0.0, -30.0), False),
    "p45": ((0.0, -45.0), False),
    "fill": ((0.0,), True),
    "fillp30": ((0.0, -30.0), True),
    "fillp45": ((0.0, -45.0), True),
}
FACTOR = 2.0


def _memory(path: Path, obs: Path, spec: str, context: bool) -> tuple[Memory, float]:
    if (path / "header.json").is_file():
        return Memory.load(path, mmap=False), 0.0
    t0 = time.perf_counter()
    mem = Memory.build(obs, build_encoder(spec), encoder_spec=spec, context=context)
    mem.save(path)
    return mem, time.perf_counter() - t0


def _cached(path: Path, make):  # type: ignore[no-untyped-def]
    if path.is_file():
        return np.load(path)
    arr = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, arr)
    return arr


def run_home(
    base: Path, work: Path, home: str, variants: list[str], pretrained: bool, verify: bool
) -> dict:
    """Every variant of one home: rows, seconds, and the scores."""
    cfg = demo_config()
    hw = base / "work" / home
    scene_dir = base / "homes" / home
    scene = load_scene(scene_dir)
    twins = identical_sets(scene)
    cats = {i: ins.category for i, ins in scene.instances.items()}
    pool_ids = read_queries(hw / "queries", columns=("instance_id",)).array("instance_id", np.int64)
    sim = next(d for d in sorted((hw / "finetune").iterdir()) if (d / "simview.pt").is_file())
    spec = f"simview:{sim / 'simview.pt'}"
    q_obj = np.load(hw / "qfeat" / f"simview-{sim.name}.npy")
    q_ctx = _cached(
        work / home / f"qctx-simview-{sim.name}.npy",
        lambda: embed(build_encoder(spec), pool_context_crops(hw / "queries", FACTOR)),
    )
    s = cfg.explore
    demo = ExploreConfig(
        spacing=s.spacing, headings=s.headings, width=s.size[0], height=s.size[1], context=FACTOR
    )
    out: dict[str, object] = {}
    for v in variants:
        pitches, fill = VARIANTS[v]
        obs = work / home / v
        t_explore = 0.0
        if not (obs / "observations.parquet").is_file():
            t0 = time.perf_counter()
            ecfg = replace(demo, pitches=pitches, fill=fill)
            explore(scene, obs, ecfg, scene_dir=scene_dir, overwrite=True)
            t_explore = time.perf_counter() - t0
        summary = json.loads((obs / "summary.json").read_text())
        mem, t_reg = _memory(work / home / f"{v}-mem", obs, spec, context=True)
        cal = calibrate(mem)
        res: dict[str, object] = {
            "points": summary["points"],
            "frames": summary["frames"],
            "rows": len(mem.instance_id),
            "seconds_explore": round(t_explore, 1) or None,
            "seconds_register": round(t_reg, 1) or None,
            "context_weight": cal.weight,
        }
        for row, w in (("simview", 0.0), ("simview + context", cal.weight)):
            r = rank_with_context(mem, q_obj, q_ctx, w, ranked=len(mem.segment_ids))
            sc = twin_scores(
                r.ids, pool_ids, cats, twins, cfg.trials, cfg.queries.per_trial, cfg.queries.seed
            )
            res[row] = sc
        if verify:
            t0 = time.perf_counter()
            imgs = pool_contexts(hw / "queries", FACTOR)[0]
            ids, info = verify_on_context(
                mem, q_obj, q_ctx, imgs, obs, "context", work / home / f"{v}-verify",
                matching="mnn", views=6, context_weight=cal.weight, holdout_radius=0.3,
            )  # fmt: skip
            res["simview + context, verified"] = twin_scores(
                ids, pool_ids, cats, twins, cfg.trials, cfg.queries.per_trial, cfg.queries.seed
            )
            res["verification"] = {
                k: info.get(k) for k in ("threshold", "probes", "pool_share_verified", "prepare_s")
            } | {"seconds": round(time.perf_counter() - t0, 1)}
        if pretrained:
            pmem, _ = _memory(work / home / f"{v}-pretrained-mem", obs, "effnet-lite0", False)
            qp = np.load(hw / "qfeat" / "effnet-lite0.npy")
            ids = rank_pool(pmem, qp, len(pmem.segment_ids)).ids  # no context features
            res["pretrained"] = twin_scores(
                ids, pool_ids, cats, twins, cfg.trials, cfg.queries.per_trial, cfg.queries.seed
            )
        views = read_observations(obs, columns=("instance_id",)).array("instance_id", np.int64)
        res["views_per_twin"] = {
            str(i): int((views == i).sum()) for i in sorted(twins) if i in set(pool_ids.tolist())
        }
        out[v] = res
        log.info("%s %s: %s", home, v, json.dumps({k: res[k] for k in ("rows", "context_weight")}))
    return out


def markdown(allres: dict) -> str:
    """One table: per home and variant, rows, mAP and twins' same-class share."""
    lines = [
        "| home | exploration | points / frames / rows | SimView mAP (twins' same-class) "
        "| + context | + context, verified | pretrained mAP |",
        "|---|---|---|---|---|---|---|",
    ]
    for home, res in allres.items():
        for v, r in res.items():
            s, c, w = r["simview"], r["simview + context"], r["context_weight"]
            p, vf = r.get("pretrained"), r.get("simview + context, verified")
            verified = (
                "" if vf is None else f"{vf['all.map']:.3f} ({vf['twins.same_category']:.3f})"
            )
            lines.append(
                f"| {home} | {v} | {r['points']} / {r['frames']} / {r['rows']} "
                f"| {s['all.map']:.3f} ({s['twins.same_category']:.3f}) "
                f"| {c['all.map']:.3f} ({c['twins.same_category']:.3f}, w = {w:g}) "
                f"| {verified} | {'' if p is None else format(p['all.map'], '.3f')} |"
            )
    return "\n".join(lines)


def main() -> None:
    """Run the variants on each home; print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", type=Path, required=True, help="a finished demo output")
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--homes", nargs="+", default=["home-0", "home-1", "home-2"])
    ap.add_argument("--variants", nargs="+", default=["base", "p45", "fillp45"])
    ap.add_argument("--pretrained", action="store_true", help="also the pretrained encoder")
    ap.add_argument(
        "--verify", action="store_true", help="also selective verification on context crops"
    )
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for v in args.variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown variant {v!r}; one of {', '.join(VARIANTS)}")
    for home in args.homes:
        if not (args.base / "work" / home / "qfeat").is_dir():
            raise SystemExit(f"{args.base}: no finished demo output for {home} (work/{home}/qfeat)")
    path = args.work / "results.json"
    allres = json.loads(path.read_text()) if path.is_file() else {}
    for home in args.homes:
        allres[home] = {
            **allres.get(home, {}),
            **run_home(args.base, args.work, home, args.variants, args.pretrained, args.verify),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(allres, indent=1) + "\n")
    print(markdown(allres))


if __name__ == "__main__":
    main()
