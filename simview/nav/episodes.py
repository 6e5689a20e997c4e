"""InstanceImageNav-style episodes on a home's free-space map (Krantz et al., 2022).

An episode is a start pose (a free cell's centre on the floor + a yaw), a goal instance of one
of the six goal categories and one goal image of it. Distance, visibility and the goal region
are defined in :mod:`simview.nav.goal`; the **geodesic start distance** is the 8-connected
shortest-path length on the free grid (:func:`simview.nav.astar.distance_field`, no corner
cutting) from the start cell to the nearest goal-region cell, times the cell size; episodes keep
starts with ``min_distance ≤ d ≤ max_distance`` (1.5–15 m).

For each goal instance, ``per_instance`` starts are drawn uniformly among the eligible free cells
with ``numpy.random.default_rng([seed, instance_id])`` (yaw uniform in [0, 360)), so an instance's
episodes do not depend on the others. Goal images are rendered like ``simview queries`` does
(:func:`simview.observe.queries.sample_views`, away from the exploration points) or drawn from
an existing query directory (``queries_dir``). The episode directory (docs/navigation.md) holds
``episodes.json``, ``regions.npz``, ``free_space.npy/json/png``, ``images/`` and ``crops/``.

In a home of several floors an instance's episodes start on its floor
(:func:`simview.observe.freespace.instance_floor`), whose map holds its goal region; each
episode row then records its ``floor`` and the directory holds every floor's map
(``free_space_{k}.*``).
"""

from __future__ import annotations

import io
import json
import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.io import StagedDir, atomic_write, write_png
from simview.nav.astar import distance_field
from simview.nav.goal import GoalConfig, goal_region, instance_triangles, surface_distance_xz
from simview.observe.crops import crop_square, square_box
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_floors, instance_floor
from simview.observe.queries import QueryConfig, exploration_points_per_floor, sample_views
from simview.observe.table import read_queries
from simview.render.raycast import Renderer
from simview.scene.hm3d_io import load_scene
from simview.scene.types import GOAL_CATEGORIES, Scene

log = logging.getLogger(__name__)

FORMAT = "simview-episodes/1"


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
        validate.non_negative(self.min_distance, "--min-distance (metres)")
        validate.positive(self.max_distance, "--max-distance (metres)")
        validate.frame_size(self.image_size, self.image_size, "image size")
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
        floor: the floor of the start and the goal (0 = the lowest).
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
    floor: int = 0


# ------------------------------------------------------------------------------- homes


@dataclass
class Home:
    """What episodes are made on: the scene, its floors' free-space maps and exploration points.

    Attributes:
        scene: the map.
        scene_dir: where it was loaded from.
        floors: one free-space map per floor, lowest first.
        obs_dir: the observation directory, if any.
        points: (N, 2) exploration points (x, z) of each floor.
    """

    scene: Scene
    scene_dir: Path
    floors: list[FreeSpace]
    obs_dir: Path | None
    points: list[np.ndarray]

    @property
    def free_space(self) -> FreeSpace:
        """The map of floor 0."""
        return self.floors[0]


def load_home(home: Path) -> Home:
    """Load an observation directory (free space + instances.json) or a scene directory.

    An observation directory of ``simview explore`` gives its free-space map, its scene
    (``instances.json``'s ``scene_dir``) and its camera positions (kept away from goal images);
    a scene directory gets the free-space map of the default :class:`FreeSpaceConfig` and the
    exploration grid of ``simview explore``'s default spacing (0.30 m).

    Raises:
        SimViewError: when it is neither, or the scene is not available.
    """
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
        floors = FreeSpace.load_floors(h)
        obs = h if (h / "observations.parquet").is_file() else None
        pts, _ = exploration_points_per_floor(floors, obs, 0.30)
        return Home(scene, Path(sd).resolve(), floors, obs, pts)
    if h.is_dir() and any(h.glob("*.semantic.txt")):
        scene = load_scene(h)
        floors = compute_floors(scene, FreeSpaceConfig())
        pts, _ = exploration_points_per_floor(floors, None, 0.30)
        return Home(scene, h, floors, None, pts)
    raise SimViewError(
        f"{h} is neither an observation directory (free_space.json + instances.json from "
        "`simview explore`) nor a scene directory (NAME.semantic.txt)"
    )


# ------------------------------------------------------------------------------- episodes


def _query_rows(queries_dir: Path) -> dict[int, list[tuple[str, str]]]:
    """Instance id → (goal image, crop) absolute paths of a query directory's rows."""
    t = read_queries(queries_dir, columns=("instance_id", "image", "crop"))
    out: dict[int, list[tuple[str, str]]] = {}
    images, crops = t.files("image"), t.files("crop")
    for iid, img, crop in zip(t.array("instance_id").tolist(), images, crops, strict=True):
        out.setdefault(int(iid), []).append((str(img.resolve()), str(crop.resolve())))
    return out


#: What an episode run writes (removed, in this order, by ``overwrite``).
EPISODE_FILES = (
    "episodes.json",
    "regions.npz",
    "free_space.npy",
    "free_space.json",
    "free_space.png",
    "free_space_*.npy",
    "free_space_*.json",
    "free_space_*.png",
    "images/*.png",
    "crops/*.png",
)


