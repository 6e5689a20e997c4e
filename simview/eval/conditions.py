"""Queries as people take them: four query conditions and the open set ("not in this home").

After every home is evaluated, :func:`evaluate_conditions` scores each run method (a SimView
row by its run-0 model) on one seeded subset of each home's pool, ``per_instance`` queries per
goal instance (:class:`~simview.eval.config.ConditionSettings`), under four conditions:

- ``rendered-crop``: the paper's query, the rendered goal image cut to the target's ground-truth
  box (the pool features the main table uses);
- ``rendered-whole``: the whole rendered goal image, no mask: the candidate regions of
  :mod:`simview.observe.regions`, each instance scored by its best region
  (:mod:`simview.memory.photo`);
- ``phone-crop`` / ``phone-whole``: the same, on the phone camera's photo of the same goal
  image (:mod:`simview.observe.phone`, the subset's rows derived once per home into
  ``work/<home>/queries-phone``, seed = the query seed: the photos the whole pool would get).

mAP and top-1 as in the main table (SimView §IV-C), on the subset.

**Open set.** Trial t (``cfg.trials`` of them, rng ``[seed, t]``) removes a share
``removed_share`` of the home's goal instances from the memory (their columns are dropped from
the score matrix, which for max-cosine retrieval is the same as removing their vectors) and
mixes in ``other_per_home`` queries of each other home (the same condition; seeded).
Positives: subset queries of the instances still in the memory; negatives: those of the removed
instances and the other homes' queries. Each query's top score is turned into ``found`` by the
memory's calibration computed without the removed instances
(:func:`simview.memory.calibrate.calibrate`, its default operating point). Reported per
condition in :data:`OPEN_CONDITIONS`: AUROC of the top score, precision and recall of ``found``
(positive = in this home), and the share of positives found with the right top-1; mean ± std
over trials of the mean over homes.

The per-home score matrices (query × instance, best region) are cached under
``work/<home>/conditions/``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.eval import stages
from simview.eval.cache import StageCache, file_fingerprint
from simview.eval.config import EvalConfig
from simview.eval.homes import HomeSource
from simview.eval.metrics import sample_queries, score_rankings
from simview.eval.plan import MethodPlan
from simview.eval.pool import QueryPool, read_pool
from simview.eval.scoring import categories
from simview.images import open_rgb
from simview.io import atomic_path
from simview.memory import encoding
from simview.memory.calibrate import CalibrationConfig, auroc, calibrate
from simview.memory.photo import photo_regions
from simview.memory.retrieve import instance_scores
from simview.memory.store import Memory
from simview.observe.phone import PhoneConfig, derive_phone_queries
from simview.observe.regions import RegionConfig, cut_regions
from simview.observe.table import read_queries

__all__ = ["CONDITIONS", "OPEN_CONDITIONS", "evaluate_conditions"]

#: The query conditions, in table order.
CONDITIONS = ("rendered-crop", "rendered-whole", "phone-crop", "phone-whole")
#: Query images whose regions are embedded together.
_CHUNK = 16
#: Conditions the open set is measured on (the paper's and the realistic one).
OPEN_CONDITIONS = ("rendered-crop", "phone-whole")


@dataclass(frozen=True)
class _HomeData:
    home: HomeSource
    pool: QueryPool
    rows: np.ndarray  # the subset's pool rows
    phone_dir: Path


def phone_pool(
    home: HomeSource, cache: StageCache, query_dir: Path, seed: int, rows: np.ndarray
) -> Path:
    """``work/<home>/queries-phone``: the phone camera's photos of the pool rows used here."""
    work = cache.home_dir(home)
    out = work / "queries-phone"
    cfg = PhoneConfig(seed=seed)

    def run() -> None:
        derive_phone_queries(query_dir, out, cfg, overwrite=True, rows=rows.tolist())

    key = {
        "queries": file_fingerprint([query_dir / "queries.parquet"]),
        "phone": dataclasses.asdict(cfg),
        "rows": rows.tolist(),
    }
    stamp = work / "queries-phone.stamp.json"
    cache.run(home, "queries-phone", key, stamp, [out / "queries.parquet"], run)
    return out


def _paths(query_dir: Path, query_ids: np.ndarray, column: str) -> list[Path]:
    """The ``column`` files of the queries ``query_ids`` of a query directory."""
    t = read_queries(query_dir, columns=("instance_id", "crop", "image"), optional=("query_id",))
    qid = t.values("query_id") if "query_id" in t.column_names else list(range(len(t)))
    by_id = dict(zip((int(q) for q in qid), t.files(column), strict=True))  # type: ignore[call-overload]
    return [by_id[int(q)] for q in query_ids]


