"""The cached stages of an evaluation: each runs ``(home, cache, stage settings, inputs) -> Path``.

:class:`StageCache` runs a stage's function unless its outputs are up to date (the stamps of
:mod:`simview.eval.cache`), times it and reports progress. Every stage writes under the home's
work directory ``REPORT_DIR/work/<home>/`` (:meth:`StageCache.home_dir`):

- ``explore/``: the observation directory (``simview explore``);
- ``queries/``: a query *pool* of goal images per instance, rendered once;
- ``split-<seed>/``: the train half of each instance's observations (appendix Table III);
- ``memory/<name>/`` + ``qfeat/<name>.npy``: the memory of the observations and the pool's
  query features, per encoder (pretrained) and per fine-tuned checkpoint;
- ``finetune/<backbone>-<preset>-s<seed>/``: SimView fine-tuning runs;
- ``verify/<row>.json``: verified / keypoint rankings of the verification subset; stored-crop
  keypoint features are cached in ``REPORT_DIR/work/keypoint-features``;
- ``episodes/`` + ``nav/<method>/``: InstanceImageNav episodes whose goal images come from the
  query pool, and one ``simview navigate`` run per method.

This module imports the upstream stages (and so torch, through training).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from simview.errors import SimViewError
from simview.eval.ari import split_views
from simview.eval.cache import StageCache, file_fingerprint, safe_name
from simview.eval.config import (
    AriSettings,
    ExploreSettings,
    FinetuneSettings,
    NavSettings,
    QuerySettings,
    VerifySettings,
)
from simview.eval.homes import HomeSource
from simview.eval.plan import checkpoint_of, weights_file
from simview.eval.pool import QueryPool, pool_context_crops
from simview.eval.twins import identical_sets as find_identical_sets
from simview.eval.verification import ChargedMatcher, SubsetRanking
from simview.io import atomic_path, atomic_write
from simview.memory import encoding
from simview.memory.store import Memory
from simview.models.device import DEVICE_ENV, default_device
from simview.nav.episodes import EpisodeConfig, make_episodes
from simview.nav.navigate import NavConfig, run_navigation
from simview.observe.explore import ExploreConfig
from simview.observe.explore import explore as run_explore
from simview.observe.queries import QueryConfig, make_queries
from simview.observe.table import CONTEXT_COLUMNS, OBS_SCHEMA, read_observations, write_table
from simview.scene.hm3d_io import load_scene
from simview.train.config import FinetuneConfig
from simview.train.fit import finetune as run_finetune
from simview.train.presets import get_preset
from simview.verify import keypoints
from simview.verify.rerank import VerifyConfig

log = logging.getLogger(__name__)

__all__ = [
    "FEATURE_CACHE",
    "embed_seconds",
    "episodes",
    "explore",
    "finetune",
    "keypoint_config",
    "navigate",
    "new_matcher",
    "observation_halves",
    "queries",
    "read_query_features",
    "register",
    "split",
    "verify_config",
    "verify_row",
]

#: Directory (under ``REPORT_DIR/work``) caching keypoint features of stored crops.
FEATURE_CACHE = "keypoint-features"
#: Pool crops embedded to measure the latency of a memory cached without it.
LATENCY_SAMPLE = 64


def _dir_fp(d: Path, names: Sequence[str]) -> list[list[Any]]:
    """Fingerprints of ``names`` in ``d``; naming free_space.* brings every floor's map along."""
    paths = [d / n for n in names]
    if any(n.startswith("free_space.") for n in names):
        paths += sorted(d.glob("free_space_*.npy")) + sorted(d.glob("free_space_*.json"))
    return file_fingerprint(paths)


def _scene_fp(scene_dir: Path) -> list[list[Any]]:
    return file_fingerprint(sorted(scene_dir.iterdir()))


def _weights_fp(spec: str) -> Any:
    ckpt = checkpoint_of(spec)
    if ckpt is not None:
        return file_fingerprint([ckpt])
    found, _ = weights_file(spec)
    return file_fingerprint([found]) if found is not None else None


# ------------------------------------------------------------------------ observations, queries