#: Names of the entries an episode directory holds (what ``--overwrite`` replaces).
EPISODE_ENTRIES = (
    "episodes.json",
    "regions.npz",
    "free_space.npy",
    "free_space.json",
    "free_space.png",
    "free_space_*.npy",
    "free_space_*.json",
    "free_space_*.png",
    "images",
    "crops",
)


def _stage(out: Path, overwrite: bool) -> StagedDir:
    """The episode directory, staged beside ``out`` and locked (:class:`simview.io.StagedDir`)."""
    stage = StagedDir(
        Path(out).expanduser().resolve(),
        overwrite=overwrite,
        marker="episodes.json",
        owned=EPISODE_ENTRIES,
        what="episode directory",
    ).open()
    (stage.tmp / "images").mkdir()
    (stage.tmp / "crops").mkdir()
    return stage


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
    cfg = cfg or EpisodeConfig()
    t0 = time.perf_counter()
    h = load_home(home)
    qrows = _query_rows(Path(queries_dir).resolve()) if queries_dir is not None else None
    stage = _stage(out_dir, overwrite)
    out = stage.tmp
    try:
        scene, floors = h.scene, h.floors
        several = len(floors) > 1
        renderer = Renderer(scene)
        ids = scene.ids_of(list(cfg.categories))
        if not ids:
            raise SimViewError(
                f"scene {scene.name!r} has no instance of {', '.join(cfg.categories)}"
            )
        regions: dict[str, np.ndarray] = {}
        episodes: list[dict[str, Any]] = []
        skipped: list[dict[str, Any]] = []
        qcfg = QueryConfig(
            per_instance=cfg.per_instance, seed=cfg.seed, size=cfg.image_size, workers=1
        )
        for iid in ids:
            cat = scene.category_of(iid)
            fs = instance_floor(scene, floors, iid)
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
                    skipped.append(
                        {"instance_id": iid, "category": cat, "reason": "no query image"}
                    )
                    continue
                sel = rng.choice(len(pool), size=len(pick), replace=len(pool) < len(pick))
                images: list[tuple[str, str] | tuple[np.ndarray, np.ndarray]] = [
                    pool[int(k)] for k in sel
                ]
            else:
                kept, _, _ = sample_views(scene, iid, fs, h.points[fs.floor], qcfg, renderer)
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
                        "start_distance": float(
                            surface_distance_xz(np.array([[x, z]], float), tri)[0]
                        ),
                        **({"floor": fs.floor} if several else {}),
                    }
                )
        if not episodes:
            raise SimViewError(
                f"no episode could be made on {scene.name!r}: {len(skipped)} goal instances "
                f"skipped ({', '.join(sorted({s['reason'] for s in skipped}))})"
            )
        for fs in floors:
            starts = np.array(
                [
                    [e["start_position"][0], e["start_position"][2]]
                    for e in episodes
                    if e.get("floor", 0) == fs.floor
                ]
            ).reshape(-1, 2)
            fs.save(out)
            fs.save_png(out / f"{fs.stem}.png", starts)
        buf = _npz_bytes(regions)
        atomic_write(out / "regions.npz", buf)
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
        if several:
            doc["definitions"]["floor"] = (
                "the floor of the start and the goal instance (0 = the lowest); an instance is on "
                "the floor just below its lowest point"
            )
            doc["floors"] = [
                {"floor": f.floor, "floor_y": f.floor_y, "free_area_m2": round(f.area_m2, 3)}
                for f in floors
            ]
        atomic_write(out / "episodes.json", json.dumps(doc, indent=1) + "\n")
    except BaseException:
        stage.abort()
        raise
    stage.commit()
    return doc


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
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
        free_space: the free-space map the episodes were made on (floor 0).
        regions: instance id → (n, 2) goal-region cells (on the instance's floor).
        floors: every floor's map, lowest first (``floors[0]`` is ``free_space``).
    """

    dir: Path
    doc: dict[str, Any]
    episodes: list[Episode]
    free_space: FreeSpace
    regions: dict[int, np.ndarray]
    floors: list[FreeSpace] = field(default_factory=list)

    def floor_map(self, episode: Episode) -> FreeSpace:
        """The map of an episode's floor."""
        return self.floors[episode.floor] if self.floors else self.free_space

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
    floors = FreeSpace.load_floors(d)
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
                floor=validate.integer(
                    row.get("floor", 0), "floor", min_value=0, max_value=len(floors) - 1
                ),
            )
        except (KeyError, TypeError, ValueError, SimViewError) as err:
            raise SimViewError(
                f"{p}: malformed episode {row.get('episode_id')!r} ({err})"
            ) from None
        x, _, z = ep.start_position
        if not bool(floors[ep.floor].is_free(x, z)):
            raise SimViewError(
                f"{p}: episode {ep.episode_id} starts at (x={x:.2f}, z={z:.2f}), which is not in "
                "the free space; regenerate the episodes with `simview episodes`"
            )
        if not Path(ep.goal_crop).is_file():
            raise SimViewError(f"{p}: episode {ep.episode_id}: goal crop {ep.goal_crop} is missing")
        eps.append(ep)
    if not eps:
        raise SimViewError(f"{p}: holds no episode")
    return EpisodeSet(d, doc, eps, floors[0], regions, floors)
