"""Benchmark SimView fine-tuning (issue 5): naive vs cached, and the mAP lift over pretrained.

Runs, on one observation directory, with ``effnet-lite0`` and preset ``b`` (SimView):

- ``pretrained``: no fine-tuning (the reference mAP);
- ``naive``: every step runs the whole encoder on two fresh augmentations (``--no-cached``);
- ``cached``: the frozen part's outputs for a bank of A views per crop are precomputed once;
- ``cross-view``: cached, with x' a different observation of the same instance.

For each it reports seconds per epoch (mean of ``metrics.jsonl``), the bank build time, the
total wall time, and a simple top-1 query mAP: each query crop retrieves the instance with the
largest max-cosine over that instance's memory features; AP of an instance = fraction of its
queries answered correctly; mAP = mean over instances. Queries come from ``--queries`` (a
``simview queries`` directory, its ``crop`` column: goal images cropped like observations) or,
by default, from a held-out, seeded 25 % of each instance's observations (at most
``--queries-per-instance``); the memory and the fine-tuning use the rest (at most
``--max-per-instance`` per instance, seeded).

Data (first that applies): ``--obs DIR``; ``WORK/home0/obs`` if present; else the default home
(``generate_home(0)``) is explored there with spacing 0.6 m, 8 headings, 320x240 frames
(``ExploreConfig``'s own defaults take ~50 min on two cores).

Each mode's result is merged into ``WORK/results.json`` so the modes can run as separate
invocations (``--modes naive``), each within a few minutes on two cores::

    nice python bench/finetune.py --max-per-instance 15 --queries-per-instance 5 --modes pretrained
    nice python bench/finetune.py --max-per-instance 15 --queries-per-instance 5 --modes cached
    nice python bench/finetune.py --max-per-instance 15 --queries-per-instance 5 --modes naive
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MODES = ("pretrained", "naive", "cached", "cross-view")


def speed(
    train_dir: Path,
    encoder_spec: str,
    batch: int,
    rounds: int,
    seed: int,
    freeze: str | None = None,
) -> dict:
    """Interleaved per-step timing of the naive and the cached step on real crops.

    Both steps run on the same model, in alternation, so load from other processes on a shared
    machine hits both alike. Returns median seconds per step and per bank view.
    """
    import torch

    from simview.models import build_encoder
    from simview.train.augment import AugmentConfig, BatchAugment
    from simview.train.cache import build_bank
    from simview.train.data import load_crops, read_observations
    from simview.train.losses import SimViewTask
    from simview.train.model import SimViewModel

    torch.manual_seed(seed)
    enc = build_encoder(encoder_spec)
    crops = load_crops(read_observations(train_dir)[: 2 * batch], enc.preprocess.crop)
    freeze = freeze or enc.default_freeze
    fr, tr = enc.split(freeze)
    m = SimViewModel(fr, tr, feature_dim=enc.dim, arch=enc.arch, num_classes=crops.num_classes)
    m = m.to(memory_format=torch.channels_last)  # as finetune() does
    cl = torch.channels_last
    aug = BatchAugment(AugmentConfig(), enc.preprocess.mean, enc.preprocess.std)
    g = torch.Generator().manual_seed(seed)
    t0 = time.perf_counter()
    bank = build_bank(
        crops.images, m.frozen, aug, size=2, g=g, device=torch.device("cpu"), channels_last=True
    )
    bank_view = (time.perf_counter() - t0) / (2 * len(crops))
    opt = torch.optim.SGD(m.trainable_parameters(), lr=0.01, momentum=0.9)
    task = SimViewTask(m)
    idx = torch.arange(batch)
    y = crops.labels[idx]

    def step(cached: bool) -> float:
        t = time.perf_counter()
        if cached:
            v1, v2 = bank.draw(idx, idx, g, torch.float32)
        else:
            v1, v2 = aug(crops.images[idx], g), aug(crops.images[idx], g)
        v1, v2 = v1.contiguous(memory_format=cl), v2.contiguous(memory_format=cl)
        terms = task(v1, v2, y, from_frozen=cached)
        opt.zero_grad()
        terms["loss"].backward()
        opt.step()
        return time.perf_counter() - t

    step(False), step(True)
    naive, cached = [], []
    for _ in range(rounds):
        naive.append(step(False))
        cached.append(step(True))
    n_s, c_s = float(np.median(naive)), float(np.median(cached))
    return {
        "naive_s_per_step": round(n_s, 3),
        "cached_s_per_step": round(c_s, 3),
        "speedup": round(n_s / c_s, 2),
        "bank_s_per_view": round(bank_view, 4),
        "batch": batch,
        "rounds": rounds,
        "threads": torch.get_num_threads(),
        "freeze_until": freeze,
    }


def default_obs(work: Path, seed: int) -> Path:
    """The default home's observation directory, explored on first use."""
    obs = work / f"home{seed}" / "obs"
    if (obs / "observations.parquet").exists():
        return obs
    from simview.observe.explore import ExploreConfig, explore
    from simview.scene.generate import generate_home

    t0 = time.perf_counter()
    scene = generate_home(seed)
    # Lighter than ExploreConfig's defaults (0.3 m, 12 headings, 640x480: ~50 min on two cores).
    cfg = ExploreConfig(spacing=0.6, headings=8, width=320, height=240, workers=2)
    explore(scene, obs, cfg, overwrite=True, progress=True)
    print(f"explored home {seed} in {time.perf_counter() - t0:.0f} s -> {obs}", file=sys.stderr)
    return obs