def explore(home: HomeSource, cache: StageCache, cfg: ExploreSettings) -> Path:
    """The home's observation directory: given, or explored (``work/<home>/explore``)."""
    if home.obs_dir is not None:
        return home.obs_dir
    scene_dir = home.scene_dir
    assert scene_dir is not None  # resolve_homes: a home without observations has a scene
    work_dir = cache.home_dir(home)
    ecfg = ExploreConfig(
        spacing=cfg.spacing,
        headings=cfg.headings,
        width=cfg.size[0],
        height=cfg.size[1],
        context=cfg.context,
        pitches=cfg.pitches,
        fill=cfg.fill,
    )
    out = work_dir / "explore"

    def run() -> None:
        res = run_explore(load_scene(scene_dir), out, ecfg, scene_dir=scene_dir, overwrite=True)
        cache.say(f"[{home.name}] {res.line()}")

    ekey = ecfg.key()
    if ekey.get("context") is None:
        ekey.pop("context", None)  # runs without context crops keep their cache keys
    key = {"scene": _scene_fp(scene_dir), "explore": ekey}
    stamp = work_dir / "explore.stamp.json"
    cache.run(home, "explore", key, stamp, [out / "observations.parquet"], run)
    return out


def queries(home: HomeSource, cache: StageCache, cfg: QuerySettings, obs_dir: Path) -> Path:
    """The home's query directory: given, or its pool rendered (``work/<home>/queries``)."""
    if home.query_dir is not None:
        return home.query_dir
    qcfg = QueryConfig(per_instance=cfg.pool, seed=cfg.seed)
    if home.scene_dir is None:
        raise SimViewError(f"home {home.name} has no queries and no scene to render them from")
    work_dir = cache.home_dir(home)
    out = work_dir / "queries"
    scene_dir = home.scene_dir

    def run() -> None:
        summary = make_queries(
            load_scene(scene_dir), out, qcfg, scene_dir=scene_dir, obs_dir=obs_dir, overwrite=True
        )
        short = summary.get("shortfall") or []
        if short:
            cache.say(f"[{home.name}] queries: instances short of {qcfg.per_instance}: {short}")

    key = {
        "scene": _scene_fp(scene_dir),
        "obs": _dir_fp(obs_dir, ["observations.parquet", "free_space.npy"]),
        "queries": dataclasses.asdict(qcfg),
    }
    cache.run(home, "queries", key, work_dir / "queries.stamp.json", [out / "queries.parquet"], run)
    return out


def _observation_table(obs_dir: Path) -> pa.Table:
    """Every column of ``observations.parquet``, read through the table's owner (observe.table)."""
    extra = [c for c in OBS_SCHEMA.names if c not in ("obs_id", "instance_id", "crop")]
    extra += CONTEXT_COLUMNS.names
    return read_observations(
        obs_dir, columns=("obs_id", "instance_id", "crop"), optional=extra
    ).table


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard-link ``src`` at ``dst`` (no extra space), or copy it where links are not possible."""
    try:
        dst.unlink(missing_ok=True)
        dst.hardlink_to(src)
    except OSError:
        shutil.copyfile(src, dst)


def observation_halves(obs_dir: Path, seed: int) -> dict[str, np.ndarray]:
    """obs_ids of the ``"train"`` / ``"test"`` half of each instance's observations."""
    tab = _observation_table(obs_dir)
    s = split_views(np.asarray(tab.column("instance_id").to_numpy()), seed)
    obs_ids = np.asarray(tab.column("obs_id").to_numpy(), np.int64)
    return {"train": obs_ids[s.train], "test": obs_ids[s.test]}


def identical_sets(home: HomeSource, cache: StageCache) -> dict[int, int]:
    """The home's identical sets (instance id → set, :func:`simview.eval.twins.identical_sets`).

    Found once per scene (``work/<home>/identical_sets.json``, reused while the scene's files
    are unchanged): loading a demo home takes 1–2 s. {} for a home without a scene.
    """
    scene_dir = home.scene_dir
    if scene_dir is None:
        return {}
    out = cache.home_dir(home) / "identical_sets.json"

    def run() -> None:
        sets = find_identical_sets(load_scene(scene_dir))
        atomic_write(out, json.dumps({str(k): v for k, v in sorted(sets.items())}) + "\n")

    stamp = out.with_name("identical_sets.stamp.json")
    cache.run(home, "identical-sets", {"scene": _scene_fp(scene_dir)}, stamp, [out], run)
    return {int(k): int(v) for k, v in json.loads(out.read_text()).items()}


