"""Record posed RGB-D frames as a robot would: ``simview explore --frames-only``.

The camera visits the same points, headings and pitches as :func:`simview.observe.explore.explore`
(same free space, grid, order and frame ids) and writes, per frame, the whole RGB image and its
depth, but no crop and no instance id: what a robot without a map has. The directory is in the
``observe-frames`` format (:mod:`simview.data.frames`, docs/data.md):

- ``rgb/{frame_id:06d}.png``: colour, lit and varied exactly as explore's frames;
- ``depth/{frame_id:06d}.png``: 16-bit z-depth in millimetres (``depth_scale`` 1000), 0 where no
  surface was hit or beyond 65.535 m;
- ``poses.json``: one 4x4 camera-to-world matrix per frame in image order, **OpenCV** camera axes
  (x right, y down, looking along +z; what ``observe-frames`` and ``simview map`` read by
  default) in the scene's y-up world;
- ``intrinsics.json``: fx = fy, cx = (W − 1) / 2, cy = (H − 1) / 2 (OpenCV pixel centres), W, H;
- ``frames.json``: the scene, the settings, the conventions and the depth noise model;
- the free-space maps (``free_space*.npy/json/png``), as explore writes them.

Depth noise (optional, seeded by ``(seed, frame_id)``): the axial noise of a structured-light
sensor, σ(z) = 0.0012 + 0.0019 (z − 0.4)² metres (Nguyen, Izadi & Lovell, 3DIMPVT 2012, Kinect
v1), Gaussian, scaled by ``noise``; plus ``dropout`` of the readings lost at random (set to 0).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from simview import validate
from simview.io import StagedDir, write_json, write_png
from simview.observe.explore import (
    ExploreConfig,
    FrameTask,
    exploration_points,
    explore_renderer,
    frame_seed,
    frame_tasks,
    select_points,
)
from simview.observe.freespace import FreeSpace, compute_floors
from simview.observe.workers import ordered_map
from simview.render.camera import Camera
from simview.render.raycast import Renderer
from simview.scene.types import Scene

log = logging.getLogger(__name__)

#: OpenCV camera axes ↔ SimView's (x right, y up, looking along −z).
_FLIP = np.diag([1.0, -1.0, -1.0, 1.0])
#: Entries of a frames directory (what ``--overwrite`` replaces).
FRAME_ENTRIES = (
    "poses.json", "intrinsics.json", "frames.json", "rgb", "depth",
    "free_space.npy", "free_space.json", "free_space.png",
    "free_space_*.npy", "free_space_*.json", "free_space_*.png",
)  # fmt: skip


@dataclass(frozen=True)
class DepthNoise:
    """Seeded sensor noise of the recorded depth.

    Attributes:
        scale: multiplies σ(z) = 0.0012 + 0.0019 (z − 0.4)² metres (1 = Kinect v1).
        dropout: fraction of readings lost at random (written as 0).
    """

    scale: float = 1.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        validate.non_negative(self.scale, "--depth-noise")
        validate.in_range(self.dropout, "--depth-dropout", 0.0, 1.0, hi_open=True)

    def apply(self, depth: np.ndarray, seed: tuple[int, int]) -> np.ndarray:
        """(H, W) float64 noisy z-depth (metres; inf stays inf, dropped readings become inf)."""
        rng = np.random.default_rng(seed)
        sigma = (0.0012 + 0.0019 * (depth - 0.4) ** 2) * self.scale
        hit = np.isfinite(depth)
        out = np.where(
            hit, depth + rng.standard_normal(depth.shape) * np.where(hit, sigma, 0), depth
        )
        if self.dropout > 0:
            out = np.where(rng.random(depth.shape) < self.dropout, np.inf, out)
        return out


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """(H, W) uint16 millimetres of a z-depth image in metres (0 = no reading)."""
    mm = np.where(np.isfinite(depth) & (depth > 0), np.round(depth * 1000.0), 0.0)
    return np.where(mm > 65535, 0, mm).astype(np.uint16)


def opencv_pose(matrix: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world in OpenCV camera axes of a SimView pose matrix."""
    return np.asarray(matrix, np.float64) @ _FLIP


_W: dict[str, object] = {}


def _init(scene: Scene, cfg: ExploreConfig, noise: DepthNoise | None, out: Path) -> None:
    _W.update(
        renderer=explore_renderer(scene, cfg),
        cam=Camera(cfg.width, cfg.height, cfg.hfov),
        cfg=cfg,
        noise=noise,
        out=out,
    )


def _frame(task: FrameTask) -> int:
    r, cam, cfg, noise, out = (_W[k] for k in ("renderer", "cam", "cfg", "noise", "out"))
    assert isinstance(r, Renderer) and isinstance(cam, Camera) and isinstance(out, Path)
    assert isinstance(cfg, ExploreConfig)
    fr = r.render(cam, task.pose, seed=frame_seed(cfg, task.frame_id))
    depth = fr.depth.astype(np.float64)
    if isinstance(noise, DepthNoise):
        depth = noise.apply(depth, frame_seed(cfg, task.frame_id))
    write_png(out / "rgb" / f"{task.frame_id:06d}.png", fr.rgb, cfg.compress_level)
    write_png(out / "depth" / f"{task.frame_id:06d}.png", depth_mm(depth), cfg.compress_level)
    return task.frame_id