def split_holdout(
    obs: Path, out: Path, frac: float, seed: int, max_mem: int | None, max_q: int | None
) -> tuple[Path, list[str], list[int]]:
    """Hold out a seeded ``frac`` of each instance's observations as queries.

    Writes ``out/observations.parquet`` (memory = fine-tuning set, at most ``max_mem`` rows per
    instance) and returns it with the queries (absolute crop paths, at most ``max_q`` per
    instance) and their instance ids. Instances with one observation stay in the memory only.
    """
    table = pq.read_table(obs / "observations.parquet")
    inst = table.column("instance_id").to_numpy()
    rng = np.random.default_rng(seed)
    held = np.zeros(len(inst), bool)
    keep = np.zeros(len(inst), bool)
    for iid in np.unique(inst):
        idx = rng.permutation(np.flatnonzero(inst == iid))
        k = max(1, round(frac * len(idx))) if len(idx) > 1 else 0
        held[idx[:k][:max_q]] = True
        keep[idx[k:][:max_mem]] = True
    crops = [str((obs / c).resolve()) for c in table.column("crop").to_pylist()]
    out.mkdir(parents=True, exist_ok=True)
    train = table.filter(pa.array(keep))
    rel = [os.path.relpath(crops[i], out) for i in np.flatnonzero(keep)]
    train = train.set_column(train.schema.get_field_index("crop"), "crop", pa.array(rel))
    pq.write_table(train, out / "observations.parquet")
    q = np.flatnonzero(held)
    return out, [crops[i] for i in q], [int(inst[i]) for i in q]


def read_queries(qdir: Path) -> tuple[list[str], list[int]]:
    """Query crops (cut like observations) and instance ids of a ``simview queries`` dir."""
    t = pq.read_table(qdir / "queries.parquet", columns=["instance_id", "crop"]).to_pydict()
    return [str((qdir / p).resolve()) for p in t["crop"]], [int(i) for i in t["instance_id"]]


def top1_map(mem: np.ndarray, mem_ids: np.ndarray, q: np.ndarray, q_ids: np.ndarray) -> float:
    """Simple top-1 mAP: max-cosine per instance, argmax, mean correctness per instance."""
    ids = np.unique(mem_ids)
    sims = q @ mem.T
    score = np.stack([sims[:, mem_ids == i].max(1) for i in ids], 1)
    pred = ids[score.argmax(1)]
    ok = pred == q_ids
    return float(np.mean([ok[q_ids == i].mean() for i in np.unique(q_ids)]))


