"""The InstanceImageNav loop: retrieve → (verify) → goal → shortest path → follow → stop → score.

For each episode of an episode directory (:mod:`simview.nav.episodes`):

1. **retrieve** the instance shown by the goal image's object crop (what the memory's crops are
   compared with, as in the retrieval evaluation): ``method = "embedding"`` ranks by max cosine
   (SimView eqs. 2–3) with the memory's own encoder, optionally re-ranked by keypoint
   verification (``verify``, :func:`simview.verify.rerank.verify_rankings`);
   ``method = "keypoints"`` is the matching-only baseline
   (:func:`simview.verify.rerank.keypoint_rankings`);
2. **goal**: the goal region of the retrieved instance (free cells within 1.0 m of its surface
   that see it, :func:`simview.nav.goal.goal_region`); the goal is its cell nearest to the
   start along the free grid. When the region is empty or unreachable, the next ranked instance
   is tried (at most ``max_fallback`` of them; the rank used is recorded);
3. **plan and follow**: A* on the free-space grid (8-connected, no corner cutting; the grid
   already includes the robot radius), followed exactly to its end, where the robot stops;
4. **score**: success when the stop position is within 1.0 m (horizontally) of the *true* goal
   object's surface and the object is visible from the camera there; SPL = S · ℓ / max(p, ℓ)
   with ℓ the episode's geodesic distance from the start to the *true* goal region and p the
   length of the path taken (metres). ``final_distance`` is the horizontal distance from the
   stop position to the true object's surface.

In a home of several floors an episode is run on its floor's map: the robot does not change
floors, so an instance retrieved on another floor is unreachable (the next ranked one is tried);
each record then names its ``floor`` and each home's results add SR / SPL per floor.

``RUN_DIR/episodes.jsonl`` gets one record per episode, ``RUN_DIR/results.json`` the SR, SPL and
final distance per home and overall (episodes pooled), with the per-query retrieval latency.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.io import atomic_write, output_lock, prepare_out_dir
from simview.memory import encoding
from simview.memory.query import memory_encoder
from simview.memory.retrieve import retrieve
from simview.memory.store import Memory
from simview.nav.astar import astar, distance_field
from simview.nav.episodes import EpisodeSet, load_episodes
from simview.nav.goal import GoalConfig, check_success, goal_region
from simview.nav.metrics import spl, summarise
from simview.observe.freespace import FreeSpace, instance_floor
from simview.render.raycast import Renderer
from simview.scene.hm3d_io import load_scene
from simview.scene.types import Scene

log = logging.getLogger(__name__)

FORMAT = "simview-navigate/1"
METHODS = ("embedding", "keypoints")


@dataclass(frozen=True)
class NavConfig:
    """Settings of a navigation run.

    Attributes:
        method: ``"embedding"`` or ``"keypoints"``.
        verify: re-rank the embedding ranking by keypoint verification.
        verify_top: instances verified (N).
        verify_views: crops matched per instance (M; also the baseline's views per instance).
        verify_lambda: λ of score' = cos + λ·min(inliers, cap)/cap.
        verify_cap: inlier cap.
        features: ``"aliked"`` or ``"disk"``.
        keypoint_size: long side in pixels for matching.
        device: torch device for matching.
        max_fallback: ranked instances tried when a goal region is empty or unreachable.
        goal: success / goal-region geometry.
        batch_size: images per encoder forward pass.
        feature_cache: directory for cached keypoint features (None = in memory only).
    """

    method: str = "embedding"
    verify: bool = False
    verify_top: int = 5
    verify_views: int = 3
    verify_lambda: float = 1.0
    verify_cap: int = 50
    features: str = "aliked"
    keypoint_size: int = 256
    device: str = "cpu"
    max_fallback: int = 5
    goal: GoalConfig = field(default_factory=GoalConfig)
    batch_size: int = 32
    feature_cache: str | None = None

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.method not in METHODS:
            raise SimViewError(f"--method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.verify and self.method == "keypoints":
            raise SimViewError(
                "--verify re-ranks an embedding ranking; not with --method keypoints"
            )
        if self.max_fallback < 1:
            raise SimViewError(f"max_fallback must be >= 1, got {self.max_fallback}")
        validate.non_negative(self.verify_lambda, "--verify-lambda")
        validate.integer(self.verify_top, "--verify-top", min_value=1)
        validate.integer(self.verify_views, "--verify-views", min_value=1)
        validate.integer(self.verify_cap, "--verify-cap", min_value=1)
        validate.integer(self.batch_size, "--batch-size", min_value=1)

    @property
    def label(self) -> str:
        """Method label: ``embedding``, ``embedding+verify`` or ``keypoints``."""
        return "embedding+verify" if self.verify else self.method


@dataclass(frozen=True)
class Plan:
    """The path to one instance's goal region.

    Attributes:
        instance_id: the instance navigated to.
        rank: its rank in the retrieval (0 = top-1).
        cells: (row, col) cells from start to goal.
        length_m: path length in metres.
    """

    instance_id: int
    rank: int
    cells: list[tuple[int, int]]
    length_m: float


def plan_to_instances(
    free_space: FreeSpace,
    start_cell: tuple[int, int],
    ranked_ids: Sequence[int],
    region_of: Callable[[int], np.ndarray],
    max_fallback: int,
) -> Plan | None:
    """Plan to the first ranked instance whose goal region is reachable.

    The goal is the region cell with the smallest geodesic distance from the start (ties:
    smallest (row, col)); the path is A* to it.

    Args:
        free_space: the ``FreeSpace`` map.
        start_cell: (row, col) start.
        ranked_ids: instance ids best first.
        region_of: instance id → (n, 2) goal-region cells.
        max_fallback: ranked instances tried at most.

    Returns:
        The :class:`Plan`, or None when none of the tried instances is reachable.
    """
    grid = free_space.grid
    dist = distance_field(grid, [start_cell])
    for rank, iid in enumerate(list(ranked_ids)[:max_fallback]):
        reg = np.asarray(region_of(int(iid)), np.int64).reshape(-1, 2)
        if len(reg) == 0:
            continue
        d = dist[reg[:, 0], reg[:, 1]]
        if not np.isfinite(d).any():
            continue
        j = np.lexsort((reg[:, 1], reg[:, 0], d))[0]
        goal = (int(reg[j, 0]), int(reg[j, 1]))
        res = astar(grid, start_cell, goal)
        if res is None:  # cannot happen when d is finite; kept as a guard
            continue
        cells, cost = res
        return Plan(int(iid), rank, cells, cost * free_space.cell)
    return None


def _waypoints(free_space: FreeSpace, cells: list[tuple[int, int]]) -> list[list[float]]:
    """World (x, z) of the path's end points and turns (straight runs collapsed)."""
    if not cells:
        return []
    keep = [0]
    for k in range(1, len(cells) - 1):
        d0 = (cells[k][0] - cells[k - 1][0], cells[k][1] - cells[k - 1][1])
        d1 = (cells[k + 1][0] - cells[k][0], cells[k + 1][1] - cells[k][1])
        if d0 != d1:
            keep.append(k)
    if len(cells) > 1:
        keep.append(len(cells) - 1)
    out = []
    for k in keep:
        x, z = free_space.cell_to_world(*cells[k])
        out.append([round(float(x), 4), round(float(z), 4)])
    return out


def _rankings(
    memory: Memory, crops: list[str], cfg: NavConfig
) -> tuple[list[list[int]], list[float], dict[str, Any]]:
    """Ranked instance ids per query, per-query latency (s) and details."""
    # Keypoint verification is an optional extra (torch + LightGlue); imported only when used.
    from simview.verify.keypoints import KeypointConfig, KeypointMatcher
    from simview.verify.rerank import (
        VerifyConfig,
        check_memory_crops,
        keypoint_rankings,
        verify_rankings,
    )

    n = len(crops)
    matcher = None
    if cfg.verify or cfg.method == "keypoints":
        check_memory_crops(memory)  # before any model is built
        kcfg = KeypointConfig(features=cfg.features, size=cfg.keypoint_size, device=cfg.device)
        cache = Path(cfg.feature_cache) if cfg.feature_cache else None
        matcher = KeypointMatcher(kcfg, cache)
    if cfg.method == "keypoints":
        assert matcher is not None
        res = keypoint_rankings(memory, crops, cfg.verify_views, matcher)
        return [r.ids() for r in res], [r.seconds for r in res], {"keypoints": matcher.describe()}
    enc = memory_encoder(memory)
    t0 = time.perf_counter()
    q = encoding.embed(enc, crops, batch_size=cfg.batch_size)
    rankings = retrieve(memory, q, top_k=1)
    per = (time.perf_counter() - t0) / max(n, 1)
    if not cfg.verify:
        return [[r.instance_id for r in rk.instances] for rk in rankings], [per] * n, {}
    vcfg = VerifyConfig(
        top_n=cfg.verify_top,
        per_instance=cfg.verify_views,
        lam=cfg.verify_lambda,
        cap=cfg.verify_cap,
    )
    ver = verify_rankings(memory, crops, q, rankings, vcfg, matcher)
    assert matcher is not None
    return [r.ids() for r in ver], [per + r.seconds for r in ver], {"keypoints": matcher.describe()}


def navigate_home(
    memory: Memory,
    episodes: EpisodeSet,
    cfg: NavConfig,
    *,
    progress: Callable[[str], None] | None = None,
    built_map: BuiltMap | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run every episode of one home.

    Args:
        memory: the home's :class:`~simview.memory.Memory`.
        episodes: its loaded :class:`~simview.nav.episodes.EpisodeSet`.
        cfg: method and geometry.
        progress: called with a line per stage.
        built_map: the memory is of a map the robot built (docs/mapping.md): the goal regions of
            the instances it retrieves are computed on that map, success still on the true scene.

    Returns:
        (one record per episode, details: latency, keypoint stats).

    Raises:
        SimViewError: the memory is of another scene, or a goal instance is missing from the map.
    """
    say = progress or (lambda s: None)
    scenes = {s.scene for s in memory.header.sources}
    if episodes.scene not in scenes:
        raise SimViewError(
            f"the memory is of scene(s) {sorted(map(str, scenes))} but the episodes in "
            f"{episodes.dir} are of {episodes.scene!r}; pair each memory with its home's episodes"
        )
    sd = episodes.doc.get("scene_dir")
    if not sd or not Path(sd).exists():
        raise SimViewError(
            f"{episodes.dir}: the scene {sd!r} is not available; it is needed to score"
        )
    scene = load_scene(sd)
    for ep in episodes.episodes:
        if ep.goal_instance_id not in scene.instances or (
            built_map is None and ep.goal_instance_id not in memory.instances
        ):
            where = "scene" if ep.goal_instance_id not in scene.instances else "memory"
            raise SimViewError(
                f"episode {ep.episode_id} in {episodes.dir}: goal instance {ep.goal_instance_id} "
                f"is missing from the map ({where}); regenerate the episodes for this home"
            )
    floors = episodes.floors or [episodes.free_space]
    several = len(floors) > 1
    renderer = Renderer(scene, shading=False)
    say(f"[{episodes.scene}] retrieve ({cfg.label}) {len(episodes.episodes)} goal images ...")
    ranked, latency, details = _rankings(memory, [e.goal_crop for e in episodes.episodes], cfg)
    regions: dict[int, np.ndarray] = {}

    def region_of(iid: int) -> np.ndarray:
        """The goal region of an instance, on its own floor's map."""
        if iid not in regions:
            regions[iid] = (
                episodes.regions[iid]
                if iid in episodes.regions
                else goal_region(scene, instance_floor(scene, floors, iid), iid, renderer, cfg.goal)
            )
        return regions[iid]

    nav_scene, nav_region_of = scene, region_of
    if built_map is not None:
        nav_scene = built_map.scene
        nav_renderer = Renderer(nav_scene, shading=False)
        built_regions: dict[int, np.ndarray] = {}

        def built_region_of(iid: int) -> np.ndarray:
            """The goal region of a built instance, on the built map (robot's own knowledge)."""
            if iid not in built_regions:
                fl = instance_floor(nav_scene, floors, iid)
                built_regions[iid] = goal_region(nav_scene, fl, iid, nav_renderer, cfg.goal)
            return built_regions[iid]

        nav_region_of = built_region_of

    def region_on(floor: int) -> Callable[[int], np.ndarray]:
        """Goal regions reachable on one floor: other floors' instances have none."""

        def on_floor(iid: int) -> np.ndarray:
            if several and instance_floor(nav_scene, floors, iid).floor != floor:
                return np.zeros((0, 2), np.int64)
            return nav_region_of(iid)

        return on_floor

    true_fields: dict[int, np.ndarray] = {}
    records = []
    say(f"[{episodes.scene}] plan and follow ...")
    for ep, ids, lat in zip(episodes.episodes, ranked, latency, strict=True):
        fs = floors[ep.floor]
        x, _, z = ep.start_position
        r, c = fs.world_to_cell(x, z)
        start = (int(r), int(c))
        plan = plan_to_instances(fs, start, ids, region_on(ep.floor), cfg.max_fallback)
        cells = plan.cells if plan is not None else [start]
        taken = plan.length_m if plan is not None else 0.0
        fx, fz = fs.cell_to_world(*cells[-1])
        ok, dist, vis = check_success(
            scene, renderer, ep.goal_instance_id, (float(fx), float(fz)), fs.floor_y, cfg.goal
        )
        tid = ep.goal_instance_id
        if tid not in true_fields:
            reg = region_of(tid)
            true_fields[tid] = distance_field(fs.grid, [(int(a), int(b)) for a, b in reg])
        g_final = float(true_fields[tid][cells[-1]] * fs.cell)
        shortest = ep.geodesic_distance
        records.append(
            {
                "home": episodes.scene,
                "episode_id": ep.episode_id,
                "method": cfg.label,
                "goal_instance_id": tid,
                "goal_category": ep.goal_category,
                "retrieved_instance_id": int(ids[0]) if ids else -1,
                "retrieved_correct": bool(ids and _as_true(ids[0], built_map) == tid),
                "navigated_instance_id": plan.instance_id if plan is not None else -1,
                "fallback_rank": plan.rank if plan is not None else -1,
                "success": ok,
                "spl": spl(ok, shortest, taken),
                "shortest_m": shortest,
                "path_m": taken,
                "final_position": [float(fx), float(fs.floor_y), float(fz)],
                "final_distance": dist,
                "final_visible": vis,
                "final_geodesic": g_final if math.isfinite(g_final) else None,
                "latency_s": lat,
                "start_position": list(ep.start_position),
                "path": _waypoints(fs, cells),
                **({"floor": ep.floor} if several else {}),
            }
        )
    return records, details


@dataclass(frozen=True)
class BuiltMap:
    """A map the robot built itself, and its instances' ground-truth matches.

    Attributes:
        scene: the built map (same world frame as the true scene).
        to_true: built instance id → the ground-truth instance matched to it (0 = none).
    """

    scene: Scene
    to_true: dict[int, int]


def _as_true(iid: int, built_map: BuiltMap | None) -> int:
    return iid if built_map is None else built_map.to_true.get(int(iid), 0)


def summary(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """SR, SPL, mean final distance (``simview.nav.metrics.summarise``) plus retrieval accuracy.

    Records of several-floor homes (with a ``floor``) add ``floors``: the same per floor.
    """
    s = _pooled(records)
    floors = sorted({int(r["floor"]) for r in records if "floor" in r})
    if floors:
        s["floors"] = {str(k): _pooled([r for r in records if r.get("floor") == k]) for k in floors}
    return s


def _pooled(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    s: dict[str, Any] = summarise(
        [bool(r["success"]) for r in records],
        [float(r["spl"]) for r in records],
        [float(r["final_distance"]) for r in records],
    )
    if records:
        s["retrieval_top1"] = float(np.mean([bool(r["retrieved_correct"]) for r in records]))
        s["latency_ms"] = float(np.mean([r["latency_s"] for r in records]) * 1000.0)
    return s


def run_navigation(
    mem_dirs: Sequence[Path],
    ep_dirs: Sequence[Path],
    out_dir: Path,
    cfg: NavConfig | None = None,
    *,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
    built_maps: Sequence[BuiltMap] | None = None,
) -> dict[str, Any]:
    """Navigate every episode of every (memory, episode directory) pair; write RUN_DIR.

    Args:
        mem_dirs: one memory directory per home.
        ep_dirs: the episode directory of each home (same order).
        out_dir: the run directory (``results.json``, ``episodes.jsonl``).
        cfg: the method.
        overwrite: replace an existing run directory's results.
        progress: called with a line per stage.
        built_maps: per home, the built map its memory is of (see :func:`navigate_home`).

    Returns:
        The ``results.json`` document.

    Raises:
        SimViewError: mismatched arguments or any bad input (before anything is written).
    """
    cfg = cfg or NavConfig()
    if len(mem_dirs) != len(ep_dirs) or not mem_dirs:
        raise SimViewError(
            f"give one --episodes directory per memory ({len(mem_dirs)} memories, "
            f"{len(ep_dirs)} episode directories)"
        )
    out = Path(out_dir).expanduser().resolve()
    if (out / "results.json").is_file() and not overwrite:
        raise SimViewError(
            f"{out} already holds a navigation run; pass --overwrite or another --out"
        )
    # one writer per run directory: the lock is held from the first check to the last write
    with output_lock(out, "run directory"):
        return _run_navigation(mem_dirs, ep_dirs, out, cfg, progress, built_maps)


def _run_navigation(
    mem_dirs: Sequence[Path],
    ep_dirs: Sequence[Path],
    out: Path,
    cfg: NavConfig,
    progress: Callable[[str], None] | None,
    built_maps: Sequence[BuiltMap] | None = None,
) -> dict[str, Any]:
    t0 = time.perf_counter()
    homes = [(Memory.load(m), load_episodes(e)) for m, e in zip(mem_dirs, ep_dirs, strict=True)]
    all_recs: list[dict[str, Any]] = []
    per_home: dict[str, Any] = {}
    details: dict[str, Any] = {}
    for k, (mem, eps) in enumerate(homes):
        bm = built_maps[k] if built_maps is not None else None
        recs, det = navigate_home(mem, eps, cfg, progress=progress, built_map=bm)
        all_recs.extend(recs)
        per_home[eps.scene] = {
            **summary(recs),
            "memory": str(Path(mem_dirs[len(per_home)]).expanduser().resolve()),
            "episodes_dir": str(eps.dir),
            "encoder": mem.header.encoder,
        }
        details[eps.scene] = det
    prepare_out_dir(out, reuse=True, what="run directory")
    doc: dict[str, Any] = {
        "format": FORMAT,
        "method": cfg.label,
        "encoder": sorted({h["encoder"] for h in per_home.values()}),
        "homes": per_home,
        "overall": summary(all_recs),
        "config": asdict(cfg),
        "details": details,
        "seconds": round(time.perf_counter() - t0, 3),
        "definitions": {
            "success": f"stop within {cfg.goal.success_distance} m (horizontal) of the true "
            "object's surface and the object visible from the camera there",
            "spl": "success * shortest / max(path, shortest); shortest = geodesic distance from "
            "the start to the true goal region",
            "final_distance": "horizontal distance from the stop position to the true object's "
            "surface, metres",
            "overall": "episodes of all homes pooled",
        },
    }
    atomic_write(out / "episodes.jsonl", "".join(json.dumps(r) + "\n" for r in all_recs))
    atomic_write(out / "results.json", json.dumps(doc, indent=1) + "\n")
    return doc


def read_run(run_dir: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Read a run directory's ``results.json`` and ``episodes.jsonl``.

    Raises:
        SimViewError: when the files are missing.
    """
    d = Path(run_dir).expanduser().resolve()
    rp, ep = d / "results.json", d / "episodes.jsonl"
    if not rp.is_file() or not ep.is_file():
        raise SimViewError(f"{d}: no results.json + episodes.jsonl; run `simview navigate`")
    res = json.loads(rp.read_text())
    recs = [json.loads(line) for line in ep.read_text().splitlines() if line.strip()]
    return res, recs


__all__ = [
    "METHODS",
    "BuiltMap",
    "NavConfig",
    "Plan",
    "navigate_home",
    "plan_to_instances",
    "read_run",
    "run_navigation",
    "summary",
]
