"""Goal (query) images like InstanceImageNav's, for every instance of the goal categories.

For each instance, candidate views are drawn with a per-instance generator
``numpy.random.default_rng([seed, instance_id])`` (so results do not depend on the order or the
number of workers), until ``per_instance`` views are kept or ``max_attempts`` candidates were drawn:

- HFOV uniform in ``hfov_range`` degrees; image ``size`` × ``size``;
- camera height uniform in ``height_range`` metres above the floor;
- horizontal (x–z) distance from the object centre (the centre of its bounding box) uniform in
  ``distance_range`` metres, bearing uniform in [0, 2π);
- the camera looks at the object centre, then turns by a yaw and a pitch offset each uniform in
  ``±offset_deg``;
- the camera position must be in free space and at least ``min_point_distance`` metres (in x–z)
  from every exploration point (so no goal image is taken where the robot stood);
- kept only when the object's mask passes the crop filters (area ≥ ``min_area``, shorter box side
  ≥ ``min_side``) and visibility = (object pixels in the full render) / (object pixels when the
  object is rendered alone with the same camera) ≥ ``min_visibility``.

The crop of a query is cut exactly like an observation crop (:mod:`simview.observe.crops`).

In a scene of several floors, an instance's views are drawn on its floor
(:func:`simview.observe.freespace.instance_floor`): in that floor's free space, the
camera height above that floor, away from that floor's exploration points.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.observe.crops import CropConfig, crop_square, detect, square_box
from simview.observe.explore import exploration_points
from simview.observe.freespace import (
    FreeSpace,
    FreeSpaceConfig,
    compute_floors,
    floor_of,
    instance_floor,
)
from simview.observe.table import (
    ObservationRecord,
    ObservationWriter,
    instances_json,
    read_observations,
    write_png,
)
from simview.observe.workers import ordered_map
from simview.render.camera import Camera, Pose
from simview.render.lighting import LIGHTING_MODES, PhotoVariation
from simview.render.raycast import Renderer
from simview.scene.types import GOAL_CATEGORIES, Scene

log = logging.getLogger(__name__)

#: Why candidate views are rejected (counted in ``summary.json["rejected"]``).
REJECT_REASONS = ("not_free", "on_point", "too_small", "occluded")


@dataclass(frozen=True)
class QueryConfig:
    """Query-image sampling (see the module docstring).

    Attributes:
        per_instance: goal images wanted per instance (K).
        seed: random seed.
        size: image width = height in pixels.
        hfov_range: (low, high) horizontal field of view in degrees.
        height_range: (low, high) camera height above the floor in metres.
        distance_range: (low, high) horizontal distance to the object centre in metres.
        offset_deg: largest yaw / pitch offset from looking straight at the centre, degrees.
        min_visibility: smallest unoccluded fraction of the object's pixels.
        min_point_distance: smallest x–z distance to an exploration point in metres.
        max_attempts: candidate views drawn per instance at most.
        categories: categories that get queries.
        workers: worker processes (1 = in-process).
        compress_level: PNG compression level.
        lighting: the renderer's lighting mode for goal images (as for observations).
        photo_variation: vary exposure and white balance per goal image (seeded by ``seed``,
            the instance id and the image's number, :func:`query_seed`).
        spacing: exploration grid spacing used when no observation table gives the points.
        free_space: robot / grid parameters (when the map is computed here).
        crops: crop filters (as for observations).
    """

    per_instance: int = 10
    seed: int = 0
    size: int = 512
    hfov_range: tuple[float, float] = (60.0, 120.0)
    height_range: tuple[float, float] = (0.8, 1.5)
    distance_range: tuple[float, float] = (0.5, 2.4)
    offset_deg: float = 5.0
    min_visibility: float = 0.7
    min_point_distance: float = 0.05
    max_attempts: int = 400
    categories: tuple[str, ...] = GOAL_CATEGORIES
    workers: int = 2
    compress_level: int = 1
    lighting: str = "rooms"
    photo_variation: bool = True
    spacing: float = 0.30
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)
    crops: CropConfig = field(default_factory=CropConfig)

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.lighting not in LIGHTING_MODES:
            raise SimViewError(
                f"lighting must be one of {', '.join(LIGHTING_MODES)}, got {self.lighting!r}"
            )
        if self.per_instance < 1:
            raise SimViewError(f"--per-instance must be >= 1, got {self.per_instance}")
        if self.max_attempts < self.per_instance:
            raise SimViewError("max_attempts must be >= per_instance")
        for name, (lo, hi) in (
            ("hfov_range", self.hfov_range),
            ("height_range", self.height_range),
            ("distance_range", self.distance_range),
        ):
            validate.positive(lo, f"{name} low")
            validate.positive(hi, f"{name} high")
            if not 0 < lo <= hi:
                raise SimViewError(f"{name} must satisfy 0 < low <= high, got {(lo, hi)}")
        if not self.hfov_range[1] < 180:
            raise SimViewError("hfov_range must stay below 180 degrees")
        validate.finite(self.min_visibility, "min_visibility")
        if not 0 <= self.min_visibility <= 1:
            raise SimViewError(f"min_visibility must be in [0, 1], got {self.min_visibility}")
        if self.workers < 1:
            raise SimViewError(f"--workers must be >= 1, got {self.workers}")
        validate.positive(self.spacing, "--spacing (metres)")
        validate.finite(self.offset_deg, "offset_deg")
        validate.non_negative(self.min_point_distance, "min_point_distance")
        validate.frame_size(self.size, self.size, "--size")
        Camera(self.size, self.size, self.hfov_range[0])


@dataclass(frozen=True)
class QueryView:
    """One kept goal view of an instance (before ids are assigned)."""

    instance_id: int
    category: str
    pose: Pose
    hfov: float
    bbox: tuple[int, int, int, int]
    mask_area: int
    truncated: bool
    visibility: float
    attempt: int


def subscene(scene: Scene, instance_id: int) -> Scene:
    """A scene holding only one instance's triangles (same appearance, re-indexed vertices)."""
    sel = np.nonzero(scene.face_instance == instance_id)[0]
    if len(sel) == 0:
        raise SimViewError(f"instance {instance_id} has no triangles in scene {scene.name!r}")
    faces = scene.faces[sel]
    used, inv = np.unique(faces.ravel(), return_inverse=True)
    return Scene(
        name=f"{scene.name}#{instance_id}",
        vertices=scene.vertices[used],
        faces=inv.reshape(-1, 3).astype(np.int32),
        face_instance=scene.face_instance[sel],
        instances={instance_id: scene.instances[instance_id]}
        if instance_id in scene.instances
        else {},
        face_material=scene.face_material[sel],
        materials=scene.materials,
        uvs=scene.uvs[used] if scene.uvs is not None else None,
        vertex_colors=scene.vertex_colors[used] if scene.vertex_colors is not None else None,
    )


def object_centre(scene: Scene, instance_id: int) -> np.ndarray:
    """(3,) centre of the instance's axis-aligned bounding box in metres."""
    ins = scene.instances[instance_id]
    return (np.asarray(ins.bounds_min) + np.asarray(ins.bounds_max)) / 2.0


def _far_from_points(x: float, z: float, points: np.ndarray, dmin: float) -> bool:
    if len(points) == 0:
        return True
    d2 = (points[:, 0] - x) ** 2 + (points[:, 1] - z) ** 2
    return bool(d2.min() >= dmin * dmin)


# ---- worker side -----------------------------------------------------------------------------

_W: dict[str, object] = {}


def _init_worker(
    scene: Scene,
    floors: list[FreeSpace],
    points: list[np.ndarray],
    cfg: QueryConfig,
    out_dir: Path,
) -> None:
    _W.update(
        renderer=query_renderer(scene, cfg),
        scene=scene,
        floors=floors,
        points=points,
        cfg=cfg,
        dir=out_dir,
    )


def query_renderer(scene: Scene, cfg: QueryConfig) -> Renderer:
    """The renderer of goal images: ``cfg``'s lighting and camera variation."""
    photo = PhotoVariation() if cfg.photo_variation else None
    return Renderer(scene, lighting=cfg.lighting, photo=photo)


def query_seed(cfg: QueryConfig, instance_id: int, k: int) -> tuple[int, int, int]:
    """Seed of the camera variation of an instance's ``k``-th goal image (``images/{id}_{k}``)."""
    return (cfg.seed, instance_id, k)


def _floor_index(scene: Scene, floors: list[FreeSpace], instance_id: int) -> int:
    """Index in ``floors`` (lowest first, as computed or loaded) of an instance's floor."""
    return 0 if len(floors) == 1 else instance_floor(scene, floors, instance_id).floor


def sample_views(
    scene: Scene,
    instance_id: int,
    fs: FreeSpace,
    points: np.ndarray,
    cfg: QueryConfig,
    renderer: object | None = None,
) -> tuple[list[tuple[QueryView, np.ndarray]], int, dict[str, int]]:
    """Draw candidate views of one instance until K are kept or attempts run out.

    Args:
        scene: the map.
        instance_id: target instance.
        fs: free-space map.
        points: (N, 2) exploration points (x, z).
        cfg: sampling parameters.
        renderer: a :class:`~simview.render.Renderer` of ``scene`` to reuse (default
            :func:`query_renderer`).

    Returns:
        ([(view, rgb (size, size, 3) uint8)], attempts made, rejections by reason — see
        :data:`REJECT_REASONS`).
    """
    full = renderer if isinstance(renderer, Renderer) else query_renderer(scene, cfg)
    alone = Renderer(subscene(scene, instance_id), shading=False)
    cats = {i: ins.category for i, ins in scene.instances.items()}
    rng = np.random.default_rng([cfg.seed, instance_id])
    centre = object_centre(scene, instance_id)
    kept: list[tuple[QueryView, np.ndarray]] = []
    attempts = 0
    rejected = dict.fromkeys(REJECT_REASONS, 0)
    while len(kept) < cfg.per_instance and attempts < cfg.max_attempts:
        attempts += 1
        hfov = float(rng.uniform(*cfg.hfov_range))
        h = float(rng.uniform(*cfg.height_range))
        dist = float(rng.uniform(*cfg.distance_range))
        bearing = float(rng.uniform(0.0, 2.0 * math.pi))
        dyaw, dpitch = (float(v) for v in rng.uniform(-cfg.offset_deg, cfg.offset_deg, 2))
        x = float(centre[0] + dist * math.cos(bearing))
        z = float(centre[2] + dist * math.sin(bearing))
        if not fs.is_free(x, z):
            rejected["not_free"] += 1
            continue
        if not _far_from_points(x, z, points, cfg.min_point_distance):
            rejected["on_point"] += 1
            continue
        pos = np.array([x, fs.floor_y + h, z])
        fwd = centre - pos
        yaw = math.degrees(math.atan2(-fwd[0], -fwd[2]))
        pitch = math.degrees(math.atan2(fwd[1], math.hypot(fwd[0], fwd[2])))
        pitch = max(-89.0, min(89.0, pitch + dpitch))
        pose = Pose.from_yaw_pitch(pos, yaw + dyaw, pitch)
        cam = Camera(cfg.size, cfg.size, hfov)
        # colour (the costly part when lit) only for views that are kept
        dets = detect(full.render_ids(cam, pose), cats, cfg.crops, only=instance_id)
        if not dets:
            rejected["too_small"] += 1
            continue
        n_alone = int((alone.render_ids(cam, pose) == instance_id).sum())
        vis = dets[0].mask_area / max(n_alone, 1)
        if vis < cfg.min_visibility:
            rejected["occluded"] += 1
            continue
        d = dets[0]
        view = QueryView(
            instance_id,
            d.category,
            pose,
            hfov,
            d.bbox,
            d.mask_area,
            d.truncated,
            float(vis),
            attempts,
        )
        seed = query_seed(cfg, instance_id, len(kept))
        kept.append((view, full.render(cam, pose, seed=seed).rgb))
    return kept, attempts, rejected


def _do_instance(
    instance_id: int,
) -> tuple[int, list[tuple[QueryView, str, str]], int, dict[str, int]]:
    scene, floors, points, cfg, out_dir = (
        _W[k] for k in ("scene", "floors", "points", "cfg", "dir")
    )
    assert isinstance(scene, Scene) and isinstance(floors, list) and isinstance(cfg, QueryConfig)
    assert isinstance(points, list) and isinstance(out_dir, Path)
    k = _floor_index(scene, floors, instance_id)
    kept, attempts, rejected = sample_views(
        scene, instance_id, floors[k], points[k], cfg, _W["renderer"]
    )
    out = []
    for k, (view, rgb) in enumerate(kept):
        name = f"{instance_id}_{k:03d}"
        img_rel, crop_rel = f"images/{name}.png", f"crops/{name}.png"
        write_png(out_dir / img_rel, rgb, cfg.compress_level)
        write_png(out_dir / crop_rel, crop_square(rgb, square_box(view.bbox)), cfg.compress_level)
        out.append((view, img_rel, crop_rel))
    return instance_id, out, attempts, rejected


def _filled(conf: dict[str, object]) -> str:
    return ", with fill points" if conf.get("fill") else ""


def exploration_points_for(
    fs: FreeSpace, obs_dir: str | os.PathLike[str] | None, spacing: float
) -> tuple[np.ndarray, str]:
    """Exploration points (N, 2) x–z to keep away from, and where they came from.

    With an observation directory, its table's camera positions; else the grid that
    :func:`simview.observe.explore.exploration_points` lays with ``spacing``.
    """
    if obs_dir is None:
        return exploration_points(fs, spacing), f"exploration grid, spacing {spacing} m"
    t = read_observations(obs_dir)
    xz = np.stack([t.array("pos_x"), t.array("pos_z")], axis=1)
    pts = [xz.astype(np.float64)]
    src = f"camera positions in {Path(obs_dir).resolve()}"
    summ = Path(obs_dir) / "summary.json"
    if summ.is_file():
        conf = json.loads(summ.read_text()).get("config") or {}
        if "spacing" in conf:
            pts.append(exploration_points(fs, float(conf["spacing"]), bool(conf.get("fill"))))
            src += f" + its exploration grid (spacing {conf['spacing']} m{_filled(conf)})"
    return np.unique(np.concatenate(pts), axis=0), src


def exploration_points_per_floor(
    floors: list[FreeSpace], obs_dir: str | os.PathLike[str] | None, spacing: float
) -> tuple[list[np.ndarray], str]:
    """:func:`exploration_points_for` of each floor (camera positions go to the floor below).

    With one floor, exactly ``[exploration_points_for(floor, obs_dir, spacing)]``.
    """
    if len(floors) == 1:
        only, src = exploration_points_for(floors[0], obs_dir, spacing)
        return [only], src
    if obs_dir is None:
        grids = [exploration_points(f, spacing) for f in floors]
        return grids, f"exploration grid of each floor, spacing {spacing} m"
    t = read_observations(obs_dir)
    xz = np.stack([t.array("pos_x"), t.array("pos_z")], axis=1).astype(np.float64)
    on = np.array([floor_of(floors, float(y), 0.0).floor for y in t.array("pos_y")], np.int64)
    out = [[xz[on == f.floor]] for f in floors]
    src = f"camera positions in {Path(obs_dir).resolve()}"
    summ = Path(obs_dir) / "summary.json"
    if summ.is_file():
        conf = json.loads(summ.read_text()).get("config") or {}
        if "spacing" in conf:
            for mine, f in zip(out, floors, strict=True):
                mine.append(exploration_points(f, float(conf["spacing"]), bool(conf.get("fill"))))
            src += f" + its exploration grid (spacing {conf['spacing']} m{_filled(conf)})"
    return [np.unique(np.concatenate(p), axis=0) for p in out], src


def make_queries(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    cfg: QueryConfig | None = None,
    *,
    scene_dir: str | os.PathLike[str] | None = None,
    obs_dir: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    progress: bool = False,
) -> dict[str, object]:
    """Render goal images for every goal-category instance and write a query directory.

    Args:
        scene: the map.
        out_dir: output directory (empty unless ``overwrite``).
        cfg: sampling parameters.
        scene_dir: where the scene came from (recorded).
        obs_dir: an observation directory whose free-space map and camera positions are used.
        overwrite: clear a previous run's outputs.
        progress: tqdm progress bar over instances.

    Returns:
        The ``summary.json`` document.

    Raises:
        SimViewError: bad output directory, no free space, no goal-category instance.
    """
    from tqdm import tqdm

    cfg = cfg or QueryConfig()
    t0 = time.perf_counter()
    writer = ObservationWriter(
        out_dir, queries=True, overwrite=overwrite, compress_level=cfg.compress_level
    )
    try:
        out = writer.dir
        if obs_dir is not None and (Path(obs_dir) / "free_space.json").is_file():
            floors = FreeSpace.load_floors(obs_dir)
        else:
            floors = compute_floors(scene, cfg.free_space)
        points, points_from = exploration_points_per_floor(floors, obs_dir, cfg.spacing)
        ids = scene.ids_of(list(cfg.categories))
        if not ids:
            raise SimViewError(
                f"scene {scene.name!r} has no instance of the goal categories "
                f"{', '.join(cfg.categories)}"
            )
        results: dict[int, tuple[list[tuple[QueryView, str, str]], int, dict[str, int]]] = {}
        bar = tqdm(
            total=len(ids), unit="instance", desc="queries", disable=not progress, leave=False
        )
        try:
            if cfg.workers == 1 or len(ids) < 2:
                _init_worker(scene, floors, points, cfg, out)
                try:
                    for iid in ids:
                        _, views, att, rej = _do_instance(iid)
                        results[iid] = (views, att, rej)
                        bar.update(1)
                finally:
                    _W.clear()
            else:
                for iid, views, att, rej in ordered_map(
                    _do_instance,
                    ids,
                    workers=cfg.workers,
                    initializer=_init_worker,
                    initargs=(scene, floors, points, cfg, out),
                ):
                    results[iid] = (views, att, rej)
                    bar.update(1)
        finally:
            bar.close()
        shortfall = []
        attempts_total = 0
        rejected_total = dict.fromkeys(REJECT_REASONS, 0)
        qid = 0
        for iid in ids:
            views, att, rej = results[iid]
            attempts_total += att
            for k, v in rej.items():
                rejected_total[k] += v
            if len(views) < cfg.per_instance:
                shortfall.append(
                    {
                        "instance_id": iid,
                        "category": scene.category_of(iid),
                        "got": len(views),
                        "attempts": att,
                    }
                )
            for view, img_rel, crop_rel in views:
                writer.add(
                    ObservationRecord(
                        instance_id=iid,
                        category=view.category,
                        frame_id=qid,
                        point_id=-1,
                        position=view.pose.position,
                        rotation=view.pose.rotation,
                        hfov=view.hfov,
                        width=cfg.size,
                        height=cfg.size,
                        bbox=view.bbox,
                        mask_area=view.mask_area,
                        truncated=view.truncated,
                        crop=crop_rel,
                        visibility=view.visibility,
                        image=img_rel,
                    )
                )
                qid += 1
        if qid == 0:
            raise SimViewError(
                f"no valid goal view for any of {len(ids)} goal instances of {scene.name!r} in "
                f"{cfg.max_attempts} attempts each; check the free space and object sizes"
            )
        on_floor = {iid: _floor_index(scene, floors, iid) for iid in ids}
        for fl, fs in enumerate(floors):
            fs.save(out)
            cams = np.array(
                [
                    [r.position[0], r.position[2]]
                    for r in writer.records
                    if on_floor[r.instance_id] == fl
                ]
            ).reshape(-1, 2)
            fs.save_png(out / f"{fs.stem}.png", cams, extra_points=points[fl])
        summary: dict[str, object] = {
            "scene": scene.name,
            "scene_dir": str(Path(scene_dir).resolve()) if scene_dir is not None else None,
            "queries": qid,
            "instances": len(ids),
            "per_instance": cfg.per_instance,
            "queries_per_instance": {str(i): len(results[i][0]) for i in ids},
            "shortfall": shortfall,
            "attempts": attempts_total,
            "rejected": rejected_total,
            "exploration_points": int(sum(len(p) for p in points)),
            "exploration_points_from": points_from,
            "distance": (
                "horizontal (x-z) distance from the camera to the object's bounding-box centre"
            ),
            "seconds": round(time.perf_counter() - t0, 3),
            "config": asdict(cfg),
        }
        if len(floors) > 1:
            summary["floors"] = [
                {
                    "floor": k,
                    "floor_y": fs.floor_y,
                    "instances": [i for i in ids if on_floor[i] == k],
                    "queries": sum(len(results[i][0]) for i in ids if on_floor[i] == k),
                    "exploration_points": int(len(points[k])),
                }
                for k, fs in enumerate(floors)
            ]
        writer.finish(instances=instances_json(scene, scene_dir), summary=summary)
    except BaseException:
        writer.abort()
        raise
    return summary