def ari_row(
    home: HomeSource,
    cache: StageCache,
    cfg: AriSettings,
    label: str,
    mem_dir: Path,
    obs_dir: Path,
    compute: Callable[[], tuple[float, float]],
) -> tuple[float, float]:
    """Run (or reuse) one row of the ARI table on one home: its (train, test) ARI.

    ``work/<home>/ari/<label>.json``; reused while the memory's vectors, the observations the
    halves are drawn from and the k-means settings are unchanged. NaN (k-means impossible) is
    stored as null.
    """
    out = cache.home_dir(home) / "ari" / f"{safe_name(label)}.json"

    def run() -> None:
        train, test = compute()
        doc = {"label": label, **{k: v if np.isfinite(v) else None for k, v in
                                  (("train", train), ("test", test))}}  # fmt: skip
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(out, json.dumps(doc) + "\n")

    key = {
        "memory": _dir_fp(mem_dir, ["header.json", "vectors.npy"]),
        "obs": _dir_fp(obs_dir, ["observations.parquet"]),
        "split_seed": cfg.split_seed,
        "n_init": cfg.n_init,
    }
    cache.run(home, "ari", key, out.with_name(out.stem + ".stamp.json"), [out], run)
    got = json.loads(out.read_text())
    train, test = (float("nan") if got[k] is None else float(got[k]) for k in ("train", "test"))
    return train, test


def split(home: HomeSource, cache: StageCache, seed: int, obs_dir: Path) -> Path:
    """The observation directory of the train half (``work/<home>/split-<seed>``)."""
    work_dir = cache.home_dir(home)
    out = work_dir / f"split-{seed}"

    def run() -> None:
        tab = _observation_table(obs_dir)
        s = split_views(np.asarray(tab.column("instance_id").to_numpy()), seed)
        out.mkdir(parents=True, exist_ok=True)
        sub = tab.take(pa.array(s.train))
        # the half's crops live inside its own directory (hard links where the file system
        # allows), so that its table names only paths inside it, like every observation table
        crops = [str(rel) for rel in sub.column("crop").to_pylist()]
        linked = crops + (
            [str(r) for r in sub.column("context").to_pylist()]
            if "context" in sub.column_names
            else []
        )
        for rel in linked:
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            _link_or_copy(obs_dir / rel, out / rel)
        i = sub.column_names.index("crop")
        sub = sub.set_column(i, "crop", pa.array(crops, pa.string()))
        write_table(sub, out / "observations.parquet")
        maps = [
            p.name for p in sorted(obs_dir.glob("free_space_*")) if p.suffix in (".npy", ".json")
        ]
        for name in ("instances.json", "free_space.npy", "free_space.json", *maps):
            if (obs_dir / name).is_file():
                shutil.copyfile(obs_dir / name, out / name)
        doc = {"split_of": str(obs_dir), "seed": seed, "half": "train", "crops": sub.num_rows}
        atomic_write(out / "summary.json", json.dumps(doc, indent=1) + "\n")

    key = {"obs": _dir_fp(obs_dir, ["observations.parquet"]), "seed": seed, "crops": "inside"}
    stamp = work_dir / f"split-{seed}.stamp.json"
    cache.run(home, "split", key, stamp, [out / "observations.parquet"], run)
    return out


# ------------------------------------------------------------------------ memories, fine-tuning


def _qfeat_path(cache: StageCache, home: HomeSource, name: str) -> Path:
    return cache.home_dir(home) / "qfeat" / f"{name}.npy"


def register(
    home: HomeSource,
    cache: StageCache,
    name: str,
    spec: str,
    obs_dir: Path,
    pool: QueryPool | None,
    stage: str,
) -> Path:
    """Memory ``work/<home>/memory/<name>`` of the observations (+ the pool's query features)."""
    work_dir = cache.home_dir(home)
    mem_dir = work_dir / "memory" / name
    qf_path = _qfeat_path(cache, home, name)

    def run() -> None:
        enc = encoding.build_encoder(spec)
        Memory.build(obs_dir, enc, encoder_spec=spec).save(mem_dir)
        if pool is None:
            return
        t0 = time.perf_counter()
        q = encoding.embed(enc, list(pool.crop))
        _write_latency(qf_path, time.perf_counter() - t0, len(q), sample=False)
        with atomic_path(qf_path, suffix=".npy") as tmp:
            np.save(tmp, q.astype(np.float32))
        factor = Memory.load(mem_dir).header.context_factor
        ctx_path = _qctx_path(qf_path)
        if factor is not None:
            qc = encoding.embed(enc, pool_context_crops(pool.query_dir, factor))
            with atomic_path(ctx_path, suffix=".npy") as tmp:
                np.save(tmp, qc.astype(np.float32))
        else:
            ctx_path.unlink(missing_ok=True)

    key = {
        "spec": spec,
        "weights": _weights_fp(spec),
        "obs": _dir_fp(obs_dir, ["observations.parquet"]),
        "queries": None if pool is None else _dir_fp(pool.query_dir, ["queries.parquet"]),
    }
    outputs = [mem_dir / "header.json"] + ([qf_path] if pool is not None else [])
    cache.run(home, stage, key, work_dir / "memory" / f"{name}.stamp.json", outputs, run)
    return mem_dir


