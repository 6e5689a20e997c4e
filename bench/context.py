"""Measure context features on the demo homes' identical sets (docs/context.md, Table II).

Starts from a copy of a finished ``simview demo`` output (``--base``: its homes, explorations,
query pools, memories, query features and fine-tuned checkpoints) and, per home:

1. explores the home again with the demo's exploration settings plus context crops
   (``ExploreConfig(context=FACTOR)``); the object crops, boxes and obs_ids are checked to be
   those of the demo's exploration, so the demo's memories keep their object features;
2. embeds the context crops of every memory row and of every pool query (the query's context
   crop is cut from its whole goal image around its known box), with the pretrained encoder and
   with the demo's SimView checkpoint;
3. fine-tunes SimView again on what the demo's checkpoint was trained on (the exploration, or
   its train half in the ARI layout) with context crops as extra training crops
   (``FinetuneConfig(context=True)``, otherwise the demo's settings, at the demo's training
   cost: half the observations per instance, each with its context crop, so as many crops and
   steps as the demo's run) and embeds objects and contexts with it;
4. calibrates the context weight on each memory (:func:`simview.memory.context.calibrate`, no
   query labels) and scores the demo's trials (K queries per instance, seeds 0..T-1): mAP,
   top-1, same-category error share (Table II) and twin share (top-1 is another member of the
   goal's identical set), on queries whose goal is in an identical set (``twins``) and on the
   others (``others``).

With ``--surroundings`` it also embeds every context crop (memory rows and pool queries) with
the object's square blacked out (:func:`simview.observe.context.surroundings`) and scores those
as the context features (rows "+ surroundings", calibrated the same way).

With ``--verify context`` (and/or ``surroundings``) it also answers every pool query with
selective verification that matches context crops (or surroundings) instead of object crops
(:func:`simview.memory.verification.prepare_verification` with ``images=``, calibrated on the
memory's own held-out views, 256 px, LightGlue or with ``--verify-matching mnn`` mutual nearest
descriptors), for the memories ``--verify-memories`` names: the pretrained encoder's, the demo's
SimView and, when run, the context fine-tune (rows "verify on context").

Every step's arrays are cached under ``--work``; results go to ``--work/results.json``.
Run it under the heavy lock::

    flock /work/wt/notes/heavy.lock nice -n 5 python bench/context.py \\
        --base /work/scratch/context/demo --work /work/scratch/context/bench
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from simview.eval.config import demo_config
from simview.eval.metrics import sample_queries, score_rankings
from simview.eval.pool import pool_context_crops
from simview.eval.twins import identical_sets
from simview.eval.twins import twin_scores as score_ids  # bench/query_context.py imports it
from simview.images import open_rgb
from simview.memory import encoding
from simview.memory.context import calibrate, rank_with_context
from simview.memory.store import Memory
from simview.observe.context import context_crop, surroundings
from simview.observe.explore import ExploreConfig, explore
from simview.observe.table import read_observations, read_queries, write_table
from simview.scene.hm3d_io import load_scene

log = logging.getLogger("bench.context")


def _cached(path: Path, make):  # type: ignore[no-untyped-def]
    if path.is_file():
        return np.load(path)
    t0 = time.perf_counter()
    arr = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, arr)
    log.info("%s: %.1f s", path.name, time.perf_counter() - t0)
    return arr


def demo_explore_config(
    demo_obs: Path, factor: float, max_points: int | None = None
) -> ExploreConfig:
    """The demo's exploration settings with context crops of ``factor``.

    The grid, headings, frame size, camera pitches and fill points are the demo's own (its
    exploration's ``summary.json``: a demo run with ``--pitch 0 --no-fill`` is explored so again).
    """
    s = demo_config().explore
    summary = demo_obs / "summary.json"
    try:
        done = json.loads(summary.read_text())["config"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SystemExit(f"{summary}: not the summary of a finished exploration ({e})") from None
    return ExploreConfig(
        spacing=float(done.get("spacing", s.spacing)),
        headings=int(done.get("headings", s.headings)),
        width=int(done.get("width", s.size[0])), height=int(done.get("height", s.size[1])),
        context=factor, pitches=tuple(float(p) for p in done.get("pitches", (0.0,))),
        fill=bool(done.get("fill", False)), max_points=max_points,
    )  # fmt: skip


def explore_with_context(scene_dir: Path, demo_obs: Path, out: Path, factor: float) -> Path:
    """The demo's exploration again (:func:`demo_explore_config`), checked against its rows."""
    cfg = demo_explore_config(demo_obs, factor)
    if not (out / "observations.parquet").is_file():
        explore(load_scene(scene_dir), out, cfg, scene_dir=scene_dir, overwrite=True)
    a = read_observations(demo_obs).table
    b = read_observations(out).table
    for col in ("obs_id", "instance_id", "frame_id", "x0", "y0", "x1", "y1", "crop"):
        if a.column(col).to_pylist() != b.column(col).to_pylist():
            raise SystemExit(f"{out}: column {col} differs from the demo's exploration")
    rng = np.random.default_rng(0)
    for rel in rng.choice(a.column("crop").to_pylist(), 40, replace=False):
        ia, ib = open_rgb(demo_obs / rel), open_rgb(out / rel)
        if ia.shape != ib.shape or np.abs(ia.astype(int) - ib).max() > 1:
            raise SystemExit(f"{out}: crop {rel} differs from the demo's")
    return out


