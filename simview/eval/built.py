"""The evaluation on a map the robot built itself (``simview evaluate --map built``).

Per home, beside the ground-truth-map stages of :mod:`simview.eval.stages` (all under
``REPORT_DIR/work/<home>/``):

- ``frames/``: posed RGB-D frames at the exploration's own points and headings
  (:func:`simview.observe.record.record_frames`, explore's settings);
- ``built-map/``: the instance map fused and segmented from them (:func:`simview.mapping.build`);
- ``built-obs/``: observations of the built map: masks ray-cast from the built mesh at the recorded
  poses, crops cut from the recorded RGB frames (:func:`simview.data.frames.observe_frames`);
- ``built-match.json``: each built instance matched to the ground-truth instance covering most
  of its surface, and the segmentation quality of every goal instance
  (:func:`simview.mapping.match.match_map`);
- memories ``memory/built-<method>`` and fine-tuning runs ``finetune/built-...``: the same
  register and fine-tune stages on the built observations (pseudo-labels = built instance ids).

Retrieval is scored with the ground-truth query pool: a query is right when its top-1 built
instance is matched to the query's ground-truth instance (the same trials and draws as the
ground-truth-map rows).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.data.frames import FramesConfig, observe_frames
from simview.errors import SimViewError
from simview.eval import stages
from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.cache import StageCache, safe_name
from simview.eval.config import EvalConfig, ExploreSettings
from simview.eval.homes import HomeSource
from simview.eval.plan import MethodPlan, checkpoint_spec, plan_nav_methods
from simview.eval.pool import QueryPool, read_pool, trial_draws
from simview.eval.scoring import MethodScores, PoolRanking, rank_pool, score_trials
from simview.io import atomic_write
from simview.mapping.build import MAP_JSON, MapConfig, build_map
from simview.mapping.fusion import FusionConfig
from simview.mapping.match import MapMatch, match_map
from simview.memory.store import Memory
from simview.nav.navigate import BuiltMap, NavConfig, run_navigation
from simview.observe.explore import ExploreConfig
from simview.observe.record import DepthNoise, record_frames
from simview.scene.hm3d_io import load_scene

__all__ = [
    "BuiltHome", "BuiltMapSettings", "built_home", "built_results", "evaluate_built",
    "to_ground_truth",
]  # fmt: skip


@dataclass(frozen=True)
class BuiltMapSettings:
    """How the built map is made.

    Attributes:
        voxel: TSDF voxel edge in metres.
        depth_noise: scale of the recorded depth's noise model (0 = exact depth).
        keyframe_distance: metres, see :class:`simview.mapping.fusion.FusionConfig`.
    """

    voxel: float = 0.03
    depth_noise: float = 0.0
    keyframe_distance: float = 0.55


@dataclass(frozen=True)
class BuiltHome:
    """One home's built-map scores.

    Attributes:
        home: its name.
        match: the built map matched to the ground truth.
        methods: method key → its retrieval scores on the built map.
        map_summary: the built map's ``map.json``.
        nav: navigation method label → its ``simview navigate`` summary on the built map.
    """

    home: str
    match: MapMatch
    methods: dict[str, MethodScores]
    map_summary: dict[str, Any]
    nav: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)


def _explore_cfg(cfg: ExploreSettings) -> ExploreConfig:
    return ExploreConfig(
        spacing=cfg.spacing, headings=cfg.headings, width=cfg.size[0], height=cfg.size[1],
        pitches=cfg.pitches, fill=cfg.fill,
    )  # fmt: skip


def _frames(home: HomeSource, cache: StageCache, cfg: EvalConfig, b: BuiltMapSettings) -> Path:
    scene_dir = home.scene_dir
    assert scene_dir is not None
    ecfg = _explore_cfg(cfg.explore)
    noise = DepthNoise(scale=b.depth_noise) if b.depth_noise > 0 else None
    out = cache.home_dir(home) / "frames"

    def run() -> None:
        record_frames(load_scene(scene_dir), out, ecfg, noise=noise, scene_dir=scene_dir,
                      overwrite=True)  # fmt: skip

    key = {
        "scene": stages._scene_fp(scene_dir),
        "explore": ecfg.key(),
        "noise": None if noise is None else dataclasses.asdict(noise),
    }
    cache.run(home, "frames", key, out.with_name("frames.stamp.json"), [out / "poses.json"], run)
    return out


def _map(home: HomeSource, cache: StageCache, frames_dir: Path, b: BuiltMapSettings) -> Path:
    assert home.scene_dir is not None
    name = load_scene_name(home.scene_dir)
    mcfg = MapConfig(
        fusion=FusionConfig(voxel=b.voxel, keyframe_distance=b.keyframe_distance), name=name
    )
    out = cache.home_dir(home) / "built-map"

    def run() -> None:
        res = build_map(frames_dir, out, mcfg, overwrite=True)
        cache.say(f"[{home.name}] {res.line()}")

    key = {
        "frames": stages._dir_fp(frames_dir, ["poses.json", "frames.json"]),
        "map": dataclasses.asdict(mcfg),
    }
    cache.run(home, "map", key, out.with_name("built-map.stamp.json"), [out / MAP_JSON], run)
    return out


def load_scene_name(scene_dir: Path) -> str:
    """The scene name (file stem) of a scene directory."""
    txt = sorted(scene_dir.glob("*.semantic.txt"))
    return txt[0].name[: -len(".semantic.txt")] if txt else scene_dir.name


def _observe(home: HomeSource, cache: StageCache, frames_dir: Path, map_dir: Path) -> Path:
    out = cache.home_dir(home) / "built-obs"
    fcfg = FramesConfig()

    def run() -> None:
        observe_frames(frames_dir, map_dir, out, cfg=fcfg, overwrite=True)

    key = {
        "frames": stages._dir_fp(frames_dir, ["poses.json", "frames.json"]),
        "map": stages._dir_fp(map_dir, [MAP_JSON]),
        "frames_cfg": dataclasses.asdict(fcfg),
    }
    stamp = out.with_name("built-obs.stamp.json")
    cache.run(home, "observe-built", key, stamp, [out / "observations.parquet"], run)
    return out


def _match(home: HomeSource, cache: StageCache, map_dir: Path) -> MapMatch:
    assert home.scene_dir is not None
    scene_dir = home.scene_dir
    out = cache.home_dir(home) / "built-match.json"

    def run() -> None:
        m = match_map(load_scene(map_dir), load_scene(scene_dir))
        atomic_write(out, json.dumps(m.to_json(), indent=1) + "\n")

    key = {"map": stages._dir_fp(map_dir, [MAP_JSON]), "scene": stages._scene_fp(scene_dir)}
    cache.run(home, "match", key, out.with_name("built-match.stamp.json"), [out], run)
    return MapMatch.from_json(json.loads(out.read_text()))


def to_ground_truth(ranking: PoolRanking, match: MapMatch) -> PoolRanking:
    """A ranking of built instances as their matched ground-truth instances (-1 stays -1)."""
    lut = match.built_to_gt
    ids = np.vectorize(lambda i: lut.get(int(i), 0) if i >= 0 else -1, otypes=[np.int64])(
        ranking.ids
    )
    return PoolRanking(ids, ranking.crops)


def built_home(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    b: BuiltMapSettings,
    run_plans: Sequence[MethodPlan],
    pool: QueryPool,
    draws: Sequence[np.ndarray],
    ep_dir: Path | None = None,
) -> BuiltHome:
    """Build the home's map, observe it, and score every method on it (module docstring).

    With ``ep_dir`` (the home's episodes), every embedding method of the navigation table also
    navigates with its built-map memory: goal regions on the built map, success on the true one.
    """
    frames_dir = _frames(home, cache, cfg, b)
    map_dir = _map(home, cache, frames_dir, b)
    obs_dir = _observe(home, cache, frames_dir, map_dir)
    match = _match(home, cache, map_dir)
    assert home.scene_dir is not None
    gt = load_scene(home.scene_dir)
    cats = {i: ins.category for i, ins in gt.instances.items()}
    methods: dict[str, MethodScores] = {}
    mem_of: dict[str, Path] = {}
    for p in run_plans:
        if p.kind != "simview":
            name = f"built-{p.key}"
            mem_dir = stages.register(home, cache, name, p.spec, obs_dir, pool, "register")
            mem_of[p.key] = mem_dir
            q = stages.read_query_features(home, cache, name, pool)
            rk = to_ground_truth(rank_pool(Memory.load(mem_dir), q, cfg.ranked), match)
            methods[p.key] = MethodScores(score_trials(pool, draws, [rk], cats), 0.0)
            continue
        preset = cfg.finetune.preset
        assert preset is not None
        rks = []
        for k in range(cfg.n_finetune_runs):
            seed = cfg.finetune.seed + k
            ckpt = stages.finetune(home, cache, cfg.finetune, p.spec, preset, seed, obs_dir,
                                   tag="built-")  # fmt: skip
            name = f"built-{p.key}-s{seed}"
            mem_dir = stages.register(home, cache, name, checkpoint_spec(ckpt), obs_dir, pool,
                                      "register-simview")  # fmt: skip
            mem_of.setdefault(p.key, mem_dir)
            q = stages.read_query_features(home, cache, name, pool)
            rks.append(to_ground_truth(rank_pool(Memory.load(mem_dir), q, cfg.ranked), match))
        methods[p.key] = MethodScores(score_trials(pool, draws, rks, cats), 0.0)
    nav: dict[str, dict[str, Any]] = {}
    if ep_dir is not None:
        for nm in plan_nav_methods(cfg, run_plans):
            if nm.verify or nm.plan_key not in mem_of:
                continue
            run = _navigate(home, cache, nm.key, mem_of[nm.plan_key], ep_dir, map_dir, match)
            nav[nm.label] = json.loads((run / "results.json").read_text())["overall"]
    summary = json.loads((map_dir / MAP_JSON).read_text())
    return BuiltHome(home.name, match, methods, summary, nav)


def _navigate(
    home: HomeSource,
    cache: StageCache,
    key: str,
    mem_dir: Path,
    ep_dir: Path,
    map_dir: Path,
    match: MapMatch,
) -> Path:
    """One navigation run with a built-map memory (``work/<home>/nav/built-<method>``)."""
    ncfg = NavConfig()
    out = cache.home_dir(home) / "nav" / f"built-{safe_name(key)}"

    def run() -> None:
        bm = BuiltMap(load_scene(map_dir), dict(match.built_to_gt))
        run_navigation([mem_dir], [ep_dir], out, ncfg, overwrite=True, progress=cache.say,
                       built_maps=[bm])  # fmt: skip

    fp = {
        "memory": stages._dir_fp(mem_dir, ["header.json", "vectors.npy", "observations.parquet"]),
        "episodes": stages._dir_fp(ep_dir, ["episodes.json", "regions.npz"]),
        "map": stages._dir_fp(map_dir, [MAP_JSON]),
        "nav": dataclasses.asdict(ncfg),
    }
    stamp = out.with_name(out.name + ".stamp.json")
    cache.run(home, "navigate-built", fp, stamp, [out / "results.json"], run)
    return out


def evaluate_built(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    b: BuiltMapSettings,
    run_plans: Sequence[MethodPlan],
) -> BuiltHome:
    """:func:`built_home` with the home's query pool and trial draws (reused stages)."""
    if home.scene_dir is None:
        raise SimViewError(
            f"--map built needs each home's scene (frames are recorded in it); home {home.name} "
            f"({home.path}) records none; pass its scene directory"
        )
    obs_dir = stages.explore(home, cache, cfg.explore)
    query_dir = stages.queries(home, cache, cfg.queries, obs_dir)
    pool = read_pool(query_dir)
    ep_dir = stages.episodes(home, cache, cfg.nav, obs_dir, query_dir) if cfg.nav.enabled else None
    return built_home(home, cache, cfg, b, run_plans, pool, trial_draws(pool, cfg), ep_dir)


def _pooled(per_home: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """SR and SPL over the episodes of several homes (each home's weighted by its episodes)."""
    n = sum(int(h.get("episodes", 0)) for h in per_home)
    out: dict[str, Any] = {"episodes": n}
    for k in ("success", "spl"):
        out[k] = sum(float(h[k]) * int(h["episodes"]) for h in per_home) / n if n else None
    return out


def built_results(
    built: Sequence[BuiltHome], run_plans: Sequence[MethodPlan], settings: BuiltMapSettings
) -> dict[str, Any]:
    """The ``built_map`` section of ``results.json``."""
    homes = [b.home for b in built]
    rows = []
    for p in run_plans:
        if not all(p.key in b.methods for b in built):
            continue
        per = {b.home: b.methods[p.key].trials for b in built}
        rows.append(
            {
                "method": p.label,
                "key": p.key,
                "per_home": {h: trial_stat(per[h]) for h in homes},
                "average": average_stat(per),
            }
        )
    labels = sorted({k for b in built for k in b.nav})
    navigation = {
        lab: {
            "per_home": {b.home: b.nav[lab] for b in built if lab in b.nav},
            "overall": _pooled([b.nav[lab] for b in built if lab in b.nav]),
        }
        for lab in labels
    }
    return {
        "navigation": navigation,
        "settings": dataclasses.asdict(settings),
        "homes": homes,
        "methods": rows,
        "segmentation": {b.home: b.match.summary() for b in built},
        "goals": {b.home: [g.__dict__ for g in b.match.goals] for b in built},
        "maps": {
            b.home: {
                k: b.map_summary.get(k)
                for k in (
                    "frames",
                    "frames_fused",
                    "triangles",
                    "instances_per_category",
                    "fusion_seconds",
                    "fusion_frames_per_s",
                    "segment_seconds",
                )
            }  # fmt: skip
            for b in built
        },
    }
