"""Benchmark `simview pipeline`: time-to-searchable and time-to-SimView beside sequential stages.

    python bench/pipeline.py [--scene DIR] [--queries QDIR] [--work DIR] [--max-points N]

One process runs, on one home at the paper's exploration settings (0.30 m grid, 12 headings,
640x480, 2 render workers):

- **sequential**: ``explore`` → ``register`` (``Memory.build``, effnet-lite0) → ``finetune`` →
  ``register`` again with ``simview:…/simview.pt``, each stage timed;
- **pipeline**: :func:`simview.pipeline.run_pipeline` (streamed explore + register with
  near-duplicate pruning and the trunk store, fine-tune, tail-only re-registration);

with the same fine-tuning settings in both (default: the demo's cached-bank preset b, 10 epochs,
24 crops per instance, a bank of 4 views, seed 0; the paper's 100 epochs on every crop do not fit
minutes on two cores). Then it scores every memory on a query pool (every query of
``--queries``, top-1 mAP of SimView §IV-C: the mean over instances of the share of its queries
answered by itself), and the sequential memories restricted to the crops the pipeline kept
(pruning's effect alone). Prints one table; writes ``WORK/results.json``.

Defaults: the scene is the default home (``simview scene generate --seed 0``, Sweet Home 3D
home 0), generated into WORK if ``--scene`` is not given; the query pool is rendered into WORK
(10 per goal instance) if ``--queries`` is not given (not timed). ``--max-points N`` visits a
seeded subset of the grid (a shorter run on a loaded machine); leave it out for the figure: a
random subset has few grid neighbours, so it also understates what pruning drops.
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from simview.eval.metrics import mean_average_precision
from simview.eval.pool import read_pool
from simview.eval.scoring import rank_pool
from simview.memory.encoding import build_encoder, embed
from simview.memory.store import Memory
from simview.observe.explore import ExploreConfig, explore
from simview.observe.prune import PruneConfig
from simview.pipeline import PipelineConfig, run_pipeline
from simview.scene.hm3d_io import load_scene
from simview.train.config import FinetuneConfig
from simview.train.fit import finetune


def _scene_dir(args: argparse.Namespace, work: Path) -> Path:
    if args.scene:
        return Path(args.scene)
    d = work / "home-0"
    if not d.exists():
        cmd = [sys.executable, "-m", "simview", "scene", "generate", "--seed", "0", "--out", d]
        subprocess.run([str(c) for c in cmd], check=True)
    return d


def _queries(args: argparse.Namespace, work: Path, scene_dir: Path) -> Path:
    if args.queries:
        return Path(args.queries)
    d = work / "queries"
    if not (d / "queries.parquet").is_file():
        from simview.observe.queries import QueryConfig, make_queries

        make_queries(load_scene(scene_dir), d, QueryConfig(per_instance=10), overwrite=True)
    return d


def _map(mem: Memory, pool, qfeat: dict[str, np.ndarray]) -> float:  # noqa: ANN001
    spec = mem.header.encoder_spec
    if spec not in qfeat:
        qfeat[spec] = embed(build_encoder(spec), list(pool.crop))
    ranked = rank_pool(mem, qfeat[spec], 1).ids
    return mean_average_precision(pool.instance_id, ranked)


def _subset(mem: Memory, obs_ids: np.ndarray) -> Memory:
    rows = np.isin(mem.obs_id, obs_ids)
    return Memory(
        mem.header,
        np.asarray(mem.vectors)[rows],
        mem.obs_id[rows],
        mem.instance_id[rows],
        mem.crop[rows],
        mem.source[rows],
        mem.source_obs_id[rows],
        mem.instances,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--scene", default=None, help="scene directory (default: generate home 0)")
    p.add_argument("--queries", default=None, help="query directory (default: render one)")
    p.add_argument("--work", default=None, help="work directory (default: a temporary one)")
    p.add_argument("--max-points", type=int, default=None, help="seeded subset of the grid")
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--max-per-instance", type=int, default=24)
    p.add_argument("--bank-size", type=int, default=4)
    p.add_argument("--skip-sequential", action="store_true", help="time the pipeline only")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from simview.perf import tune_malloc

    tune_malloc()  # as the `simview` command does
    work = Path(args.work or tempfile.mkdtemp(prefix="bench-pipeline-"))
    work.mkdir(parents=True, exist_ok=True)
    scene_dir = _scene_dir(args, work)
    qdir = _queries(args, work, scene_dir)
    ecfg = ExploreConfig(spacing=0.30, headings=12, width=640, height=480, workers=2)
    ecfg = ExploreConfig(**{**ecfg.__dict__, "max_points": args.max_points})
    fcfg = FinetuneConfig(
        epochs=args.epochs, max_per_instance=args.max_per_instance, bank_size=args.bank_size
    )
    res: dict = {"scene": str(scene_dir), "max_points": args.max_points, "finetune": fcfg.to_dict()}

    seq: dict[str, float] = {}
    if not args.skip_sequential:
        d = work / "sequential"
        shutil.rmtree(d, ignore_errors=True)
        scene = load_scene(scene_dir)
        t0 = time.perf_counter()
        explore(scene, d / "explore", ecfg, scene_dir=scene_dir)
        seq["explore"] = time.perf_counter() - t0
        t = time.perf_counter()
        Memory.build(
            d / "explore", build_encoder("effnet-lite0"), encoder_spec="effnet-lite0"
        ).save(d / "memory")
        seq["register"] = time.perf_counter() - t
        seq["to_memory"] = time.perf_counter() - t0
        t = time.perf_counter()
        ckpt = finetune(d / "explore", fcfg, d / "finetune")
        seq["finetune"] = time.perf_counter() - t
        t = time.perf_counter()
        spec = f"simview:{ckpt}"
        Memory.build(d / "explore", build_encoder(spec), encoder_spec=spec).save(
            d / "simview-memory"
        )
        seq["reregister"] = time.perf_counter() - t
        seq["to_simview_memory"] = time.perf_counter() - t0
        res["sequential"] = seq

    d = work / "pipeline"
    shutil.rmtree(d, ignore_errors=True)
    scene = load_scene(scene_dir)
    t0 = time.perf_counter()
    out = run_pipeline(
        scene,
        d,
        PipelineConfig(explore=ecfg, finetune=fcfg, prune=PruneConfig()),
        scene_dir=scene_dir,
    )
    wall = time.perf_counter() - t0
    pt = out.timings
    res["pipeline"] = {**pt, "wall": wall}

    pool = read_pool(qdir)
    qfeat: dict[str, np.ndarray] = {}
    maps: dict[str, float] = {}
    pm, psm = Memory.load(out.memory), Memory.load(out.simview_memory)
    maps["pipeline pretrained"] = _map(pm, pool, qfeat)
    maps["pipeline SimView"] = _map(psm, pool, qfeat)
    if seq:
        sm = Memory.load(work / "sequential" / "memory")
        ssm = Memory.load(work / "sequential" / "simview-memory")
        maps["sequential pretrained"] = _map(sm, pool, qfeat)
        maps["sequential SimView"] = _map(ssm, pool, qfeat)
        maps["sequential pretrained, pruned rows"] = _map(_subset(sm, pm.obs_id), pool, qfeat)
        maps["sequential SimView, pruned rows"] = _map(_subset(ssm, pm.obs_id), pool, qfeat)
    res["map"] = maps
    res["queries"] = {"dir": str(qdir), "count": int(len(pool.query_id))}
    (work / "results.json").write_text(json.dumps(res, indent=2) + "\n")

    st = pt["stages"]
    e = st["explore_register"]
    print(f"home {scene_dir}, max_points {args.max_points}, work {work}")
    print(
        f"crops {e['crops']}, embedded {e['embedded']}, pruned {e['pruned']} "
        f"({100 * e['pruned'] / max(e['crops'], 1):.1f} %), "
        f"trunk {e['trunk_bytes'] / 2**20:.0f} MiB"
    )
    print(f"{'stage':<34}{'sequential s':>14}{'pipeline s':>12}")
    rows = [
        ("rendered (pipeline: last frame)", None, e.get("seconds_rendered", float("nan"))),
        ("explore", seq.get("explore"), e["seconds_explore"]),
        ("register (pipeline: after explore)", seq.get("register"), e["seconds_drain"]),
        ("time-to-searchable (pretrained)", seq.get("to_memory"), pt["to_memory"]),
        ("fine-tune", seq.get("finetune"), st["finetune"]["seconds"]),
        ("re-register", seq.get("reregister"), st["reregister"]["seconds"]),
        ("time-to-SimView", seq.get("to_simview_memory"), pt["to_simview_memory"]),
        ("pipeline wall", None, wall),
    ]
    for name, a, b in rows:
        fa = f"{a:14.1f}" if a is not None else f"{'-':>14}"
        print(f"{name:<34}{fa}{b:12.1f}")
    print(f"mAP over {len(pool.query_id)} queries:")
    for k, v in maps.items():
        print(f"  {k:<40}{v:.4f}")


if __name__ == "__main__":
    main()