def _qctx_path(qf_path: Path) -> Path:
    return qf_path.with_name(qf_path.stem + ".context.npy")


def read_query_context(
    home: HomeSource, cache: StageCache, name: str, pool: QueryPool
) -> np.ndarray | None:
    """(P, D) context features of the pool's queries (None when the memory has no context)."""
    p = _qctx_path(_qfeat_path(cache, home, name))
    if not p.is_file():
        return None
    q = np.load(p)
    if len(q) != len(pool.crop):
        raise SimViewError(f"{p}: {len(q)} context features for {len(pool.crop)} queries")
    return q


def read_query_features(
    home: HomeSource, cache: StageCache, name: str, pool: QueryPool
) -> np.ndarray:
    """(P, D) features of the pool's queries stored by :func:`register`."""
    qf_path = _qfeat_path(cache, home, name)
    q = np.load(qf_path)
    if len(q) != len(pool.crop):
        raise SimViewError(
            f"{qf_path}: {len(q)} query features for {len(pool.crop)} queries; remove it"
        )
    return q


def embed_seconds(
    home: HomeSource, cache: StageCache, name: str, spec: str, pool: QueryPool
) -> float:
    """Seconds per query of embedding the pool with ``spec`` (recorded by :func:`register`).

    A memory registered before latency was recorded gets it measured now on the first
    ``LATENCY_SAMPLE`` pool crops (one batch).
    """
    qf_path = _qfeat_path(cache, home, name)
    lat = _read_latency(qf_path)
    if lat is None:
        enc = encoding.build_encoder(spec)
        crops = list(pool.crop[:LATENCY_SAMPLE])
        encoding.embed(enc, crops[:2])  # warm-up, as the main run is warm after its memory
        t0 = time.perf_counter()
        encoding.embed(enc, crops)
        _write_latency(qf_path, time.perf_counter() - t0, len(crops), sample=True)
        lat = _read_latency(qf_path)
        assert lat is not None
    return lat


def _latency_path(qf_path: Path) -> Path:
    return qf_path.with_name(qf_path.stem + ".latency.json")


def _write_latency(qf_path: Path, seconds: float, n: int, *, sample: bool) -> None:
    doc = {
        "embed_s": round(seconds, 6),
        "queries": n,
        "per_query_s": seconds / max(n, 1),
        "measured_on": "a sample of the pool" if sample else "the whole pool, as registered",
    }
    qf_path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(_latency_path(qf_path), json.dumps(doc) + "\n")


