"""Explore a scene: grid points over free space, headings at each, crops (SimView §III-A-1/2).

At each point on a grid over the free space the camera turns through the headings (and pitches)
and every visible instance becomes a square crop. A scene of several floors is explored on each
(:func:`simview.observe.freespace.compute_floors`): the camera stands ``camera_height`` above
the floor of its point; points are numbered floor by floor, lowest first.

Frames are ordered by floor, then point (row-major over the grid: z, then x), then heading
(yaw 0, 360/n, …; yaw 0 looks along -z, positive yaw turns left), then pitch. Crops are named
``crops/{frame_id:06d}_{instance_id}.png``; rows are in frame order, then instance id, so the
table is the same whatever the number of worker processes.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.observe.context import context_box, context_crop
from simview.observe.crops import CropConfig, crop_square, detect
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_floors
from simview.observe.table import ObservationRecord, ObservationWriter, instances_json, write_png
from simview.observe.workers import ordered_map
from simview.render.camera import Camera, Pose
from simview.render.lighting import LIGHTING_MODES, PhotoVariation
from simview.render.raycast import Renderer
from simview.scene.types import GOAL_CATEGORIES, Scene

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExploreConfig:
    """Exploration parameters (defaults: SimView §III-A / InstanceImageNav v2 Stretch camera).

    Attributes:
        spacing: distance between exploration points in metres.
        camera_height: camera height above the floor in metres.
        headings: yaw angles per point, evenly spaced over 360°.
        pitches: pitch angles in degrees (positive looks up).
        hfov: horizontal field of view in degrees.
        width: frame width in pixels.
        height: frame height in pixels.
        max_points: keep at most this many points (a seeded random subset), None for all.
        seed: seed of that subset.
        workers: worker processes (each with its own renderer); 1 renders in-process.
        compress_level: PNG compression level for crops.
        lighting: the renderer's lighting mode (:data:`simview.render.LIGHTING_MODES`; default
            ceiling lights with shadows).
        photo_variation: vary exposure and white balance per frame (seeded by the frame id and
            ``seed``; ranges in :class:`simview.render.PhotoVariation`).
        free_space: robot / grid parameters.
        crops: crop filters.
        context: also write each crop's context crop (``context/*.png``,
            :mod:`simview.observe.context`) grown by this factor; None (default) writes none.
        fill: also visit fill points where the lattice leaves free space uncovered
            (:func:`exploration_points`; off by default, the paper's lattice).
    """

    spacing: float = 0.30
    camera_height: float = 1.31
    headings: int = 12
    pitches: tuple[float, ...] = (0.0,)
    hfov: float = 79.0
    width: int = 640
    height: int = 480
    max_points: int | None = None
    seed: int = 0
    workers: int = 2
    compress_level: int = 1
    lighting: str = "rooms"
    photo_variation: bool = True
    free_space: FreeSpaceConfig = field(default_factory=FreeSpaceConfig)
    crops: CropConfig = field(default_factory=CropConfig)
    context: float | None = None
    fill: bool = False

    def __post_init__(self) -> None:
        """Reject impossible settings with one clear line."""
        if self.context is not None:
            validate.in_range(self.context, "--context", 1, 8, unit="times the crop side")
        if self.lighting not in LIGHTING_MODES:
            raise SimViewError(
                f"lighting must be one of {', '.join(LIGHTING_MODES)}, got {self.lighting!r}"
            )
        validate.positive(self.spacing, "--spacing (metres)")
        validate.positive(self.camera_height, "--camera-height (metres)")
        validate.integer(self.headings, "--headings", min_value=1)
        if not self.pitches:
            raise SimViewError("--pitch needs at least one angle")
        for p in self.pitches:
            validate.in_range(p, "--pitch", -90, 90, lo_open=True, hi_open=True, unit="degrees")
        validate.in_range(self.hfov, "--hfov", 0, 180, lo_open=True, hi_open=True, unit="degrees")
        validate.frame_size(self.width, self.height, "--size")
        if self.max_points is not None and self.max_points < 1:
            raise SimViewError(f"--max-points must be >= 1, got {self.max_points}")
        if self.workers < 1:
            raise SimViewError(f"--workers must be >= 1, got {self.workers}")
        Camera(self.width, self.height, self.hfov)  # validates size and hfov

    def key(self) -> dict[str, object]:
        """The settings as a cache / resume key: ``asdict``, less ``fill`` when off.

        So explorations cached or started before fill points existed keep their keys.
        """
        return {k: v for k, v in asdict(self).items() if k != "fill" or v}


@dataclass(frozen=True)
class ExploreResult:
    """What an exploration produced.

    Attributes:
        out_dir: the observation directory.
        points: exploration points used.
        frames: frames rendered.
        crops: crops written.
        instances_seen: distinct instances with at least one crop.
        seconds: wall time.
        summary: the ``summary.json`` document.
    """

    out_dir: Path
    points: int
    frames: int
    crops: int
    instances_seen: int
    seconds: float
    summary: dict[str, object]

    def line(self) -> str:
        """One-line human summary."""
        s = self.summary
        return (
            f"explored {self.points} points, {self.frames} frames, {self.crops} crops of "
            f"{self.instances_seen} instances in {self.seconds:.1f} s "
            f"({s['frames_per_s']:.1f} frames/s, {s['crops_per_s']:.1f} crops/s) -> {self.out_dir}"
        )


def exploration_points(fs: FreeSpace, spacing: float, fill: bool = False) -> np.ndarray:
    """Points of a square lattice with pitch ``spacing`` that fall in free cells, and fill points.

    The lattice is centred on the bounding box of the free region (so the leftover margin is
    split evenly) and enumerated row-major: z ascending, then x ascending.

    With ``fill``, free space the lattice leaves uncovered gets points too: while some free cell
    is farther than ``spacing`` from every point, the farthest such cell (the first in row-major
    order on a tie) becomes a point. Lattice points that fall on furniture or walls leave narrow
    free strips — between a dining table and the wall, around a bed — with no point at all; fill
    points put the robot there (on the demo homes' 0.6 m grid: 7–15 points a floor, ~10 %; on
    the paper's 0.3 m grid 10–27). A lattice covers its open floor within ``spacing / sqrt(2)``,
    so open floor gets none. The lattice points come first, in their order, then the fill points
    in the order added (per floor: on a home of several floors, a floor's fill points come
    before the next floor's lattice, so only a one-floor home keeps its lattice frames' ids).

    Args:
        fs: free-space map.
        spacing: lattice pitch in metres (> 0).
        fill: add the fill points.

    Returns:
        (N, 2) float64 world (x, z) in metres.
    """
    if not spacing > 0:
        raise SimViewError(f"--spacing must be > 0 metres, got {spacing}")
    rows, cols = np.nonzero(fs.grid)
    if len(rows) == 0:
        return np.zeros((0, 2))
    xmin = fs.origin_x + cols.min() * fs.cell
    xmax = fs.origin_x + (cols.max() + 1) * fs.cell
    zmin = fs.origin_z + rows.min() * fs.cell
    zmax = fs.origin_z + (rows.max() + 1) * fs.cell
    nx = int(math.floor((xmax - xmin) / spacing)) + 1
    nz = int(math.floor((zmax - zmin) / spacing)) + 1
    x0 = xmin + ((xmax - xmin) - (nx - 1) * spacing) / 2.0
    z0 = zmin + ((zmax - zmin) - (nz - 1) * spacing) / 2.0
    zz, xx = np.meshgrid(z0 + np.arange(nz) * spacing, x0 + np.arange(nx) * spacing, indexing="ij")
    pts = np.stack([xx.ravel(), zz.ravel()], axis=1)
    lattice = pts[fs.is_free(pts[:, 0], pts[:, 1])]
    if not fill:
        return lattice
    cells = fs.free_cells_world()
    return np.concatenate([lattice, fill_points(cells, lattice, spacing)])


def fill_points(cells: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """(K, 2) cells that bring every cell within ``radius`` of a point (farthest first).

    Args:
        cells: (M, 2) x–z centres of the free cells, row-major.
        points: (N, 2) the points already there (may be empty).
        radius: metres.
    """
    from scipy.spatial import cKDTree

    if len(points):
        dist = cKDTree(points).query(cells)[0]
    else:
        dist = np.full(len(cells), np.inf)
    added: list[np.ndarray] = []
    while len(cells) and dist.max() > radius:
        k = int(np.argmax(dist))
        added.append(cells[k])
        dist = np.minimum(dist, np.hypot(cells[:, 0] - cells[k, 0], cells[:, 1] - cells[k, 1]))
    return np.array(added, np.float64).reshape(-1, 2)


def select_points(n: int, max_points: int | None, seed: int) -> np.ndarray:
    """Indices of the points to visit: all, or a seeded random subset kept in order."""
    if max_points is None or max_points >= n:
        return np.arange(n)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n, size=max_points, replace=False))


@dataclass(frozen=True)
class FrameTask:
    """One frame to render: ids and pose."""

    frame_id: int
    point_id: int
    pose: Pose


def frame_tasks(
    points: np.ndarray,
    point_ids: Sequence[int] | np.ndarray,
    floor_y: float | np.ndarray,
    cfg: ExploreConfig,
) -> list[FrameTask]:
    """Frames for the given points (order: point, heading, pitch).

    ``floor_y`` is the floor height of all points, or (N,) one per point of ``points``.
    """
    tasks: list[FrameTask] = []
    ys = np.broadcast_to(np.asarray(floor_y, np.float64), (len(points),)) + cfg.camera_height
    for pid in point_ids:
        x, z = points[pid]
        y = float(ys[pid])
        for h in range(cfg.headings):
            yaw = 360.0 * h / cfg.headings
            for pitch in cfg.pitches:
                pose = Pose.from_yaw_pitch((float(x), y, float(z)), yaw, pitch)
                tasks.append(FrameTask(len(tasks), int(pid), pose))
    return tasks


def explore_renderer(scene: Scene, cfg: ExploreConfig) -> Renderer:
    """The renderer of observation frames: ``cfg``'s lighting and camera variation."""
    photo = PhotoVariation() if cfg.photo_variation else None
    return Renderer(scene, lighting=cfg.lighting, photo=photo)


def frame_seed(cfg: ExploreConfig, frame_id: int) -> tuple[int, int]:
    """Seed of a frame's camera variation (``Renderer.render(..., seed=)``)."""
    return (cfg.seed, frame_id)


# ---- worker side -----------------------------------------------------------------------------

_W: dict[str, object] = {}


def _init_worker(
    scene: Scene, cfg: ExploreConfig, out_dir: Path, pixels: bool = False, nice: int = 0
) -> None:
    if nice:
        os.nice(nice)  # a worker process's own priority (never the caller's)
    _W["renderer"] = explore_renderer(scene, cfg)
    _W["pixels"] = pixels
    _W["cats"] = {i: ins.category for i, ins in scene.instances.items()}
    _W["cfg"] = cfg
    _W["cam"] = Camera(cfg.width, cfg.height, cfg.hfov)
    _W["dir"] = out_dir


#: One frame's rows, and its crops' pixels (as their PNGs hold them) when asked for.
FrameResult = tuple[list[ObservationRecord], list[np.ndarray] | None]


def _do_frame(task: FrameTask) -> FrameResult:
    r = _W["renderer"]
    cfg = _W["cfg"]
    cam = _W["cam"]
    out_dir = _W["dir"]
    assert isinstance(r, Renderer) and isinstance(cfg, ExploreConfig) and isinstance(cam, Camera)
    assert isinstance(out_dir, Path)
    traced = r.trace(cam, task.pose)
    dets = detect(traced.instance, _W["cats"], cfg.crops)  # type: ignore[arg-type]
    pixels: list[np.ndarray] | None = [] if _W.get("pixels") else None
    if not dets:
        return [], pixels
    # colour (the costly part when lit) only the pixels the crops read
    mask = np.zeros(traced.instance.shape, bool)
    for det in dets:
        x0, y0, x1, y1 = det.square if cfg.context is None else context_box(det.bbox, cfg.context)
        mask[max(y0, 0) : max(y1, 0), max(x0, 0) : max(x1, 0)] = True
    rgb = r.colour(traced, seed=frame_seed(cfg, task.frame_id), mask=mask)
    recs = []
    for det in dets:
        rel = f"crops/{task.frame_id:06d}_{det.instance_id}.png"
        crop = crop_square(rgb, det.square)
        write_png(out_dir / rel, crop, cfg.compress_level)
        if pixels is not None:
            pixels.append(crop)
        ctx = None
        if cfg.context is not None:
            ctx = f"context/{task.frame_id:06d}_{det.instance_id}.png"
            write_png(out_dir / ctx, context_crop(rgb, det.bbox, cfg.context), cfg.compress_level)
        recs.append(
            ObservationRecord(
                instance_id=det.instance_id,
                category=det.category,
                frame_id=task.frame_id,
                point_id=task.point_id,
                position=task.pose.position,
                rotation=task.pose.rotation,
                hfov=cfg.hfov,
                width=cfg.width,
                height=cfg.height,
                bbox=det.bbox,
                mask_area=det.mask_area,
                truncated=det.truncated,
                crop=rel,
                context=ctx,
                context_factor=cfg.context,
            )
        )
    return recs, pixels


def _run_frames(
    scene: Scene,
    tasks: list[FrameTask],
    cfg: ExploreConfig,
    out_dir: Path,
    pixels: bool,
    on_rendered: Callable[[], None] | None,
    nice: int = 0,
) -> Iterator[FrameResult]:
    """Per-frame records (and crop pixels if ``pixels``) in task order, from the workers."""
    if cfg.workers == 1 or len(tasks) < 2 * cfg.workers:
        _init_worker(scene, cfg, out_dir, pixels)
        try:
            for t in tasks:
                yield _do_frame(t)
        finally:
            _W.clear()
        if on_rendered is not None:
            on_rendered()
        return
    chunk = max(1, min(8, len(tasks) // (cfg.workers * 8)))
    yield from ordered_map(
        _do_frame,
        tasks,
        workers=cfg.workers,
        initializer=_init_worker,
        initargs=(scene, cfg, out_dir, pixels, nice),
        chunksize=chunk,
        on_finished=on_rendered,
    )


# ---- driver ----------------------------------------------------------------------------------


def explore(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    cfg: ExploreConfig | None = None,
    *,
    scene_dir: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    progress: bool = False,
    free_space: FreeSpace | Sequence[FreeSpace] | None = None,
    on_frame: Callable[[Path, list[ObservationRecord], list[np.ndarray]], None] | None = None,
    on_rendered: Callable[[], None] | None = None,
    worker_nice: int = 0,
) -> ExploreResult:
    """Explore a scene and write an observation directory (see docs/contracts.md).

    Args:
        scene: semantic map (metres, y up).
        out_dir: output directory; must be empty unless ``overwrite``.
        cfg: exploration parameters.
        scene_dir: where the scene was loaded from (recorded in instances/summary JSON).
        overwrite: clear a previous run's outputs in ``out_dir``.
        progress: show a tqdm progress bar.
        free_space: a precomputed map, or one per floor (else every floor's, computed with
            ``cfg.free_space``).
        on_frame: called in this process with (the directory being written, the frame's rows,
            their crops' pixels as the PNGs hold them) after each frame, in frame order, once its
            crops are on disk (the rows' obs_ids are their running count); ``simview pipeline``
            embeds crops from it as they come, without reading the PNGs back.
        on_rendered: called once every frame is rendered (from another thread when the frames
            render in worker processes), possibly before ``on_frame`` has seen them all;
            ``simview pipeline`` then gives the embedding every core.
        worker_nice: added to the render worker processes' nice value (``os.nice``; 0 leaves
            it); ``simview pipeline`` lowers their priority so that the embedding beside them
            keeps pace with the frames (it no longer drains a backlog after them; the stage is
            CPU-bound and no faster). Frames render in this process, unchanged, when there is
            one worker.

    Returns:
        :class:`ExploreResult`.

    Raises:
        SimViewError: no free space, no exploration point, bad output directory, no crop at all.
    """
    from tqdm import tqdm

    cfg = cfg or ExploreConfig()
    t0 = time.perf_counter()
    writer = ObservationWriter(out_dir, overwrite=overwrite, compress_level=cfg.compress_level)
    try:
        out = writer.dir
        if cfg.context is not None:
            (out / "context").mkdir()
        if free_space is None:
            floors = compute_floors(scene, cfg.free_space)
        elif isinstance(free_space, FreeSpace):
            floors = [free_space]
        else:
            floors = list(free_space)
        fs = floors[0]
        t_fs = time.perf_counter() - t0
        per_floor = [exploration_points(f, cfg.spacing, cfg.fill) for f in floors]
        points = np.concatenate(per_floor) if len(floors) > 1 else per_floor[0]
        point_floor = np.repeat(np.arange(len(floors)), [len(p) for p in per_floor])
        if len(points) == 0:
            area = sum(f.area_m2 for f in floors)
            raise SimViewError(
                f"no exploration point: the free region of {scene.name!r} ({area:.2f} m²) "
                f"holds no point of a {cfg.spacing} m grid; use a smaller --spacing"
            )
        used = select_points(len(points), cfg.max_points, cfg.seed)
        unused = np.setdiff1d(np.arange(len(points)), used)
        for k, f in enumerate(floors):
            f.save(out)
            mine = point_floor == k
            f.save_png(
                out / f"{f.stem}.png",
                points[used[mine[used]]],
                extra_points=points[unused[mine[unused]]],
            )
        floor_ys = np.array([f.floor_y for f in floors])[point_floor]
        tasks = frame_tasks(points, used, floor_ys, cfg)
        log.info("%d points, %d frames", len(used), len(tasks))
        t1 = time.perf_counter()
        bar = tqdm(
            total=len(tasks), unit="frame", desc="explore", disable=not progress, leave=False
        )
        try:
            frames = _run_frames(
                scene, tasks, cfg, out, on_frame is not None, on_rendered, worker_nice
            )
            for recs, pixels in frames:
                writer.extend(recs)
                if on_frame is not None:
                    assert pixels is not None
                    on_frame(out, recs, pixels)
                bar.update(1)
        finally:
            bar.close()
        t_render = time.perf_counter() - t1
        recs_all = writer.records
        if not recs_all:
            raise SimViewError(
                f"exploring {scene.name!r} gave no crop in {len(tasks)} frames: no instance "
                f"passed min area {cfg.crops.min_area} px / min side {cfg.crops.min_side} px; "
                "lower them or check the scene's instances"
            )
        per_cat = Counter(r.category for r in recs_all)
        points_per_inst: dict[int, set[int]] = {}
        for r in recs_all:
            points_per_inst.setdefault(r.instance_id, set()).add(r.point_id)
        goal_ids = scene.ids_of(list(GOAL_CATEGORIES))
        seconds = time.perf_counter() - t0
        summary: dict[str, object] = {
            "scene": scene.name,
            "scene_dir": str(Path(scene_dir).resolve()) if scene_dir is not None else None,
            "points": int(len(used)),
            "points_total": int(len(points)),
            "frames": len(tasks),
            "crops": len(recs_all),
            "instances": len(scene.instances),
            "instances_seen": len(points_per_inst),
            "crops_per_category": dict(sorted(per_cat.items())),
            "points_per_instance": {str(k): len(v) for k, v in sorted(points_per_inst.items())},
            "goal_instances_unseen": [i for i in goal_ids if i not in points_per_inst],
            "free_area_m2": round(fs.area_m2, 3),
            "floor_y": fs.floor_y,
            "seconds": round(seconds, 3),
            "seconds_free_space": round(t_fs, 3),
            "seconds_frames": round(t_render, 3),
            "frames_per_s": round(len(tasks) / max(t_render, 1e-9), 3),
            "crops_per_s": round(len(recs_all) / max(t_render, 1e-9), 3),
            "config": _config_json(cfg),
        }
        if len(floors) > 1:
            frames_of = Counter(int(point_floor[t.point_id]) for t in tasks)
            summary["floors"] = [
                {
                    "floor": k,
                    "floor_y": f.floor_y,
                    "free_area_m2": round(f.area_m2, 3),
                    "points": int((point_floor[used] == k).sum()),
                    "points_total": int((point_floor == k).sum()),
                    "frames": frames_of.get(k, 0),
                }
                for k, f in enumerate(floors)
            ]
        writer.finish(instances=instances_json(scene, scene_dir), summary=summary)
    except BaseException:
        writer.abort()
        raise
    return ExploreResult(
        writer.dir, len(used), len(tasks), len(recs_all), len(points_per_inst), seconds, summary
    )


def _config_json(cfg: object) -> dict[str, object]:
    d = asdict(cfg)  # type: ignore[call-overload]
    return dict(d)
