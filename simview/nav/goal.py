"""The navigation goal and the visibility test (SimView §III-C; InstanceImageNav success).

Definitions shared by episodes (:mod:`simview.nav.episodes`), navigation
(:mod:`simview.nav.navigate`) and ``simview query``:

- **sample points** of an instance: centroids of (an area-weighted, seeded subset of) its
  triangles (:func:`instance_samples`);
- **visible from a position**: rays cast from a camera at ``camera_height`` above the floor
  towards the sample points hit the instance first for at least a fraction ``min_visible`` of
  them (≥ 1 ray); all directions count (the robot may turn). :func:`sees_instance` is the one
  place that casts these rays;
- **distance to an object** is *horizontal*: the x–z distance from a floor position to the
  object's triangles projected onto the floor plane (0 inside the footprint,
  :func:`surface_distance_xz`);
- **goal region**: the free cells within ``success_distance`` of the object that see it;
- **navigation goal** of a retrieved instance: the free cell nearest to its footprint (its
  axis-aligned bounds seen from above), up to ``max_distance``, that sees it
  (:func:`navigation_goal`).
- **floors**: in a scene of several floors an instance is reached on its own floor
  (:func:`simview.observe.freespace.instance_floor`: the floor just below its lowest point);
  the robot does not change floors.

Coordinates: right-handed, metres, y up. Ray casting uses a :class:`~simview.render.Renderer`;
no image is rendered here.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.memory.store import Memory
from simview.observe.freespace import FreeSpace, instance_floor
from simview.render.raycast import Renderer
from simview.scene.hm3d_io import load_scene
from simview.scene.types import Scene

log = logging.getLogger(__name__)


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
        validate.positive(self.success_distance, "success distance (metres)")
        validate.positive(self.camera_height, "camera height (metres)")
        validate.finite(self.min_visible, "min_visible")
        if self.n_samples < 1 or not 0 < self.min_visible <= 1:
            raise SimViewError("n_samples must be >= 1 and min_visible in (0, 1]")


# ------------------------------------------------------------------------------- geometry


def cell_centres(free_space: FreeSpace) -> tuple[np.ndarray, np.ndarray]:
    """World (x, z) of the cell centres of a free-space grid's columns and rows.

    Args:
        free_space: a free-space map (grid (R, C) bool, rows along z, columns along x).

    Returns:
        (x (C,), z (R,)) float64 in metres.
    """
    rows, cols = np.asarray(free_space.grid).shape
    x, _ = free_space.cell_to_world(np.zeros(cols, np.int64), np.arange(cols))
    _, z = free_space.cell_to_world(np.arange(rows), np.zeros(rows, np.int64))
    return np.asarray(x, np.float64), np.asarray(z, np.float64)


def instance_samples(scene: Scene, instance_id: int, n_samples: int, seed: int = 0) -> np.ndarray:
    """(S, 3) float64 sample points on an instance: centroids of (a seeded subset of) its triangles.

    Triangles are drawn with probability proportional to their area, without replacement; an
    instance with at most ``n_samples`` triangles uses all of them. Empty when it has none.
    """
    sel = np.flatnonzero(scene.face_instance == instance_id)
    if len(sel) == 0:
        return np.zeros((0, 3))
    tri = scene.vertices[scene.faces[sel]].astype(np.float64)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = area > 0
    tri, area = tri[keep], area[keep]
    if len(tri) > n_samples:
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(tri), size=n_samples, replace=False, p=area / area.sum())
        tri = tri[np.sort(pick)]
    return np.asarray(tri.mean(axis=1))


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
    return np.asarray(np.sqrt((d * d).sum(-1)))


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


def sees_instance(
    scene: Scene,
    renderer: Renderer,
    instance_id: int,
    eyes: np.ndarray,
    samples: np.ndarray,
    need: int,
) -> np.ndarray:
    """Whether cameras at ``eyes`` see an instance (the one ray-casting visibility test).

    A camera sees it when at least ``need`` of the rays towards its sample points hit it first.

    Args:
        scene: the map ``renderer`` traces.
        renderer: a :class:`~simview.render.Renderer` of ``scene``.
        instance_id: the object.
        eyes: (M, 3) float64 camera centres in metres.
        samples: (S, 3) float64 points on the object (:func:`instance_samples`), S ≥ 1.
        need: rays (of S) that must hit the object first.

    Returns:
        (M,) bool.
    """
    d = samples[None, :, :] - eyes[:, None, :]  # (M, S, 3)
    d /= np.maximum(np.linalg.norm(d, axis=2, keepdims=True), 1e-9)
    hits = renderer.cast(np.repeat(eyes, len(samples), axis=0), d.reshape(-1, 3))
    face = hits.face.reshape(len(eyes), len(samples))
    inst = np.where(face >= 0, scene.face_instance[np.maximum(face, 0)], 0)
    return np.asarray((inst == instance_id).sum(axis=1) >= need)


def visible_from(
    scene: Scene,
    renderer: Renderer,
    instance_id: int,
    xz: np.ndarray,
    floor_y: float,
    goal: GoalConfig,
    samples: np.ndarray | None = None,
    batch: int = 512,
) -> np.ndarray:
    """Whether an instance is visible from the camera above floor points (module docstring).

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
        out[s : s + batch] = sees_instance(scene, renderer, instance_id, eyes, pts, need)
    return out