def _features(encoder: Any, paths: Sequence[Path], whole: bool) -> tuple[np.ndarray, np.ndarray]:
    """Region features of images (whole: the candidate regions; else the image) and counts.

    Embedded :data:`_CHUNK` images at a time, so only their regions' pixels are held at once.
    """
    feats: list[np.ndarray] = []
    counts: list[int] = []
    for c0 in range(0, len(paths), _CHUNK):
        cuts: list[np.ndarray] = []
        for p in paths[c0 : c0 + _CHUNK]:
            rgb = open_rgb(p, what="query image")
            h, w = rgb.shape[:2]
            regs = photo_regions(rgb, "auto", cfg=RegionConfig()) if whole else [(0, 0, w, h)]
            cuts.extend(cut_regions(rgb, regs))
            counts.append(len(regs))
        feats.append(encoding.embed(encoder, cuts))
    if not feats:
        return np.zeros((0, int(encoder.dim)), np.float32), np.zeros(0, np.int64)
    return np.concatenate(feats), np.asarray(counts, np.int64)


def _best_region(memory: Memory, feats: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(Q, K) float32: each query's max cosine per instance over its regions."""
    if not len(counts):
        return np.zeros((0, len(memory.segment_ids)), np.float32)
    sc = instance_scores(memory, feats).max_scores
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    return np.maximum.reduceat(sc, starts, axis=0)


def _matrices(
    d: _HomeData,
    others: Sequence[_HomeData],
    cache: StageCache,
    name: str,
    memory: Memory,
    qfeat: np.ndarray,
    cfg: EvalConfig,
) -> dict[str, np.ndarray]:
    """The home's cached score matrices: ``in:<condition>`` and ``out:<condition>``."""
    work = cache.home_dir(d.home) / "conditions"
    path = work / f"{name}.npz"
    got: dict[str, np.ndarray] = {}

    def run() -> None:
        enc = encoding.build_encoder(memory.header.encoder_spec)
        memory.check_encoder(enc)
        mats: dict[str, np.ndarray] = {
            "in:rendered-crop": _best_region(memory, qfeat[d.rows], np.ones(len(d.rows), np.int64))
        }
        for cond in CONDITIONS[1:]:
            src = d.pool.query_dir if cond.startswith("rendered") else d.phone_dir
            col = "image" if cond.endswith("whole") else "crop"
            qids = d.pool.query_id[d.rows]
            mats[f"in:{cond}"] = _best_region(
                memory, *_features(enc, _paths(src, qids, col), col == "image")
            )
        for cond in OPEN_CONDITIONS:
            paths: list[Path] = []
            for o in others:
                src = o.pool.query_dir if cond.startswith("rendered") else o.phone_dir
                col = "image" if cond.endswith("whole") else "crop"
                paths += _paths(src, o.pool.query_id[_other_rows(o, cfg)], col)
            whole = cond.endswith("whole")
            mats[f"out:{cond}"] = _best_region(memory, *_features(enc, paths, whole))
        work.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".npz") as tmp:
            np.savez(tmp, **mats)  # type: ignore[arg-type]

    c = cfg.conditions
    key = {
        "memory": file_fingerprint(
            [cache.home_dir(d.home) / "memory" / name / f for f in ("header.json", "vectors.npy")]
        ),
        "rows": d.rows.tolist(),
        "others": [[o.home.name, _other_rows(o, cfg).tolist()] for o in others],
        "regions": dataclasses.asdict(RegionConfig()),
        "phone": dataclasses.asdict(PhoneConfig(seed=cfg.queries.seed)),
        "settings": dataclasses.asdict(c),
    }
    cache.run(d.home, "conditions", key, work / f"{name}.stamp.json", [path], run)
    with np.load(path) as z:
        got = {k: np.asarray(z[k]) for k in z.files}
    return got


def _other_rows(o: _HomeData, cfg: EvalConfig) -> np.ndarray:
    """The rows of home ``o``'s subset mixed into other homes' open-set trials (seeded)."""
    rng = np.random.default_rng([cfg.conditions.seed, 7])
    n = min(cfg.conditions.other_per_home, len(o.rows))
    return np.sort(rng.choice(o.rows, size=n, replace=False))


def _ranked(mat: np.ndarray, ids: np.ndarray, r: int) -> np.ndarray:
    """(Q, r) instance ids by decreasing score (ties: lower id, as retrieval)."""
    order = np.lexsort((np.broadcast_to(ids, mat.shape), -mat), axis=1)[:, :r]
    return ids[order]


def _open_trial(
    memory: Memory,
    mats: Mapping[str, np.ndarray],
    true: np.ndarray,
    cond: str,
    removed: np.ndarray,
) -> dict[str, float]:
    """AUROC, precision, recall and found-and-right share of one open-set trial."""
    ids = memory.segment_ids.astype(np.int64)
    keep = ~np.isin(ids, removed)
    inside = mats[f"in:{cond}"][:, keep]
    outside = mats[f"out:{cond}"][:, keep]
    top_in = inside.max(axis=1)
    best_in = ids[keep][inside.argmax(axis=1)]
    is_pos = ~np.isin(true, removed)
    pos, neg = top_in[is_pos], np.r_[top_in[~is_pos], outside.max(axis=1)]
    cal = calibrate(memory, CalibrationConfig(), exclude=removed.tolist())
    f_pos, f_neg = pos >= cal.threshold, neg >= cal.threshold
    tp, fp = int(f_pos.sum()), int(f_neg.sum())
    return {
        "auroc": auroc(pos, neg),
        "precision": tp / (tp + fp) if tp + fp else float("nan"),
        "recall": tp / len(pos) if len(pos) else float("nan"),
        "found_right": float(np.mean(f_pos & (best_in[is_pos] == true[is_pos])))
        if len(pos)
        else float("nan"),
        "threshold": cal.threshold,
        "positives": float(len(pos)),
        "negatives": float(len(neg)),
    }