def _read_latency(qf_path: Path) -> float | None:
    try:
        return float(json.loads(_latency_path(qf_path).read_text())["per_query_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def finetune(
    home: HomeSource,
    cache: StageCache,
    cfg: FinetuneSettings,
    backbone: str,
    preset: str,
    seed: int,
    train_dir: Path,
    tag: str = "",
) -> Path:
    """SimView checkpoint of ``backbone`` fine-tuned on ``train_dir`` with ``preset``, ``seed``."""
    partial = get_preset(preset).partial
    fcfg = FinetuneConfig(
        encoder=backbone,
        preset=preset,
        epochs=cfg.epochs,
        batch_size=cfg.batch_size,
        cached=cfg.cached if (cfg.cached is None or partial) else False,
        bank_size=cfg.bank_size,
        max_per_instance=cfg.max_per_instance,
        context=cfg.context,
        seed=seed,
        device=os.environ.get(DEVICE_ENV) or "auto",
    )
    run_dir = cache.home_dir(home) / "finetune" / f"{tag}{safe_name(backbone)}-{preset}-s{seed}"
    ckpt = run_dir / "simview.pt"

    def run() -> None:
        if run_dir.exists():
            shutil.rmtree(run_dir)
        run_finetune(train_dir, fcfg, run_dir)

    key = {
        "train": _dir_fp(train_dir, ["observations.parquet"]),
        "weights": _weights_fp(backbone),
        "config": fcfg.to_dict(),
    }
    stamp = run_dir.with_name(run_dir.name + ".stamp.json")
    cache.run(home, "finetune", key, stamp, [ckpt], run)
    return ckpt


# ------------------------------------------------------------------------ verification, navigation


def keypoint_config(cfg: VerifySettings) -> keypoints.KeypointConfig:
    """The keypoint features and matcher settings of the verification rows (GPU: auto)."""
    return keypoints.KeypointConfig(features=cfg.features, device=default_device().type)


def verify_config(cfg: VerifySettings) -> VerifyConfig:
    """The re-ranking settings of the verification rows."""
    return VerifyConfig(top_n=cfg.top, per_instance=cfg.views)


def new_matcher(cache: StageCache, cfg: VerifySettings) -> ChargedMatcher:
    """A keypoint matcher for one home, its stored-crop features cached under the work dir."""
    return ChargedMatcher(
        keypoints.KeypointMatcher(keypoint_config(cfg), cache.work / FEATURE_CACHE)
    )


def verify_row(
    home: HomeSource,
    cache: StageCache,
    cfg: VerifySettings,
    row_key: str,
    stage: str,
    key_obj: dict[str, Any],
    compute: Callable[[], SubsetRanking],
) -> SubsetRanking:
    """Run (or reuse) one verification row's rankings of the subset; returns them."""
    out = cache.home_dir(home) / "verify" / f"{safe_name(row_key)}.json"

    def run() -> None:
        compute().save(out)

    key = {**key_obj, "keypoints": dataclasses.asdict(keypoint_config(cfg))}
    cache.run(home, stage, key, out.with_name(out.stem + ".stamp.json"), [out], run)
    return SubsetRanking.load(out)


def episodes(
    home: HomeSource, cache: StageCache, cfg: NavSettings, obs_dir: Path, query_dir: Path
) -> Path:
    """InstanceImageNav episodes of a home, goal images from its query pool."""
    ecfg = EpisodeConfig(per_instance=cfg.per_instance, seed=cfg.seed)
    work_dir = cache.home_dir(home)
    out = work_dir / "episodes"

    def run() -> None:
        if out.exists():  # ours: an earlier (maybe interrupted) run of this stage
            shutil.rmtree(out)
        doc = make_episodes(obs_dir, out, ecfg, queries_dir=query_dir)
        cache.say(
            f"[{home.name}] episodes: {doc['episodes_total']} for "
            f"{doc['goal_instances'] - len(doc['skipped'])} of {doc['goal_instances']} "
            "goal instances"
        )

    key = {
        "obs": _dir_fp(obs_dir, ["observations.parquet", "free_space.npy", "free_space.json"]),
        "queries": _dir_fp(query_dir, ["queries.parquet"]),
        "scene": None if home.scene_dir is None else _scene_fp(home.scene_dir),
        "episodes": dataclasses.asdict(ecfg),
    }
    cache.run(home, "episodes", key, work_dir / "episodes.stamp.json", [out / "episodes.json"], run)
    return out


def navigate(
    home: HomeSource,
    cache: StageCache,
    cfg: VerifySettings,
    name: str,
    mem_dir: Path,
    ep_dir: Path,
    verify: bool,
) -> Path:
    """One ``simview navigate`` run of a home with one memory (optionally verified)."""
    ncfg = NavConfig(
        verify=verify,
        verify_top=cfg.top,
        verify_views=cfg.views,
        features=cfg.features,
        feature_cache=str(cache.work / FEATURE_CACHE) if verify else None,
    )
    out = cache.home_dir(home) / "nav" / safe_name(name)

    def run() -> None:
        run_navigation([mem_dir], [ep_dir], out, ncfg, overwrite=True, progress=cache.say)

    key = {
        "memory": _dir_fp(mem_dir, ["header.json", "vectors.npy", "observations.parquet"]),
        "episodes": _dir_fp(ep_dir, ["episodes.json", "regions.npz"]),
        "nav": dataclasses.asdict(ncfg),
    }
    cache.run(
        home,
        "navigate-verify" if verify else "navigate",
        key,
        out.with_name(out.name + ".stamp.json"),
        [out / "results.json", out / "episodes.jsonl"],
        run,
    )
    return out