def goal_region(
    scene: Scene, free_space: FreeSpace, instance_id: int, renderer: Renderer, goal: GoalConfig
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
    lo_r, lo_c = free_space.world_to_cell(lo[0], lo[2])
    hi_r, hi_c = free_space.world_to_cell(hi[0], hi[2])
    rows, cols = free_space.shape
    r0, r1 = max(int(lo_r), 0), min(int(hi_r), rows - 1)
    c0, c1 = max(int(lo_c), 0), min(int(hi_c), cols - 1)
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
    renderer: Renderer,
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


# ------------------------------------------------------------------------------- navigation goal


def navigation_goal(
    scene: Scene,
    free_space: FreeSpace | Sequence[FreeSpace],
    instance_id: int,
    renderer: Renderer | None = None,
    *,
    camera_height: float = 1.31,
    max_distance: float = 3.0,
    n_samples: int = 64,
    min_visible: float = 0.1,
    cells_per_batch: int = 256,
    seed: int = 0,
) -> tuple[float, float, float] | None:
    """The nearest free-space cell from which an instance is visible, in world coordinates.

    Args:
        scene: the semantic map the free-space map was computed on.
        free_space: its free-space map (``grid`` (R, C) bool, rows = z, cols = x, True = free),
            or the maps of its floors (the instance's floor is used, :func:`instance_floor`).
        instance_id: the retrieved instance J.
        renderer: a :class:`~simview.render.Renderer` of ``scene`` (built when None).
        camera_height: eye height above the floor in metres (default: the exploration camera's,
            InstanceImageNav v2 Stretch).
        max_distance: search radius around the instance's footprint in metres.
        n_samples: sample points on the instance (triangle centroids).
        min_visible: fraction of sample rays (at least one ray) whose first hit must be the
            instance for a cell to count.
        cells_per_batch: cells ray-traced per Embree call.
        seed: seed of the sample-point choice.

    Returns:
        (x, floor_y, z) of the goal cell's centre in metres, or None (with a warning) when no
        free cell within ``max_distance`` sees the instance.
    """
    if not isinstance(free_space, FreeSpace):
        free_space = instance_floor(scene, free_space, instance_id)
    ins = scene.instances.get(int(instance_id))
    pts = instance_samples(scene, int(instance_id), n_samples, seed)
    if ins is None or len(pts) == 0:
        log.warning("instance %s is not in scene %s; no navigation goal", instance_id, scene.name)
        return None
    lo, hi = np.asarray(ins.bounds_min, float), np.asarray(ins.bounds_max, float)
    grid = np.asarray(free_space.grid, dtype=bool)
    xs, zs = cell_centres(free_space)
    floor_y = float(free_space.floor_y)
    eye_y = floor_y + camera_height
    # Distance of every cell centre to the footprint rectangle [lo, hi] in (x, z).
    dx = np.maximum(np.maximum(lo[0] - xs, 0.0), xs - hi[0])  # (C,)
    dz = np.maximum(np.maximum(lo[2] - zs, 0.0), zs - hi[2])  # (R,)
    dist = np.hypot(dz[:, None], dx[None, :])  # (R, C)
    inside = (dx[None, :] == 0) & (dz[:, None] == 0) & (lo[1] <= eye_y <= hi[1])
    ok = grid & (dist <= max_distance) & ~inside
    rr, cc = np.nonzero(ok)
    if len(rr) == 0:
        log.warning(
            "no free cell within %.1f m of instance %d (%s); no navigation goal",
            max_distance, instance_id, ins.category,
        )  # fmt: skip
        return None
    order = np.lexsort((cc, rr, dist[rr, cc]))
    rr, cc = rr[order], cc[order]
    if renderer is None:
        renderer = Renderer(scene, shading=False)
    need = max(1, math.ceil(min_visible * len(pts)))
    for a in range(0, len(rr), cells_per_batch):
        r, c = rr[a : a + cells_per_batch], cc[a : a + cells_per_batch]
        eyes = np.stack([xs[c], np.full(len(c), eye_y), zs[r]], axis=1)  # (M, 3)
        good = np.flatnonzero(sees_instance(scene, renderer, int(instance_id), eyes, pts, need))
        if len(good):
            j = int(good[0])
            return (float(xs[c[j]]), floor_y, float(zs[r[j]]))
    log.warning(
        "instance %d (%s) is not visible from any free cell within %.1f m; no navigation goal",
        instance_id, ins.category, max_distance,
    )  # fmt: skip
    return None


# ------------------------------------------------------------------------------- query goals


@dataclass(frozen=True)
class GoalContext:
    """What goal placement needs: the scene, its free-space map(s) and a renderer.

    Attributes:
        scene: the map.
        free_space: the map of floor 0.
        renderer: a renderer of ``scene``.
        floors: every floor's map, lowest first (empty: only ``free_space``).
    """

    scene: Scene
    free_space: FreeSpace
    renderer: Renderer
    floors: tuple[FreeSpace, ...] = field(default=())

    def goal(self, instance_id: int) -> tuple[float, float, float] | None:
        """:func:`navigation_goal` of an instance on its floor, with the default settings."""
        maps = self.floors or (self.free_space,)
        return navigation_goal(self.scene, maps, instance_id, self.renderer)


def goal_context(memory: Memory) -> tuple[GoalContext | None, str]:
    """Load the scene and free-space map a memory's sources point to.

    Returns:
        (context, "") or (None, a one-line note why goals cannot be computed).
    """
    srcs = memory.header.sources
    scene_dir = next((s.scene_dir for s in srcs if s.scene_dir), None)
    fs_dir = next((s.free_space_dir for s in srcs if s.free_space_dir), None)
    if scene_dir is None:
        return None, "no scene directory recorded (e.g. imported data); goals skipped"
    if not Path(scene_dir).exists():
        return None, f"scene {scene_dir} is not available; goals skipped"
    if fs_dir is None or not (Path(fs_dir) / "free_space.npy").is_file():
        return None, "no free-space map recorded with the observations; goals skipped"
    scene = load_scene(scene_dir)
    floors = tuple(FreeSpace.load_floors(fs_dir))
    return GoalContext(scene, floors[0], Renderer(scene, shading=False), floors), ""
