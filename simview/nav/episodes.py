"""InstanceImageNav-style episodes on a home's free-space map (Krantz et al., 2022).

An episode is a start pose (a free cell's centre on the floor + a yaw), a goal instance of one
of the six goal categories and one goal image of it. Definitions used here and by
:mod:`simview.nav.navigate`:

- **distance to an object** is *horizontal*: the x–z distance from a floor position to the
  object's triangles projected onto the floor plane (0 inside the footprint), computed exactly
  (:func:`surface_distance_xz`) — a ground robot's distance to an object, whatever its height;
- **visible from a position**: rays cast from the camera at ``camera_height`` above the floor
  towards ``n_samples`` points on the object (centroids of area-weighted triangles,
  :func:`simview.memory.goal.instance_samples`) hit the object first for at least a fraction
  ``min_visible`` of them (≥ 1 ray); all directions count (the robot may turn);
- **goal region** of an instance: the free cells within ``success_distance`` (1.0 m) of it from
  whose centre it is visible;
- **geodesic start distance**: 8-connected shortest-path length on the free grid
  (:func:`simview.nav.astar.distance_field`, no corner cutting) from the start cell to the
  nearest goal-region cell, times the cell size; episodes keep starts with
  ``min_distance ≤ d ≤ max_distance`` (1.5–15 m).

For each goal instance, ``per_instance`` starts are drawn uniformly among the eligible free cells
with ``numpy.random.default_rng([seed, instance_id])`` (yaw uniform in [0, 360)), so an instance's
episodes do not depend on the others. Goal images are rendered like ``simview queries`` does
(:func:`simview.observe.queries.sample_views`, away from the exploration points) or drawn from
an existing query directory (``queries_dir``). The episode directory (docs/navigation.md) holds
``episodes.json``, ``regions.npz``, ``free_space.npy/json/png``, ``images/`` and ``crops/``.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.io import atomic_write
from simview.nav.astar import distance_field
from simview.scene.types import GOAL_CATEGORIES, Scene

log = logging.getLogger(__name__)

FORMAT = "simview-episodes/1"


@dataclass(frozen=True)
class GoalConfig:
    """Goal-region / success geometry (shared by episodes and navigation).

    Attributes:
        success_distance: largest horizontal distance to the object's surface in metres.
        camera_height: eye height above the floor for the visibility test, metres.
        n_samples: sample points on the object for the visibility test.
        min_visible: fraction of the sample rays (≥ 1) that must hit the object first.
    """

    success_distance: float = 1.0
    camera_height: float = 1.31
    n_samples: int = 64
    min_visible: float = 0.1

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if not self.success_distance > 0:
            raise SimViewError(f"success distance must be > 0 m, got {self.success_distance}")
        if not self.camera_height > 0:
            raise SimViewError(f"camera height must be > 0 m, got {self.camera_height}")
        if self.n_samples < 1 or not 0 < self.min_visible <= 1:
            raise SimViewError("n_samples must be >= 1 and min_visible in (0, 1]")


@dataclass(frozen=True)
class EpisodeConfig:
    """Episode sampling (see the module docstring).

    Attributes:
        per_instance: episodes per goal instance.
        seed: random seed.
        min_distance: smallest geodesic start distance in metres.
        max_distance: largest geodesic start distance in metres.
        categories: goal categories.
        image_size: goal image side in pixels (when rendered).
        goal: goal-region geometry.
    """

    per_instance: int = 3
    seed: int = 0
    min_distance: float = 1.5
    max_distance: float = 15.0
    categories: tuple[str, ...] = GOAL_CATEGORIES
    image_size: int = 512
    goal: GoalConfig = field(default_factory=GoalConfig)

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.per_instance < 1:
            raise SimViewError(f"--per-instance must be >= 1, got {self.per_instance}")
        if not 0 <= self.min_distance < self.max_distance:
            raise SimViewError(
                f"start distances must satisfy 0 <= min < max, got "
                f"{self.min_distance}..{self.max_distance}"
            )


@dataclass(frozen=True)
class Episode:
    """One navigation episode (a row of ``episodes.json``).

    Attributes:
        episode_id: index in the episode file.
        goal_instance_id: the instance to find.
        goal_category: its category.
        start_position: (x, y, z) in metres (y = floor height).
        start_yaw_deg: heading (yaw 0 looks along -z, positive turns left), degrees.
        goal_image: absolute path of the full goal image.
        goal_crop: absolute path of its square object crop (what retrieval embeds).
        geodesic_distance: shortest-path length from the start to the goal region, metres.
        start_distance: horizontal distance from the start to the object's surface, metres.
    """

    episode_id: int
    goal_instance_id: int
    goal_category: str
    start_position: tuple[float, float, float]
    start_yaw_deg: float
    goal_image: str
    goal_crop: str
    geodesic_distance: float
    start_distance: float


# ------------------------------------------------------------------------------- geometry


def instance_triangles(scene: Scene, instance_id: int) -> np.ndarray:
    """(T, 3, 3) float64 triangles of an instance (empty when it has none)."""
    sel = np.flatnonzero(scene.face_instance == int(instance_id))
    return scene.vertices[scene.faces[sel]].astype(np.float64)


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (P, T) from points p (P, 2) to segments a→b (T, 2)."""
    ab = b - a  # (T, 2)
    ap = p[:, None, :] - a[None]  # (P, T, 2)
    den = np.maximum((ab * ab).sum(-1), 1e-18)
    t = np.clip((ap * ab[None]).sum(-1) / den, 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return np.sqrt((d * d).sum(-1))  # type: ignore[no-any-return]


def surface_distance_xz(
    points: np.ndarray, triangles: np.ndarray, chunk: int = 1 << 21
) -> np.ndarray:
    """Exact horizontal distance from floor points to the floor projection of triangles.

    Args:
        points: (P, 2) float (x, z) in metres.
        triangles: (T, 3, 3) float triangles in metres (y is dropped).
        chunk: most point × triangle pairs per step.

    Returns:
        (P,) float64 distances in metres (0 inside a projected triangle; inf when T = 0).
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    tri = np.asarray(triangles, np.float64)[:, :, [0, 2]]  # (T, 3, 2)
    out = np.full(len(p), np.inf)
    if len(tri) == 0 or len(p) == 0:
        return out
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    step = max(1, chunk // max(len(tri), 1))
    for s in range(0, len(p), step):
        q = p[s : s + step]
        d = np.minimum(np.minimum(_seg_dist(q, a, b), _seg_dist(q, b, c)), _seg_dist(q, c, a))

        def cross(u: np.ndarray, v: np.ndarray, q: np.ndarray = q) -> np.ndarray:
            return (v[None, :, 0] - u[None, :, 0]) * (q[:, None, 1] - u[None, :, 1]) - (
                v[None, :, 1] - u[None, :, 1]
            ) * (q[:, None, 0] - u[None, :, 0])

        sgn = np.sign(area2)[None]
        inside = (
            (np.abs(area2)[None] > 1e-12)
            & (cross(a, b) * sgn >= 0)
            & (cross(b, c) * sgn >= 0)
            & (cross(c, a) * sgn >= 0)
        )
        d[inside] = 0.0
        out[s : s + step] = d.min(axis=1)
    return out


def visible_from(
    scene: Scene,
    renderer: Any,
    instance_id: int,
    xz: np.ndarray,
    floor_y: float,
    goal: GoalConfig,
    samples: np.ndarray | None = None,
    batch: int = 512,
) -> np.ndarray:
    """Whether an instance is visible from the camera above floor points (see module docstring).

    Args:
        scene: the map.
        renderer: a :class:`~simview.render.Renderer` of ``scene``.
        instance_id: the object.
        xz: (P, 2) floor positions (x, z) in metres.
        floor_y: floor height in metres.
        goal: camera height, samples, visible fraction.
        samples: (S, 3) points on the object (default: :func:`instance_samples`, seed 0).
        batch: positions per ray-cast call.

    Returns:
        (P,) bool.
    """
    from simview.memory.goal import instance_samples

    pts = samples if samples is not None else instance_samples(scene, instance_id, goal.n_samples)
    p = np.asarray(xz, np.float64).reshape(-1, 2)
    out = np.zeros(len(p), bool)
    if len(pts) == 0 or len(p) == 0:
        return out
    need = max(1, math.ceil(goal.min_visible * len(pts)))
    eye_y = floor_y + goal.camera_height
    for s in range(0, len(p), batch):
        q = p[s : s + batch]
        eyes = np.stack([q[:, 0], np.full(len(q), eye_y), q[:, 1]], axis=1)
        d = pts[None] - eyes[:, None]
        d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-9)
        hits = renderer.cast(np.repeat(eyes, len(pts), axis=0), d.reshape(-1, 3))
        face = hits.face.reshape(len(q), len(pts))
        inst = np.where(face >= 0, scene.face_instance[np.maximum(face, 0)], 0)
        out[s : s + batch] = (inst == instance_id).sum(axis=1) >= need
    return out


def goal_region(
    scene: Scene, free_space: Any, instance_id: int, renderer: Any, goal: GoalConfig
) -> np.ndarray:
    """Free cells within ``success_distance`` of the instance from which it is visible.

    Returns:
        (n, 2) int64 cells (row, col), row-major order; empty when there is none.
    """
    tri = instance_triangles(scene, instance_id)
    if len(tri) == 0:
        return np.zeros((0, 2), np.int64)
    lo = tri.reshape(-1, 3).min(0) - goal.success_distance
    hi = tri.reshape(-1, 3).max(0) + goal.success_distance
    r0, c0 = free_space.world_to_cell(lo[0], lo[2])
    r1, c1 = free_space.world_to_cell(hi[0], hi[2])
    rows, cols = free_space.shape
    r0, r1 = max(int(r0), 0), min(int(r1), rows - 1)
    c0, c1 = max(int(c0), 0), min(int(c1), cols - 1)
    if r0 > r1 or c0 > c1:
        return np.zeros((0, 2), np.int64)
    sub = free_space.grid[r0 : r1 + 1, c0 : c1 + 1]
    rr, cc = np.nonzero(sub)
    rr, cc = rr + r0, cc + c0
    x, z = free_space.cell_to_world(rr, cc)
    xz = np.stack([x, z], axis=1)
    near = surface_distance_xz(xz, tri) <= goal.success_distance
    rr, cc, xz = rr[near], cc[near], xz[near]
    vis = visible_from(scene, renderer, instance_id, xz, free_space.floor_y, goal)
    return np.stack([rr[vis], cc[vis]], axis=1).astype(np.int64)


def check_success(
    scene: Scene,
    renderer: Any,
    instance_id: int,
    position_xz: tuple[float, float],
    floor_y: float,
    goal: GoalConfig,
) -> tuple[bool, float, bool]:
    """InstanceImageNav success at a stop position.

    Returns:
        (success, horizontal distance to the object's surface in metres, visible).
    """
    p = np.asarray([position_xz], np.float64)
    dist = float(surface_distance_xz(p, instance_triangles(scene, instance_id))[0])
    vis = bool(visible_from(scene, renderer, instance_id, p, floor_y, goal)[0])
    return bool(dist <= goal.success_distance and vis), dist, vis


# ------------------------------------------------------------------------------- homes


@dataclass
class Home:
    """What episodes are made on: the scene, its free-space map and exploration points."""

    scene: Scene
    scene_dir: Path
    free_space: Any
    obs_dir: Path | None
    points: np.ndarray


def load_home(home: Path) -> Home:
    """Load an observation directory (free space + instances.json) or a scene directory.

    An observation directory of ``simview explore`` gives its free-space map, its scene
    (``instances.json``'s ``scene_dir``) and its camera positions (kept away from goal images);
    a scene directory gets the free-space map of the default :class:`FreeSpaceConfig` and the
    exploration grid of ``simview explore``'s default spacing (0.30 m).

    Raises:
        SimViewError: when it is neither, or the scene is not available.
    """
    from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_free_space
    from simview.observe.queries import exploration_points_for
    from simview.scene.hm3d_io import load_scene

    h = Path(home).expanduser().resolve()
    if not h.exists():
        raise SimViewError(f"home {h} does not exist; pass an observation or scene directory")
    if (h / "free_space.json").is_file() and (h / "instances.json").is_file():
        meta = json.loads((h / "instances.json").read_text())
        sd = meta.get("scene_dir")
        if not sd or not Path(sd).exists():
            raise SimViewError(
                f"{h}/instances.json records no available scene_dir ({sd!r}); episodes need "
                "the scene mesh — pass the scene directory instead"
            )
        scene = load_scene(sd)
        fs = FreeSpace.load(h)
        obs = h if (h / "observations.parquet").is_file() else None
        pts, _ = exploration_points_for(fs, obs, 0.30)
        return Home(scene, Path(sd).resolve(), fs, obs, pts)
    if h.is_dir() and any(h.glob("*.semantic.txt")):
        scene = load_scene(h)
        fs = compute_free_space(scene, FreeSpaceConfig())
        pts, _ = exploration_points_for(fs, None, 0.30)
        return Home(scene, h, fs, None, pts)
    raise SimViewError(
        f"{h} is neither an observation directory (free_space.json + instances.json from "
        "`simview explore`) nor a scene directory (NAME.semantic.txt)"
    )


# ------------------------------------------------------------------------------- episodes


def _query_rows(queries_dir: Path) -> dict[int, list[tuple[str, str]]]:
    import pyarrow.parquet as pq

    t = queries_dir / "queries.parquet"
    if not t.is_file():
        raise SimViewError(f"{queries_dir}: no queries.parquet; pass a `simview queries` directory")
    tab = pq.read_table(t).to_pydict()
    out: dict[int, list[tuple[str, str]]] = {}
    for iid, img, crop in zip(tab["instance_id"], tab["image"], tab["crop"], strict=True):
        out.setdefault(int(iid), []).append(
            (str((queries_dir / img).resolve()), str((queries_dir / crop).resolve()))
        )
    return out


def _atomic_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, data)


def _prepare(out: Path, overwrite: bool) -> Path:
    out = Path(out).expanduser().resolve()
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise SimViewError(f"{out} is not empty; choose another --out or pass --overwrite")
        if not (out / "episodes.json").is_file():
            raise SimViewError(f"{out} is not an episode directory; refusing to overwrite it")
        shutil.rmtree(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "crops").mkdir(exist_ok=True)
    return out


def make_episodes(
    home: Path,
    out_dir: Path,
    cfg: EpisodeConfig | None = None,
    *,
    queries_dir: Path | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Sample episodes on a home and write an episode directory.

    Args:
        home: observation directory of ``simview explore`` or a scene directory.
        out_dir: output directory (empty unless ``overwrite``).
        cfg: sampling settings.
        queries_dir: take goal images from this query directory instead of rendering them.
        overwrite: replace a previous episode directory.

    Returns:
        The ``episodes.json`` document.

    Raises:
        SimViewError: bad home, bad output directory, or no episode could be made.
    """
    from simview.observe.crops import crop_square, square_box
    from simview.observe.queries import QueryConfig, sample_views
    from simview.observe.table import write_png
    from simview.render import Renderer

    cfg = cfg or EpisodeConfig()
    t0 = time.perf_counter()
    h = load_home(home)
    qrows = _query_rows(Path(queries_dir).resolve()) if queries_dir is not None else None
    out = _prepare(out_dir, overwrite)
    scene, fs = h.scene, h.free_space
    renderer = Renderer(scene)
    ids = scene.ids_of(list(cfg.categories))
    if not ids:
        raise SimViewError(f"scene {scene.name!r} has no instance of {', '.join(cfg.categories)}")
    regions: dict[str, np.ndarray] = {}
    episodes: list[dict[str, Any]] = []
    skipped: list[dict[str, Any]] = []
    qcfg = QueryConfig(per_instance=cfg.per_instance, seed=cfg.seed, size=cfg.image_size, workers=1)
    for iid in ids:
        cat = scene.category_of(iid)
        region = goal_region(scene, fs, iid, renderer, cfg.goal)
        regions[str(iid)] = region.astype(np.int32)
        if len(region) == 0:
            skipped.append({"instance_id": iid, "category": cat, "reason": "empty goal region"})
            continue
        dist = distance_field(fs.grid, [(int(a), int(b)) for a, b in region]) * fs.cell
        ok = np.isfinite(dist) & (dist >= cfg.min_distance) & (dist <= cfg.max_distance)
        cand = np.argwhere(ok)
        if len(cand) == 0:
            skipped.append({"instance_id": iid, "category": cat, "reason": "no start in range"})
            continue
        rng = np.random.default_rng([cfg.seed, iid])
        pick = cand[rng.choice(len(cand), size=min(cfg.per_instance, len(cand)), replace=False)]
        yaws = rng.uniform(0.0, 360.0, size=len(pick))
        if qrows is not None:
            pool = qrows.get(iid, [])
            if not pool:
                skipped.append({"instance_id": iid, "category": cat, "reason": "no query image"})
                continue
            sel = rng.choice(len(pool), size=len(pick), replace=len(pool) < len(pick))
            images: list[tuple[str, str] | tuple[np.ndarray, np.ndarray]] = [
                pool[int(k)] for k in sel
            ]
        else:
            kept, _, _ = sample_views(scene, iid, fs, h.points, qcfg, renderer)
            if not kept:
                skipped.append({"instance_id": iid, "category": cat, "reason": "no goal view"})
                continue
            images = [
                (rgb, crop_square(rgb, square_box(v.bbox)))
                for v, rgb in (kept[k % len(kept)] for k in range(len(pick)))
            ]
        tri = instance_triangles(scene, iid)
        for (r, c), yaw, (img, crop) in zip(pick.tolist(), yaws.tolist(), images, strict=True):
            eid = len(episodes)
            x, z = fs.cell_to_world(r, c)
            img_rel, crop_rel = f"images/ep_{eid:05d}.png", f"crops/ep_{eid:05d}.png"
            if isinstance(img, str):
                shutil.copyfile(img, out / img_rel)
                shutil.copyfile(str(crop), out / crop_rel)
            else:
                write_png(out / img_rel, img)
                write_png(out / crop_rel, np.asarray(crop))
            episodes.append(
                {
                    "episode_id": eid,
                    "goal_instance_id": int(iid),
                    "goal_category": cat,
                    "start_position": [float(x), float(fs.floor_y), float(z)],
                    "start_yaw_deg": round(float(yaw), 3),
                    "goal_image": img_rel,
                    "goal_crop": crop_rel,
                    "geodesic_distance": float(dist[r, c]),
                    "start_distance": float(surface_distance_xz(np.array([[x, z]], float), tri)[0]),
                }
            )
    if not episodes:
        raise SimViewError(
            f"no episode could be made on {scene.name!r}: {len(skipped)} goal instances skipped "
            f"({', '.join(sorted({s['reason'] for s in skipped}))})"
        )
    fs.save(out)
    starts = np.array([[e["start_position"][0], e["start_position"][2]] for e in episodes])
    fs.save_png(out / "free_space.png", starts)
    buf = _npz_bytes(regions)
    _atomic_bytes(out / "regions.npz", buf)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "scene": scene.name,
        "scene_dir": str(h.scene_dir),
        "home": str(Path(home).expanduser().resolve()),
        "goal_images": str(Path(queries_dir).resolve()) if queries_dir else "rendered",
        "episodes_total": len(episodes),
        "goal_instances": len(ids),
        "skipped": skipped,
        "config": asdict(cfg),
        "definitions": {
            "distance": "horizontal (x-z) distance to the object's triangles projected on "
            "the floor",
            "visible": "rays from camera_height to sample points on the object hit it first "
            "for >= min_visible of them",
            "goal_region": "free cells within success_distance of the object that see it",
            "geodesic_distance": "8-connected shortest path (no corner cutting) from the start "
            "cell to the nearest goal-region cell, metres",
        },
        "instances": [
            {
                "id": int(i),
                "category": ins.category,
                "bounds_min": [float(v) for v in ins.bounds_min],
                "bounds_max": [float(v) for v in ins.bounds_max],
            }
            for i, ins in sorted(scene.instances.items())
        ],
        "seconds": round(time.perf_counter() - t0, 3),
        "episodes": episodes,
    }
    _atomic_bytes(out / "episodes.json", (json.dumps(doc, indent=1) + "\n").encode())
    return doc


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    import io

    b = io.BytesIO()
    np.savez(b, **arrays)  # type: ignore[arg-type]
    return b.getvalue()


@dataclass
class EpisodeSet:
    """An episode directory, loaded and checked.

    Attributes:
        dir: the directory.
        doc: the ``episodes.json`` document.
        episodes: the episodes.
        free_space: the free-space map the episodes were made on.
        regions: instance id → (n, 2) goal-region cells.
    """

    dir: Path
    doc: dict[str, Any]
    episodes: list[Episode]
    free_space: Any
    regions: dict[int, np.ndarray]

    @property
    def scene(self) -> str:
        """Scene name."""
        return str(self.doc["scene"])


def load_episodes(ep_dir: Path) -> EpisodeSet:
    """Read and check an episode directory.

    Raises:
        SimViewError: a missing or malformed file, or an episode whose start is not in free
            space (one line naming the episode).
    """
    from simview.observe.freespace import FreeSpace

    d = Path(ep_dir).expanduser().resolve()
    p = d / "episodes.json"
    if not p.is_file():
        raise SimViewError(f"{d}: no episodes.json; run `simview episodes HOME --out {d}`")
    try:
        doc = json.loads(p.read_text())
    except ValueError as e:
        raise SimViewError(f"{p}: not valid JSON ({e})") from None
    if doc.get("format") != FORMAT:
        raise SimViewError(f"{p}: format {doc.get('format')!r} is not {FORMAT!r}")
    fs = FreeSpace.load(d)
    regions: dict[int, np.ndarray] = {}
    if (d / "regions.npz").is_file():
        with np.load(d / "regions.npz") as z:
            regions = {int(k): np.asarray(z[k], np.int64) for k in z.files}
    eps = []
    for row in doc.get("episodes", []):
        try:
            ep = Episode(
                episode_id=int(row["episode_id"]),
                goal_instance_id=int(row["goal_instance_id"]),
                goal_category=str(row["goal_category"]),
                start_position=tuple(float(v) for v in row["start_position"]),  # type: ignore[arg-type]
                start_yaw_deg=float(row["start_yaw_deg"]),
                goal_image=str((d / row["goal_image"]).resolve()),
                goal_crop=str((d / row["goal_crop"]).resolve()),
                geodesic_distance=float(row["geodesic_distance"]),
                start_distance=float(row.get("start_distance", math.nan)),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SimViewError(
                f"{p}: malformed episode {row.get('episode_id')!r} ({err})"
            ) from None
        x, _, z = ep.start_position
        if not bool(fs.is_free(x, z)):
            raise SimViewError(
                f"{p}: episode {ep.episode_id} starts at (x={x:.2f}, z={z:.2f}), which is not in "
                "the free space; regenerate the episodes with `simview episodes`"
            )
        if not Path(ep.goal_crop).is_file():
            raise SimViewError(f"{p}: episode {ep.episode_id}: goal crop {ep.goal_crop} is missing")
        eps.append(ep)
    if not eps:
        raise SimViewError(f"{p}: holds no episode")
    return EpisodeSet(d, doc, eps, fs, regions)