def evaluate(encoder, train_dir: Path, queries: list[str], q_ids: list[int]) -> float:
    from simview.models import embed_images

    t = pq.read_table(train_dir / "observations.parquet", columns=["instance_id", "crop"])
    paths = [str((train_dir / c).resolve()) for c in t.column("crop").to_pylist()]
    mem = embed_images(encoder, paths, batch_size=64)
    q = embed_images(encoder, queries, batch_size=64)
    return top1_map(mem, t.column("instance_id").to_numpy(), q, np.asarray(q_ids))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--obs", type=Path, default=None, help="observation directory")
    ap.add_argument("--queries", type=Path, default=None, help="query directory (simview queries)")
    ap.add_argument(
        "--work", type=Path, default=Path(tempfile.gettempdir()) / "simview-bench" / "finetune"
    )
    ap.add_argument("--encoder", default="effnet-lite0")
    ap.add_argument("--preset", default="b")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=0.07)
    ap.add_argument("--bank-size", type=int, default=8)
    ap.add_argument("--max-per-instance", type=int, default=None)
    ap.add_argument("--holdout", type=float, default=0.25)
    ap.add_argument("--queries-per-instance", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--modes", default=",".join(MODES), help=f"{', '.join(MODES)}, speed")
    ap.add_argument("--freeze-until", default=None, help="freeze point (default: the encoder's)")
    ap.add_argument("--rounds", type=int, default=5, help="timed steps per kind in speed mode")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    import torch

    from simview.models import build_encoder
    from simview.perf import tune_malloc
    from simview.train import FinetuneConfig, finetune

    tune_malloc()  # as the simview command does

    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    obs = args.obs or default_obs(work, 0)
    if args.queries is not None:
        train_dir, (queries, q_ids) = obs, read_queries(args.queries)
    else:
        train_dir, queries, q_ids = split_holdout(
            obs,
            work / "split",
            args.holdout,
            args.seed,
            args.max_per_instance,
            args.queries_per_instance,
        )
    n_train = pq.read_metadata(train_dir / "observations.parquet").num_rows
    res_path = work / "results.json"
    results = json.loads(res_path.read_text()) if res_path.exists() else {}
    common = {
        "obs": str(obs),
        "queries": len(queries),
        "memory_crops": n_train,
        "encoder": args.encoder,
        "threads": torch.get_num_threads(),
    }
    for mode in args.modes.split(","):
        if mode not in MODES + ("speed",):
            ap.error(f"unknown mode {mode}")
        t0 = time.perf_counter()
        if mode == "speed":
            results[mode] = speed(
                train_dir, args.encoder, args.batch_size, args.rounds, args.seed, args.freeze_until
            )
        elif mode == "pretrained":
            m = evaluate(build_encoder(args.encoder), train_dir, queries, q_ids)
            results[mode] = {
                **common,
                "map": round(m, 4),
                "eval_seconds": round(time.perf_counter() - t0, 1),
            }
        else:
            cfg = FinetuneConfig(
                encoder=args.encoder,
                preset=args.preset,
                freeze_until=args.freeze_until,
                epochs=args.epochs,
                batch_size=args.batch_size,
                lr=args.lr,
                bank_size=args.bank_size,
                max_per_instance=args.max_per_instance,
                seed=args.seed,
                cached=mode != "naive",
                pairs="cross-view" if mode == "cross-view" else "same-crop",
                progress=True,
            )
            run = work / "runs" / mode
            shutil.rmtree(run, ignore_errors=True)
            ck = finetune(train_dir, cfg, run)
            wall = time.perf_counter() - t0
            s = json.loads((run / "summary.json").read_text())
            t1 = time.perf_counter()
            m = evaluate(build_encoder(f"simview:{ck}"), train_dir, queries, q_ids)
            lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
            results[mode] = {
                **common,
                "map": round(m, 4),
                "epochs": args.epochs,
                "train_crops": s["crops"],
                "instances": s["instances"],
                "freeze_until": s["freeze_until"],
                "s_per_epoch": round(float(np.mean(s["epoch_seconds"])), 2),
                "bank_seconds": s["bank_seconds"],
                "finetune_wall_s": round(wall, 1),
                "eval_seconds": round(time.perf_counter() - t1, 1),
                "final_terms": {
                    k: lines[-1][k] for k in ("loss", "simsiam", "ce", "acc") if k in lines[-1]
                },
                "config": s["config"],
            }
        res_path.write_text(json.dumps(results, indent=2) + "\n")
        print(json.dumps({mode: {k: v for k, v in results[mode].items() if k != "config"}}))
    print(
        "\n| mode | mAP | s/epoch | bank s | fine-tune wall s | crops |\n|---|---|---|---|---|---|"
    )
    for mode in MODES:
        r = results.get(mode)
        if r and "map" in r:
            cells = [r.get(k, "-") for k in ("s_per_epoch", "bank_seconds", "finetune_wall_s")]
            crops = r.get("train_crops", r["memory_crops"])
            print(f"| {mode} | {r['map']:.3f} | " + " | ".join(map(str, cells)) + f" | {crops} |")
    if "speed" in results:
        print(f"\ninterleaved steps: {results['speed']}")
    if "naive" in results and "cached" in results:
        sp = results["naive"]["s_per_epoch"] / max(1e-9, results["cached"]["s_per_epoch"])
        print(
            f"\ncached speed-up per epoch: {sp:.2f}x; mAP naive - cached: "
            f"{results['naive']['map'] - results['cached']['map']:+.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