def _nanmean(values: Sequence[float]) -> float:
    """Mean of the finite values; NaN when there are none (no warning)."""
    a = np.asarray(values, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if len(a) else float("nan")


def _mean_std(values: Sequence[float]) -> dict[str, float]:
    a = np.asarray(values, float)
    a = a[np.isfinite(a)]
    if not len(a):
        return {"mean": float("nan"), "std": float("nan")}
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0}


def evaluate_conditions(
    sources: Sequence[HomeSource],
    cache: StageCache,
    cfg: EvalConfig,
    run_plans: Sequence[MethodPlan],
) -> dict[str, Any]:
    """The ``results.json`` ``query_conditions`` section (see the module docstring).

    Every home's explore, queries, memory and pool features must already be in the stage cache
    (:func:`simview.eval.run.evaluate` calls this after scoring every home).
    """
    c = cfg.conditions
    data = []
    for h in sources:
        obs_dir = stages.explore(h, cache, cfg.explore)
        qdir = stages.queries(h, cache, cfg.queries, obs_dir)
        pool = read_pool(qdir)
        rows = sample_queries(pool.instance_id, c.per_instance, c.seed)
        data.append(_HomeData(h, pool, rows, phone_pool(h, cache, qdir, cfg.queries.seed, rows)))
    methods = []
    for p in run_plans:
        name = f"{p.key}-s{cfg.finetune.seed}" if p.kind == "simview" else p.key
        per_home: dict[str, dict[str, Any]] = {}
        trials: dict[str, list[list[dict[str, float]]]] = {k: [] for k in OPEN_CONDITIONS}
        for d in data:
            mem_dir = cache.home_dir(d.home) / "memory" / name
            memory = Memory.load(mem_dir)
            qfeat = stages.read_query_features(d.home, cache, name, d.pool)
            others = [o for o in data if o.home.name != d.home.name]
            mats = _matrices(d, others, cache, name, memory, qfeat, cfg)
            cats = categories(memory, d.pool)
            true = d.pool.instance_id[d.rows]
            ids = memory.segment_ids.astype(np.int64)
            scores = {}
            for cond in CONDITIONS:
                rs = score_rankings(true, _ranked(mats[f"in:{cond}"], ids, cfg.ranked), cats)
                scores[cond] = {"map": rs.map, "top1": rs.top_k[1], "queries": rs.n_queries}
            goal = np.unique(true)
            n_rm = max(1, int(round(c.removed_share * len(goal))))
            for cond in OPEN_CONDITIONS:
                if not others:
                    continue
                res = []
                for t in range(cfg.trials):
                    rng = np.random.default_rng([c.seed, t])
                    removed = np.sort(
                        rng.choice(goal, size=min(n_rm, len(goal) - 1), replace=False)
                    )
                    res.append(_open_trial(memory, mats, true, cond, removed))
                trials[cond].append(res)
            per_home[d.home.name] = {"conditions": scores}
        avg = {
            cond: {
                m: float(np.mean([per_home[h]["conditions"][cond][m] for h in per_home]))
                for m in ("map", "top1")
            }
            for cond in CONDITIONS
        }
        open_set: dict[str, Any] = {}
        for cond, by_home in trials.items():
            if not by_home:
                continue
            stats: dict[str, Any] = {}
            for m in ("auroc", "precision", "recall", "found_right", "threshold"):
                per_trial = [_nanmean([hr[t][m] for hr in by_home]) for t in range(cfg.trials)]
                stats[m] = _mean_std(per_trial)
            stats["positives"] = float(np.mean([[r["positives"] for r in hr] for hr in by_home]))
            stats["negatives"] = float(np.mean([[r["negatives"] for r in hr] for hr in by_home]))
            open_set[cond] = stats
        methods.append(
            {
                "method": p.label,
                "key": p.key,
                "model": name,
                "homes": per_home,
                "average": avg,
                "open_set": open_set,
            }
        )
    return {
        "conditions": list(CONDITIONS),
        "open_conditions": list(OPEN_CONDITIONS),
        "settings": {
            **dataclasses.asdict(c),
            "trials": cfg.trials,
            "regions": dataclasses.asdict(RegionConfig()),
            "phone": dataclasses.asdict(PhoneConfig(seed=cfg.queries.seed)),
            "calibration": dataclasses.asdict(CalibrationConfig()),
        },
        "methods": methods,
    }