def context_paths(mem: Memory, ctx_obs: Path) -> list[str]:
    """The context crop of every memory row (memories of one source)."""
    t = read_observations(ctx_obs, columns=("obs_id", "context"))
    by_obs = dict(zip(t.values("obs_id"), (str(p) for p in t.files("context")), strict=True))
    return [by_obs[int(o)] for o in mem.source_obs_id]


def embed_chunked(enc, n: int, image, chunk: int = 512) -> np.ndarray:  # noqa: ANN001
    """Embed ``image(i)`` for i < n, ``chunk`` images decoded at a time."""
    parts = [
        encoding.embed(enc, [image(i) for i in range(a, min(a + chunk, n))])
        for a in range(0, n, chunk)
    ]
    return np.concatenate(parts) if parts else np.zeros((0, int(enc.dim)), np.float32)


def memory_surroundings(enc, mem: Memory, ctx_obs: Path, factor: float) -> np.ndarray:  # noqa: ANN001
    """Features of every memory row's context crop with the object's square blacked out."""
    t = read_observations(ctx_obs, columns=("obs_id", "context", "x0", "y0", "x1", "y1"))
    box = np.stack([t.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
    by_obs = {int(o): k for k, o in enumerate(t.values("obs_id"))}
    files = t.files("context")
    rows = [by_obs[int(o)] for o in mem.source_obs_id]

    def image(i: int) -> np.ndarray:
        r = rows[i]
        return surroundings(open_rgb(files[r]), tuple(box[r].tolist()), factor)

    return embed_chunked(enc, len(rows), image)


def pool_surroundings(query_dir: Path, ctx: list[np.ndarray], factor: float) -> list[np.ndarray]:
    """The pool's context crops (pool order) with each object's square blacked out."""
    t = read_queries(query_dir, columns=("x0", "y0", "x1", "y1"))
    box = np.stack([t.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
    return [surroundings(c, tuple(b.tolist()), factor) for c, b in zip(ctx, box, strict=True)]


def pool_contexts(query_dir: Path, factor: float) -> tuple[list[np.ndarray], np.ndarray]:
    """Context crops of every pool query (from its goal image and box) and its instance ids."""
    t = read_queries(query_dir, columns=("instance_id",))
    return pool_context_crops(query_dir, factor), t.array("instance_id", np.int64)


def with_context(mem: Memory, ctx: np.ndarray, factor: float) -> Memory:
    """The memory with context features attached."""
    h = dataclasses.replace(mem.header, context_factor=factor)
    return Memory(
        h,
        np.asarray(mem.vectors),
        mem.obs_id,
        mem.instance_id,
        mem.crop,
        mem.source,
        mem.source_obs_id,
        mem.instances,
        context=ctx.astype(mem.header.dtype),
    )


def train_half_with_context(split_dir: Path, ctx_obs: Path, out: Path) -> Path:
    """The demo's train half (same obs_ids) of the context exploration."""
    if (out / "observations.parquet").is_file():
        return out
    keep = set(read_observations(split_dir, columns=("obs_id",)).values("obs_id"))
    t = read_observations(ctx_obs).table
    mask = np.isin(np.asarray(t.column("obs_id").to_numpy()), list(keep))
    out.mkdir(parents=True, exist_ok=True)
    for rel in [
        *t.filter(mask).column("crop").to_pylist(),
        *t.filter(mask).column("context").to_pylist(),
        "instances.json",
    ]:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        if not (out / rel).exists():
            os.link(ctx_obs / rel, out / rel)
    write_table(t.filter(mask), out / "observations.parquet")
    return out


def score(
    mem: Memory,
    q_obj: np.ndarray,
    q_ctx: np.ndarray,
    pool_ids: np.ndarray,
    weight: float,
    cats: dict[int, str],
    twins: dict[int, int],
    trials: int,
    per_trial: int,
    seed: int,
) -> dict[str, object]:
    """Mean over trials of mAP / top-1 / same-category / twin shares, twins and others."""
    r = rank_with_context(mem, q_obj, q_ctx, weight, ranked=len(mem.segment_ids))
    return score_ids(r.ids, pool_ids, cats, twins, trials, per_trial, seed) | {"weight": weight}


def verify_on_context(
    mem: Memory,
    q_obj: np.ndarray,
    q_ctx: np.ndarray,
    q_images: list[np.ndarray],
    ctx_obs: Path,
    kind: str,
    out: Path,
    candidates: str = "same-category",
    probes_per_instance: int = 6,
    view_mode: str = "cosine",
    matching: str = "lightglue",
    views: int = 3,
    view_pool: int = 0,
    conditions: Callable[[Any], dict[str, object]] | None = None,
    context_weight: float = 0.0,
    holdout_radius: float = 0.75,
    centre: bool = False,
    probes_with_context: bool = False,
    top_n: int = 3,
) -> tuple[np.ndarray, dict[str, object]]:
    """Selective verification matching context crops, calibrated on the memory's own views.

    Every pool query is answered (global ranking, verified when its calibrated confidence is
    low); returns the rankings ((Q, instances) ids) and the calibration and cost. The
    verification's answers are cached in ``out`` (``verify-<kind>.npz``). ``conditions``, when
    given, is called with the calibrated verifier (photo queries, :func:`verify_conditions`);
    its result is the info's ``conditions``. With ``context_weight`` w > 0 the pool's global
    rankings (what is verified, and the order of the rest) are the object + context ranking at
    that weight (:func:`simview.memory.context.rank_with_context`) instead of object cosine; the
    calibration's probes are still ranked by object cosine (an experiment: the confidence and
    combination are fitted on object-cosine scores). ``holdout_radius``: metres around a probe's
    camera whose rows are held out (:class:`~simview.memory.verification.PrepareConfig`).
    ``centre``: count the inliers joining the two context crops' centres (the objects) as
    evidence (:attr:`~simview.memory.verification.PrepareConfig.centre_inliers`).
    ``probes_with_context``: the calibration's probes are ranked by the object + context score
    at ``context_weight`` too (:attr:`~simview.memory.verification.PrepareConfig.context_weight`),
    as the pool is. ``top_n``: the global top candidates verified (those of the top-1's
    category among them, :attr:`~simview.memory.verification.PrepareConfig.top_n`).
    """
    from simview.memory.retrieve import retrieve
    from simview.memory.verification import (
        PrepareConfig,
        centre_fraction,
        prepare_verification,
        verification_images,
    )

    cfg = PrepareConfig(
        images=kind, matching=matching, size=256, candidates=candidates,
        probes_per_instance=probes_per_instance, max_probes=400, view_mode=view_mode,
        views=views, view_pool=view_pool, holdout_radius=holdout_radius, centre_inliers=centre,
        context_weight=context_weight if probes_with_context else 0.0, top_n=top_n,
    )  # fmt: skip
    crank = rank_with_context(mem, q_obj, q_ctx, context_weight, ranked=len(mem.segment_ids))
    full = crank.ids
    out.mkdir(parents=True, exist_ok=True)
    tag = f"{kind}-{candidates}-p{probes_per_instance}-{view_mode}"
    if matching != "lightglue":  # the first runs' files keep their names
        tag += f"-{matching}"
    if (views, view_pool) != (3, 0):
        tag += f"-v{views}-pool{view_pool}"
    if context_weight:
        tag += f"-w{context_weight:g}"
    if holdout_radius != 0.75:
        tag += f"-r{holdout_radius:g}"
    if centre and kind == "context":  # the runs before centre inliers keep their names
        tag += "-centre"
    if probes_with_context and context_weight:
        tag += "-probesctx"
    if top_n != 3:
        tag += f"-top{top_n}"
    cache = out / f"verify-{tag}.npz"
    info_path = out / f"verify-{tag}.json"
    have = cache.is_file() and info_path.is_file()
    if have:
        done = json.loads(info_path.read_text())
        if conditions is None or "conditions" in done:
            return np.load(cache)["ids"], done
    from simview.verify.keypoints import KeypointMatcher
    from simview.verify.selective import SelectiveVerifier

    images = verification_images(mem, kind, ctx_obs)
    matcher = KeypointMatcher(cfg.keypoint_config(), cache_dir=out / "keypoints")
    t0 = time.perf_counter()
    prep = prepare_verification(
        mem, cfg, matcher, images=images, centre=centre_fraction(mem, cfg, ctx_obs)
    )
    prep_s = time.perf_counter() - t0
    probes = [dataclasses.asdict(p) for p in prep.probes]
    (out / f"probes-{tag}.json").write_text(json.dumps(probes) + "\n")
    # the views a query is matched with are the calibration's kind of image too
    ver = SelectiveVerifier(mem, prep.calibration, prep.views, matcher, images)
    if have:  # only the photo conditions are missing
        done["conditions"] = conditions(ver) if conditions is not None else {}
        info_path.write_text(json.dumps(done, indent=1) + "\n")
        return np.load(cache)["ids"], done
    rk = retrieve(mem, q_obj.astype(np.float32), top_k=1, n_instances=max(cfg.top_n, 5))
    if context_weight:
        rk = [_context_ranking(mem, crank, j, max(cfg.top_n, 5)) for j in range(len(rk))]
    ids = full.copy()
    secs: list[float] = []
    parts: dict[str, list[float]] = {
        "extract_s": [],
        "extracted": [],
        "match_s": [],
        "ransac_s": [],
    }
    changed = 0
    for j, (img, q) in enumerate(zip(q_images, q_obj.astype(np.float32), strict=True)):
        before = dataclasses.replace(matcher.stats)
        a = ver.answer(img, q, rk[j])
        if not a.verified:
            continue
        secs.append(a.seconds)
        for k, v in parts.items():
            v.append(float(getattr(matcher.stats, k) - getattr(before, k)))
        head = [int(r.instance_id) for r in a.ranking.instances[: cfg.top_n]]
        rest = [int(i) for i in full[j] if int(i) not in head]
        ids[j] = np.asarray(head + rest, np.int64)
        changed += head[0] != int(full[j, 0])
    cal = prep.calibration
    info: dict[str, object] = {
        "images": kind,
        "candidates": candidates,
        "probes_per_instance": probes_per_instance,
        "view_mode": view_mode,
        "threshold": cal.threshold,
        "probes": cal.probes,
        "probe_top1_global": round(cal.accuracy_global, 4),
        "probe_top1_selective": round(cal.accuracy_selective, 4),
        "probe_share_verified": round(cal.share_verified, 4),
        "combine": list(cal.combine.weights),
        "prepare_s": round(prep_s, 1),
        "pool_share_verified": round(len(secs) / max(1, len(q_images)), 4),
        "pool_top1_changed": changed,
        "verified_query_ms_median": round(1000 * float(np.median(secs)), 1) if secs else None,
        "verified_query_ms_p90": round(1000 * float(np.percentile(secs, 90)), 1) if secs else None,
        "matching": matching,
        "top_n": top_n,
        "views": views,
        "view_pool": view_pool,
        "holdout_radius": holdout_radius,
        "centre": cal.centre,
        # per verified query, medians: images described (the query and any view not cached
        # yet) and the seconds of description, matching and the geometric check
        "verified_query_breakdown": {
            k: round(float(np.median(v)) * (1 if k == "extracted" else 1000), 1)
            for k, v in parts.items()
        }
        if secs
        else None,
    }
    if conditions is not None:
        info["conditions"] = conditions(ver)
    np.savez(cache, ids=ids)
    info_path.write_text(json.dumps(info, indent=1) + "\n")
    log.info("verification on %s: %s", kind, info)
    return ids, info


def _context_ranking(mem: Memory, crank: Any, j: int, n: int) -> Any:
    """Query ``j``'s first ``n`` instances of a context ranking as a retrieval ``Ranking``."""
    from simview.memory.retrieve import RankedInstance, Ranking

    inst = []
    top = (crank.ids[j, :n], crank.scores[j, :n], crank.best_row[j, :n])
    for iid, sc, row in zip(*top, strict=True):
        rec = mem.instances.get(int(iid))
        inst.append(
            RankedInstance(
                int(iid),
                str(rec.category) if rec else "",
                float(sc),
                int(mem.obs_id[row]),
                str(mem.crop[row]),
                None,
            )  # fmt: skip
        )
    return Ranking(tuple(inst), ())


class _Timed:
    """A selective verifier that records each answer (its ``verified`` and ``seconds``)."""

    def __init__(self, ver: Any) -> None:
        self.ver = ver
        self.cal = ver.cal
        self.answers: list[Any] = []

    def answer(self, *args: Any, **kw: Any) -> Any:
        a = self.ver.answer(*args, **kw)
        self.answers.append(a)
        return a


def verify_conditions(
    ver: Any,
    mem: Memory,
    hw: Path,
    pool_ids: np.ndarray,
    cats: dict[int, str],
    twins: dict[int, int],
    out: Path,
    per_instance: int,
    seed: int,
) -> dict[str, object]:
    """Photo queries answered without and with the calibrated verifier ``ver``.

    ``per_instance`` pool queries per goal instance (seeded as the trials), under the query
    conditions of :mod:`simview.eval.conditions`: the whole rendered goal image, and the phone
    camera's photo of it (:mod:`simview.observe.phone`, derived once into ``out``) cropped to
    the target's box and whole. Whole photos are answered by their best region
    (``crop="auto"``); a verified whole photo is matched with the context crop around that
    region. Returns per condition: mAP, top-1 and same-category share (all / twins / others),
    global and verified, the share verified and the verified queries' latency.
    """
    from simview.memory.query import answer_queries
    from simview.observe.phone import PhoneConfig, derive_phone_queries

    rows = np.sort(sample_queries(pool_ids, per_instance, seed))
    phone = out / "queries-phone"
    if not (phone / "queries.parquet").is_file():
        if phone.is_dir():  # a run killed while photographing
            shutil.rmtree(phone)
        derive_phone_queries(
            hw / "queries", phone, PhoneConfig(seed=seed), overwrite=True, rows=rows.tolist()
        )
    rendered = read_queries(hw / "queries", columns=("image",)).files("image")
    pt = read_queries(phone, columns=("instance_id", "crop", "image"))
    if not np.array_equal(pt.array("instance_id", np.int64), pool_ids[rows]):
        raise RuntimeError(f"{phone} is not the phone photos of these queries")
    todo = {
        "rendered-whole": ([str(rendered[int(r)]) for r in rows], "auto"),
        "phone-crop": ([str(p) for p in pt.files("crop")], "full"),
        "phone-whole": ([str(p) for p in pt.files("image")], "auto"),
    }
    enc = encoding.build_encoder(mem.header.encoder_spec)
    true = pool_ids[rows]
    in_set = np.asarray([int(i) in twins for i in true])
    res: dict[str, object] = {"queries": len(rows), "per_instance": per_instance}
    for name, (paths, crop) in todo.items():
        t0 = time.perf_counter()
        plain = answer_queries(mem, paths, encoder=enc, crop=crop)
        timed = _Timed(ver)
        got = answer_queries(mem, paths, encoder=enc, crop=crop, selective=timed)  # type: ignore[arg-type]
        row: dict[str, object] = {}
        for label, answers in (("global", plain), ("verified", got)):
            ranked = np.asarray(
                [[int(r.instance_id) for r in a.ranking.instances] for a in answers], np.int64
            )
            for part, sel in (("all", slice(None)), ("twins", in_set), ("others", ~in_set)):
                s = score_rankings(true[sel], ranked[sel], cats)
                row[f"{label}.{part}.map"] = round(s.map, 4)
                row[f"{label}.{part}.same_category"] = round(s.errors.same_category, 4)
        secs = [a.seconds for a in timed.answers if a.verified]
        row["share_verified"] = round(len(secs) / max(1, len(paths)), 4)
        row["top1_changed"] = sum(
            a.ranking.instances[0].instance_id != b.ranking.instances[0].instance_id
            for a, b in zip(plain, got, strict=True)
        )
        row["verified_query_ms_median"] = round(1000 * float(np.median(secs)), 1) if secs else None
        row["verified_query_ms_p90"] = (
            round(1000 * float(np.percentile(secs, 90)), 1) if secs else None
        )
        row["seconds"] = round(time.perf_counter() - t0, 1)
        log.info("%s: %s", name, row)
        res[name] = row
    return res


def run_home(
    base: Path,
    work: Path,
    home: str,
    factor: float,
    finetune: bool,
    surround: bool = False,
    verify: tuple[str, ...] = (),
    verify_memories: tuple[str, ...] = ("simview", "simview-context-ft"),
    verify_matching: str = "lightglue",
    verify_views: tuple[int, int] = (3, 0),
    verify_photos: int = 0,
    verify_with_context: bool = False,
    verify_holdout: float = 0.75,
    verify_centre: bool = False,
    verify_probes_with_context: bool = False,
    verify_top: int = 3,
) -> dict:
    from simview.train.config import FinetuneConfig
    from simview.train.fit import finetune as run_finetune

    cfg = demo_config()
    hw = base / "work" / home
    scene_dir = base / "homes" / home
    w = work / home
    ctx_obs = explore_with_context(scene_dir, hw / "explore", w / "explore-context", factor)
    scene = load_scene(scene_dir)
    twins = identical_sets(scene)
    cats = {i: ins.category for i, ins in scene.instances.items()}
    pool = read_queries(hw / "queries", columns=("instance_id",))
    pool_ids = pool.array("instance_id", np.int64)
    qctx_imgs: list[np.ndarray] | None = None

    def qctx_images() -> list[np.ndarray]:
        nonlocal qctx_imgs
        if qctx_imgs is None:
            qctx_imgs = pool_contexts(hw / "queries", factor)[0]
        return qctx_imgs

    models: dict[str, tuple[Memory, np.ndarray, np.ndarray]] = {}
    for mem_dir in sorted((hw / "memory").iterdir()):
        if not (mem_dir / "header.json").is_file():
            continue
        mem = Memory.load(mem_dir, mmap=False)
        if Path(mem.header.sources[0].path).parts[-2:] != (home, "explore"):
            continue  # a memory of another half (ARI)
        spec = mem.header.encoder_spec
        kind = "simview" if spec.startswith("simview:") else "pretrained"
        enc = encoding.build_encoder(spec)
        ctx = _cached(
            w / f"ctx-{mem_dir.name}.npy",
            lambda enc=enc, mem=mem: encoding.embed(enc, context_paths(mem, ctx_obs)),
        )
        qf = np.load(hw / "qfeat" / f"{mem_dir.name}.npy")
        qc = _cached(
            w / f"qctx-{mem_dir.name}.npy", lambda enc=enc: encoding.embed(enc, qctx_images())
        )
        models[kind] = (with_context(mem, ctx, factor), qf, qc)
        if surround:
            sc = _cached(
                w / f"sur-{mem_dir.name}.npy",
                lambda enc=enc, mem=mem: memory_surroundings(enc, mem, ctx_obs, factor),
            )
            qs = _cached(
                w / f"qsur-{mem_dir.name}.npy",
                lambda enc=enc: encoding.embed(
                    enc, pool_surroundings(hw / "queries", qctx_images(), factor)
                ),
            )
            models[f"{kind}-surroundings"] = (with_context(mem, sc, factor), qf, qs)
    if finetune:
        sim = [d for d in (hw / "finetune").iterdir() if (d / "simview.pt").is_file()][0]
        summary = json.loads((sim / "summary.json").read_text())
        fc = summary.get("config")
        base_cfg = FinetuneConfig.from_dict(fc) if fc else None
        trained_on = Path(summary["obs_dir"])
        if trained_on.name.startswith("split-"):  # a checkpoint of the train half (ARI layout)
            train = train_half_with_context(trained_on, ctx_obs, w / "train-context")
        else:  # the demo's SimView: every observation of the exploration
            train = ctx_obs
        run = w / "finetune-context"
        if not (run / "simview.pt").is_file():
            assert base_cfg is not None
            t0 = time.perf_counter()
            mpi = base_cfg.max_per_instance
            half = None if mpi is None else max(1, mpi // 2)  # the demo's crops per instance
            run_finetune(
                train, dataclasses.replace(base_cfg, context=True, max_per_instance=half), run
            )
            log.info("%s: context fine-tune %.1f s", home, time.perf_counter() - t0)
        spec = f"simview:{run / 'simview.pt'}"
        enc = encoding.build_encoder(spec)
        mem0 = models["pretrained"][0]
        obj = _cached(w / "obj-ctxft.npy", lambda: encoding.embed(enc, list(mem0.crop)))
        ctx = _cached(
            w / "ctx-ctxft.npy", lambda: encoding.embed(enc, context_paths(mem0, ctx_obs))
        )
        qcrops = [str(p) for p in read_queries(hw / "queries", columns=("crop",)).files("crop")]
        qf = _cached(w / "qobj-ctxft.npy", lambda: encoding.embed(enc, qcrops))
        qc = _cached(w / "qctx-ctxft.npy", lambda: encoding.embed(enc, qctx_images()))
        m = Memory(
            dataclasses.replace(mem0.header, context_factor=factor),
            obj.astype(mem0.header.dtype),
            mem0.obs_id,
            mem0.instance_id,
            mem0.crop,
            mem0.source,
            mem0.source_obs_id,
            mem0.instances,
            context=ctx.astype(mem0.header.dtype),
        )
        models["simview-context-ft"] = (m, qf, qc)
    res: dict[str, object] = {
        "home": home,
        "factor": factor,
        "identical_sets": len(set(twins.values())),
        "twin_goal_instances": sorted({int(i) for i in pool_ids.tolist() if int(i) in twins}),
    }
    for kind, (mem, qf, qc) in models.items():
        cal = calibrate(mem)
        rows = {
            "object only": score(
                mem,
                qf,
                qc,
                pool_ids,
                0.0,
                cats,
                twins,
                cfg.trials,
                cfg.queries.per_trial,
                cfg.queries.seed,
            ),
            "object + context": score(
                mem,
                qf,
                qc,
                pool_ids,
                cal.weight,
                cats,
                twins,
                cfg.trials,
                cfg.queries.per_trial,
                cfg.queries.seed,
            ),
        }
        res[kind] = {"calibration": cal.to_json(), **rows}
        for vk in verify if kind in verify_memories else ():
            imgs = qctx_images() if vk == "context" else pool_surroundings(
                hw / "queries", qctx_images(), factor
            )  # fmt: skip
            ids, info = verify_on_context(
                mem, qf, qc, imgs, ctx_obs, vk, w / kind, matching=verify_matching,
                views=verify_views[0], view_pool=verify_views[1],
                context_weight=cal.weight if verify_with_context else 0.0,
                holdout_radius=verify_holdout, centre=verify_centre,
                probes_with_context=verify_probes_with_context, top_n=verify_top,
                conditions=None if not verify_photos or vk != "context" else (
                    lambda ver, mem=mem, kind=kind: verify_conditions(
                        ver, mem, hw, pool_ids, cats, twins, w / kind, verify_photos,
                        cfg.queries.seed,
                    )
                ),
            )  # fmt: skip
            row = f"verify on {vk}" + (
                "" if verify_matching == "lightglue" else f" ({verify_matching})"
            )
            if verify_views != (3, 0):
                row += f" ({verify_views[0]} of {verify_views[1] or 'all'} views)"
            if verify_with_context:
                row += f" on object + context (w = {cal.weight:g})"
            if verify_holdout != 0.75:
                row += f" (probes hold out {verify_holdout:g} m)"
            if verify_centre and vk == "context":
                row += " (centre inliers)"
            if verify_probes_with_context and verify_with_context:
                row += " (probes ranked with context)"
            if verify_top != 3:
                row += f" (top {verify_top})"
            res[kind][row] = score_ids(
                ids, pool_ids, cats, twins, cfg.trials, cfg.queries.per_trial, cfg.queries.seed
            ) | {"weight": 0.0, "verification": info}
    (w / "result.json").write_text(json.dumps(res, indent=1) + "\n")
    return res


def quick_home(
    base: Path,
    work: Path,
    home: str,
    factor: float,
    points: int,
    per_instance: int,
    twin_queries: int,
    pretrained: bool = False,
) -> dict:
    """A small-settings run: ``points`` exploration points, ``per_instance`` pool queries each.

    The demo's SimView checkpoint of the home embeds a fresh memory of a seeded subset of the
    demo's exploration points (its settings, :func:`demo_explore_config`, with context crops)
    and the first ``per_instance`` pool queries of every goal instance (``twin_queries`` of
    each goal in an identical set); one draw (all of them) is scored.
    """
    hw = base / "work" / home
    scene_dir = base / "homes" / home
    cfg = demo_explore_config(hw / "explore", factor, max_points=points)
    obs = work / home / f"quick-{points}"
    if not (obs / "observations.parquet").is_file():
        explore(load_scene(scene_dir), obs, cfg, scene_dir=scene_dir, overwrite=True)
    sim = next(d for d in (hw / "finetune").iterdir() if (d / "simview.pt").is_file())
    spec = "effnet-lite0" if pretrained else f"simview:{sim / 'simview.pt'}"
    enc = encoding.build_encoder(spec)
    mem_dir = obs.with_name(obs.name + ("-pretrained" if pretrained else "-memory"))
    if (mem_dir / "header.json").is_file():
        mem = Memory.load(mem_dir, mmap=False)
    else:
        mem = Memory.build(obs, enc, encoder_spec=spec)
        mem.save(mem_dir)
    cols = ("instance_id", "crop", "image", "x0", "y0", "x1", "y1")
    t = read_queries(hw / "queries", columns=cols)
    ids = t.array("instance_id", np.int64)
    scene = load_scene(scene_dir)
    twins = identical_sets(scene)
    rows = np.concatenate(
        [
            np.flatnonzero(ids == i)[: twin_queries if int(i) in twins else per_instance]
            for i in np.unique(ids)
        ]
    )
    crops, images = t.files("crop"), t.files("image")
    box = np.stack([t.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
    tag = f"{per_instance}-{twin_queries}"
    qf = _cached(
        mem_dir / f"qobj-{tag}.npy", lambda: encoding.embed(enc, [str(crops[r]) for r in rows])
    )
    qc = _cached(
        mem_dir / f"qctx-{tag}.npy",
        lambda: encoding.embed(
            enc, [context_crop(open_rgb(images[r]), tuple(box[r].tolist()), factor) for r in rows]
        ),
    )
    cats = {i: ins.category for i, ins in scene.instances.items()}
    cal = calibrate(mem)
    out: dict[str, object] = {"home": home, "points": points, "memory": len(mem), "spec": spec}
    for name, w in (("object only", 0.0), ("object + context", cal.weight)):
        out[name] = score(mem, qf, qc, ids[rows], w, cats, twins, 1, len(rows), 0)
    out["calibration"] = cal.to_json()
    # diagnostic only (uses the query labels, never to choose w): twins / others mAP per w
    sweep = {}
    for w in (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.7):
        r = score(mem, qf, qc, ids[rows], w, cats, twins, 1, len(rows), 0)
        sweep[w] = (r["twins.map"], r["twins.same_category"], r["others.map"], r["all.map"])
    out["diagnostic sweep (twins mAP, twins same-class, others mAP, all mAP)"] = sweep
    return out


ROWS = (
    ("pretrained", "object only", "effnet-lite0 (pretrained)"),
    ("pretrained", "object + context", "effnet-lite0 (pretrained) + context"),
    ("simview", "object only", "SimView (preset b)"),
    ("simview", "object + context", "SimView + context"),
    ("pretrained-surroundings", "object + context", "effnet-lite0 (pretrained) + surroundings"),
    ("simview-surroundings", "object + context", "SimView + surroundings"),
    ("simview-context-ft", "object only", "SimView fine-tuned with context, object only"),
    ("simview-context-ft", "object + context", "SimView fine-tuned with context + context"),
    ("simview", "verify on context", "SimView + verification on context crops"),
    ("simview", "verify on surroundings", "SimView + verification on surroundings"),
    ("simview-context-ft", "verify on context", "SimView fine-tuned with context + verification"),
)


def markdown(allres: dict) -> str:
    """Table II-style rows: per method, twins and others, averaged over the homes measured."""
    homes = sorted(allres)
    lines = [
        "| Method | w | twins mAP | twins same-class | twins twin | others mAP | others "
        "same-class | all mAP | homes |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for kind, row, label in ROWS:
        got = [allres[h][kind][row] for h in homes if row in allres[h].get(kind, {})]
        if not got:
            continue
        ws = "/".join(f"{g['weight']:g}" for g in got)

        def avg(key: str, got: list = got) -> str:
            return f"{np.mean([g[key] for g in got]):.3f}"

        lines.append(
            f"| {label} | {ws} | {avg('twins.map')} | {avg('twins.same_category')} | "
            f"{avg('twins.twin')} | {avg('others.map')} | {avg('others.same_category')} | "
            f"{avg('all.map')} | {len(got)} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="a copy of a finished demo output")
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--homes", nargs="+", default=["home-0", "home-1", "home-2"])
    ap.add_argument("--factor", type=float, default=2.0)
    ap.add_argument("--no-finetune", action="store_true", help="skip the context fine-tuning")
    ap.add_argument(
        "--surroundings", action="store_true", help="also the context with the object blacked out"
    )
    ap.add_argument(
        "--verify",
        nargs="+",
        default=[],
        choices=["context", "surroundings"],
        help="also selective verification matching these images (SimView's memories)",
    )
    ap.add_argument(
        "--verify-memories",
        nargs="+",
        default=["simview", "simview-context-ft"],
        choices=["pretrained", "simview", "simview-context-ft"],
        help="the memories --verify answers with (the pretrained encoder's, the demo's SimView, "
        "the context fine-tune)",
    )
    ap.add_argument(
        "--verify-matching",
        default="lightglue",
        choices=["lightglue", "mnn"],
        help="how --verify matches keypoints (LightGlue, or mutual nearest descriptors)",
    )
    ap.add_argument("--verify-views", type=int, default=3, help="views matched per candidate")
    ap.add_argument(
        "--verify-view-pool",
        type=int,
        default=0,
        help="stored views per instance the matched ones are chosen from (0: all rows)",
    )
    ap.add_argument(
        "--verify-photos",
        type=int,
        default=0,
        metavar="K",
        help="also K queries per goal instance as whole / phone photos, without and with it",
    )
    ap.add_argument(
        "--verify-with-context",
        action="store_true",
        help="verify the object + context ranking (calibrated weight) instead of object cosine",
    )
    ap.add_argument(
        "--verify-holdout",
        type=float,
        default=0.75,
        metavar="M",
        help="metres around a calibration probe's camera whose rows are held out (0.75)",
    )
    ap.add_argument(
        "--verify-centre",
        action="store_true",
        help="count the inliers joining the context crops' centres (the objects) as evidence",
    )
    ap.add_argument(
        "--verify-probes-with-context",
        action="store_true",
        help="with --verify-with-context: rank the calibration's probes by object + context too",
    )
    ap.add_argument(
        "--verify-top",
        type=int,
        default=3,
        metavar="N",
        help="global top candidates verified, those of the top-1's category among them (3)",
    )
    ap.add_argument("--table", action="store_true", help="print the results as markdown")
    ap.add_argument("--quick", type=int, default=None, metavar="POINTS", help="small settings")
    ap.add_argument("--quick-queries", type=int, default=5)
    ap.add_argument("--quick-twin-queries", type=int, default=30)
    ap.add_argument("--quick-pretrained", action="store_true", help="the pretrained encoder")
    args = ap.parse_args()
    if args.quick is not None:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
        for h in args.homes:
            r = quick_home(
                args.base, args.work, h, args.factor, args.quick, args.quick_queries,
                args.quick_twin_queries, args.quick_pretrained,
            )  # fmt: skip
            print(json.dumps(r, indent=1))
        return
    if args.table:
        print(markdown(json.loads((args.work / "results.json").read_text())))
        return
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    args.work.mkdir(parents=True, exist_ok=True)
    out = args.work / "results.json"
    allres = json.loads(out.read_text()) if out.is_file() else {}
    for h in args.homes:
        key = f"{h}@{args.factor:g}"
        prev = allres.get(key, {})
        allres[key] = run_home(
            args.base,
            args.work / f"f{args.factor:g}",
            h,
            args.factor,
            not args.no_finetune,
            args.surroundings,
            tuple(args.verify),
            tuple(args.verify_memories),
            args.verify_matching,
            (args.verify_views, args.verify_view_pool),
            args.verify_photos,
            args.verify_with_context,
            args.verify_holdout,
            args.verify_centre,
            args.verify_probes_with_context,
            args.verify_top,
        )
        for kind, rows in prev.items():  # rows of other --verify runs stay
            if isinstance(rows, dict) and isinstance(allres[key].get(kind), dict):
                allres[key][kind] = rows | allres[key][kind]
        out.write_text(json.dumps(allres, indent=1) + "\n")
        log.info("%s done", h)


if __name__ == "__main__":
    main()