def _run(
    scene: Scene, tasks: list[FrameTask], cfg: ExploreConfig, noise: DepthNoise | None, out: Path
) -> Iterator[int]:
    if cfg.workers == 1 or len(tasks) < 2 * cfg.workers:
        _init(scene, cfg, noise, out)
        try:
            yield from (_frame(t) for t in tasks)
        finally:
            _W.clear()
        return
    chunk = max(1, min(8, len(tasks) // (cfg.workers * 8)))
    yield from ordered_map(
        _frame,
        tasks,
        workers=cfg.workers,
        initializer=_init,
        initargs=(scene, cfg, noise, out),
        chunksize=chunk,
    )


def record_frames(
    scene: Scene,
    out_dir: str | os.PathLike[str],
    cfg: ExploreConfig | None = None,
    *,
    noise: DepthNoise | None = None,
    scene_dir: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    free_space: FreeSpace | Sequence[FreeSpace] | None = None,
) -> dict[str, object]:
    """Record explore's frames as posed RGB-D images (see the module docstring).

    Args:
        scene: the home (metres, y up).
        out_dir: the frames directory; must be empty unless ``overwrite``.
        cfg: exploration settings (points, headings, camera, lighting, workers).
        noise: depth noise model; None for exact depth.
        scene_dir: where the scene was loaded from (recorded in ``frames.json``).
        overwrite: replace a previous frames directory.
        free_space: precomputed free-space map(s); else computed with ``cfg.free_space``.

    Returns:
        The ``frames.json`` document.

    Raises:
        SimViewError: a bad output directory, or no exploration point.
    """
    from simview.errors import SimViewError

    cfg = cfg or ExploreConfig()
    t0 = time.perf_counter()
    with StagedDir(
        out_dir, overwrite=overwrite, marker="poses.json", owned=FRAME_ENTRIES,
        what="frames directory",
    ) as out:  # fmt: skip
        if free_space is None:
            floors = compute_floors(scene, cfg.free_space)
        elif isinstance(free_space, FreeSpace):
            floors = [free_space]
        else:
            floors = list(free_space)
        per_floor = [exploration_points(f, cfg.spacing, cfg.fill) for f in floors]
        points = np.concatenate(per_floor) if len(floors) > 1 else per_floor[0]
        if len(points) == 0:
            raise SimViewError(f"no exploration point in {scene.name!r}; use a smaller --spacing")
        point_floor = np.repeat(np.arange(len(floors)), [len(p) for p in per_floor])
        used = select_points(len(points), cfg.max_points, cfg.seed)
        for f in floors:
            f.save(out)
            f.save_png(out / f"{f.stem}.png", points[used])
        floor_ys = np.array([f.floor_y for f in floors])[point_floor]
        tasks = frame_tasks(points, used, floor_ys, cfg)
        (out / "rgb").mkdir()
        (out / "depth").mkdir()
        t1 = time.perf_counter()
        for _ in _run(scene, tasks, cfg, noise, out):
            pass
        t_frames = time.perf_counter() - t1
        cam = Camera(cfg.width, cfg.height, cfg.hfov)
        write_json(out / "poses.json", [opencv_pose(t.pose.matrix()).tolist() for t in tasks])
        write_json(
            out / "intrinsics.json",
            {
                "fx": cam.focal, "fy": cam.focal,
                "cx": (cfg.width - 1) / 2.0, "cy": (cfg.height - 1) / 2.0,
                "width": cfg.width, "height": cfg.height,
            },
        )  # fmt: skip
        doc: dict[str, object] = {
            "scene": scene.name,
            "scene_dir": str(Path(scene_dir).resolve()) if scene_dir is not None else None,
            "frames": len(tasks),
            "points": int(len(used)),
            "convention": "opencv",
            "world": "yup",
            "depth_scale": 1000.0,
            "depth": "z-depth, 16-bit millimetres, 0 = no reading",
            "noise": asdict(noise) if noise is not None else None,
            "noise_model": "sigma(z) = scale (0.0012 + 0.0019 (z - 0.4)^2) m, seed (seed, frame)",
            "seconds": round(time.perf_counter() - t0, 3),
            "frames_per_s": round(len(tasks) / max(t_frames, 1e-9), 3),
            "config": asdict(cfg),
        }
        write_json(out / "frames.json", doc)
    log.info("recorded %d frames to %s", len(tasks), out_dir)
    return doc


__all__ = ["FRAME_ENTRIES", "DepthNoise", "depth_mm", "opencv_pose", "record_frames"]
