"""Room lighting: ceiling point lights with ray-traced shadows, and per-frame camera variation.

Where the lights go (:func:`ceiling_lights`):

- scenes with room records (``scene.meta["rooms"]``, each with ``rect`` = [x0, z0, x1, z1], as
  :func:`simview.scene.generate.generate_home` writes): lights above the rectangle, one per
  cell of an even split of it into cells at most :data:`ROOM_CELL` metres on a side (so a
  4 m × 9 m living room gets two);
- other scenes (HM3D, ScanNet, recorded meshes): one candidate column every
  :data:`GRID_SPACING` metres over the scene's x–z bounds, on a lattice centred on them.

Each column is probed with vertical rays from below the scene upwards, collecting every surface
it crosses; the top of the scene's bounds counts as one more surface (scans without a ceiling).
Every gap of at least :data:`MIN_STOREY` metres above a surface is a storey's air space (floor,
or a table top, to the ceiling's underside) and gets a light :data:`LIGHT_DROP` metres under
its top. A column that crosses nothing gets no light (outside the home). A room record with a
``floor_y`` key keeps only the gap that starts at or above that height (several floors).

Shading of a hit point p with normal n turned towards the camera (two-sided):
``ambient + Σ_lights I · e(ω) · w(d) · max(0, n·ω) / max(d², MIN_DIST²)`` where ω is the unit
direction to the light, d its distance, I its intensity, e(ω) = 0.25 + 0.75·max(0, ω_y) the
emission of a fixture shining mostly downwards, and w(d) = (1 − (d/R)⁴)² a window that fades
each light out to zero at its range R. A light only counts when the shadow ray from p to it
reaches it (Embree occlusion query; all shadow rays of one light in one frame are one call).
The sum is rolled off softly above :data:`KNEE` towards :data:`MAX_GAIN` so that surfaces
right under a lamp brighten without clipping to white.

Camera variation (:class:`PhotoVariation`): one exposure factor and one white-balance factor per
channel, drawn uniformly from documented ranges with ``numpy.random.default_rng(seed)``, multiply
the shaded colour; the same seed gives the same pixels.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from simview.errors import SimViewError
from simview.scene.types import Scene

#: Lighting modes of :class:`~simview.render.raycast.Renderer`: ceiling lights with shadows,
#: the fixed directional Lambert light, or albedo only.
LIGHTING_MODES = ("rooms", "directional", "none")

#: Distance between candidate light columns in scenes without room records, metres.
GRID_SPACING = 3.0
#: Longest side of the part of a room one light serves, metres.
ROOM_CELL = 5.5
#: Smallest vertical gap (metres) between two surfaces that counts as a room's air space.
MIN_STOREY = 1.8
#: Distance of a light below the ceiling, metres.
LIGHT_DROP = 0.3
#: Default intensity of a ceiling light (shade units at 1 m, straight below the light).
LIGHT_INTENSITY = 3.5
#: Default range of a light, metres (its contribution fades to zero there).
LIGHT_RANGE = 7.0
#: Distances below this are clamped in the inverse-square falloff, metres.
MIN_DIST = 0.5
#: Default ambient term of the room lighting.
ROOM_AMBIENT = 0.42
#: Shade values above KNEE are compressed smoothly towards MAX_GAIN.
KNEE = 0.9
MAX_GAIN = 1.3
#: Shadow rays start this far off the surface (metres), on the camera's side.
SHADOW_OFFSET = 2e-3
#: Contributions below this (shade units) are not traced.
MIN_CONTRIBUTION = 4e-3


@dataclass(frozen=True)
class PointLight:
    """A ceiling light.

    Attributes:
        position: (x, y, z) in metres.
        intensity: shade added at 1 m straight below the light (unoccluded, facing it).
        range: distance in metres beyond which the light adds nothing.
    """

    position: tuple[float, float, float]
    intensity: float = LIGHT_INTENSITY
    range: float = LIGHT_RANGE

    def __post_init__(self) -> None:
        """Reject non-finite positions and non-positive intensities or ranges."""
        if not all(math.isfinite(float(c)) for c in self.position):
            raise SimViewError(f"light position must be finite, got {self.position}")
        if not (math.isfinite(self.intensity) and self.intensity > 0):
            raise SimViewError(f"light intensity must be > 0, got {self.intensity}")
        if not (math.isfinite(self.range) and self.range > MIN_DIST):
            raise SimViewError(f"light range must be > {MIN_DIST} m, got {self.range}")


@dataclass(frozen=True)
class PhotoVariation:
    """Per-frame exposure and white balance, so frames look photographed.

    Attributes:
        exposure: range of the overall brightness factor (default ×[0.85, 1.15]).
        white_balance: range of each channel's factor (default ×[0.95, 1.05]).
    """

    exposure: tuple[float, float] = (0.85, 1.15)
    white_balance: tuple[float, float] = (0.95, 1.05)

    def __post_init__(self) -> None:
        """Reject empty or non-positive ranges."""
        for name, (lo, hi) in (("exposure", self.exposure), ("white balance", self.white_balance)):
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise SimViewError(f"{name} range must be 0 < lo <= hi, got ({lo}, {hi})")

    def factors(self, seed: int | Sequence[int]) -> np.ndarray:
        """(3,) float32 per-channel colour factors of one frame: exposure × white balance."""
        rng = np.random.default_rng(seed)
        e = rng.uniform(*self.exposure)
        wb = rng.uniform(*self.white_balance, 3)
        return (e * wb).astype(np.float32)


#: Casts rays (origins (N, 3), directions (N, 3)) and returns (N,) hit distances (inf = miss).
CastFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _columns(scene: Scene) -> tuple[np.ndarray, list[float | None]]:
    """(K, 2) x–z light columns and, per column, the floor height it must start at (or None)."""
    rooms = scene.meta.get("rooms")
    if isinstance(rooms, list) and rooms and all(isinstance(r, dict) for r in rooms):
        cells: list[tuple[float, float]] = []
        floors: list[float | None] = []
        for r in rooms:
            rect = r.get("rect")
            if not (isinstance(rect, list | tuple) and len(rect) == 4):
                continue
            x0, z0, x1, z1 = (float(v) for v in rect)
            fy = r.get("floor_y")
            nx = max(1, math.ceil((x1 - x0) / ROOM_CELL))
            nz = max(1, math.ceil((z1 - z0) / ROOM_CELL))
            for i in range(nx):
                for j in range(nz):
                    cx = x0 + (i + 0.5) * (x1 - x0) / nx
                    cells.append((cx, z0 + (j + 0.5) * (z1 - z0) / nz))
                    floors.append(float(fy) if isinstance(fy, int | float) else None)
        if cells:
            return np.asarray(cells, np.float64), floors
    lo, hi = scene.bounds
    axes = []
    for a in (0, 2):
        n = max(1, int((hi[a] - lo[a]) // GRID_SPACING) + 1)
        mid = (lo[a] + hi[a]) / 2
        axes.append(mid + (np.arange(n) - (n - 1) / 2) * GRID_SPACING)
    gx, gz = np.meshgrid(axes[0], axes[1])
    grid = np.stack([gx.ravel(), gz.ravel()], axis=1)
    return grid, [None] * len(grid)


def _surfaces(cast: CastFn, xz: np.ndarray, y0: float, max_hits: int = 24) -> list[list[float]]:
    """Heights of every surface each vertical column crosses, going up from ``y0``."""
    k = len(xz)
    origin = np.stack([xz[:, 0], np.full(k, y0), xz[:, 1]], axis=1).astype(np.float32)
    up = np.tile(np.array([[0.0, 1.0, 0.0]], np.float32), (k, 1))
    found: list[list[float]] = [[] for _ in range(k)]
    live = np.arange(k)
    for _ in range(max_hits):
        if not len(live):
            break
        t = cast(origin[live], up[live])
        hit = np.isfinite(t)
        for i, ti in zip(live[hit], t[hit], strict=True):
            found[i].append(float(origin[i, 1] + ti))
            origin[i, 1] += ti + 1e-3
        live = live[hit]
    return found


def ceiling_lights(
    scene: Scene, cast: CastFn, *, intensity: float = LIGHT_INTENSITY, range_m: float = LIGHT_RANGE
) -> list[PointLight]:
    """Ceiling lights of a scene (placement in the module docstring), in column order."""
    if len(scene.faces) == 0:
        return []
    lo, hi = scene.bounds
    xz, floors = _columns(scene)
    top = float(hi[1])
    lights: list[PointLight] = []
    for (x, z), floor_y, ys in zip(
        xz, floors, _surfaces(cast, xz, float(lo[1]) - 1.0), strict=True
    ):
        if not ys:
            continue
        tops = [*ys, top] if top - ys[-1] >= MIN_STOREY else ys
        for a, b in zip(tops[:-1], tops[1:], strict=False):
            if b - a < MIN_STOREY or (floor_y is not None and a < floor_y - 0.05):
                continue
            lights.append(PointLight((float(x), b - LIGHT_DROP, float(z)), intensity, range_m))
            if floor_y is not None:
                break
    return lights


def soft_clip(shade: np.ndarray) -> np.ndarray:
    """Shade unchanged up to :data:`KNEE`, then rolled off smoothly towards :data:`MAX_GAIN`."""
    span = MAX_GAIN - KNEE
    over = np.maximum(shade - KNEE, 0.0)
    return np.where(shade > KNEE, KNEE + span * (1.0 - np.exp(-over / span)), shade)


#: Tests occlusion: (origins (N, 3), directions (N, 3), distances (N,)) -> (N,) bool blocked.
OccludedFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def light_shade(
    points: np.ndarray,
    normals: np.ndarray,
    lights: Sequence[PointLight],
    ambient: float,
    occluded: OccludedFn,
) -> np.ndarray:
    """(N,) float32 shade of surface points (formula in the module docstring), soft-clipped.

    Works in place on one contiguous array per coordinate over all points, and gathers only
    the points a light reaches for its shadow rays (gathers cost more than the arithmetic).

    Args:
        points: (N, 3) float32 hit points.
        normals: (N, 3) float32 unit normals, turned towards the camera.
        lights: the lights.
        ambient: ambient term.
        occluded: the shadow-ray query.
    """
    pts = np.asarray(points, np.float32)
    nrm = np.asarray(normals, np.float32)
    px, py, pz = (np.ascontiguousarray(pts[:, k]) for k in range(3))
    nx, ny, nz = (np.ascontiguousarray(nrm[:, k]) for k in range(3))
    starts = pts + np.float32(SHADOW_OFFSET) * nrm  # shadow rays leave from here
    shade = np.full(len(pts), ambient, np.float32)
    zero = np.float32(0.0)
    for light in lights:
        lx, ly, lz = (np.float32(c) for c in light.position)
        dx, dy, dz = lx - px, ly - py, lz - pz
        d2 = dx * dx
        d2 += dy * dy
        d2 += dz * dz
        cos_d = nx * dx  # n·(light − p) = cos · d
        cos_d += ny * dy
        cos_d += nz * dz
        np.maximum(cos_d, zero, out=cos_d)
        inv_d = np.sqrt(d2)
        np.divide(1.0, inv_d, out=inv_d)
        # emission, strongest straight down: 0.25 + 0.75 max(0, dy / d)
        emit = dy * inv_d
        np.maximum(emit, zero, out=emit)
        emit *= np.float32(0.75)
        emit += np.float32(0.25)
        window = d2 * np.float32(1.0 / (light.range * light.range))
        window *= window
        np.subtract(1.0, window, out=window)
        np.maximum(window, zero, out=window)
        window *= window
        e = cos_d
        e *= inv_d
        e *= emit
        e *= window
        e *= np.float32(light.intensity)
        e /= np.maximum(d2, np.float32(MIN_DIST**2))
        idx = np.flatnonzero(e > MIN_CONTRIBUTION)
        if not len(idx):
            continue
        start = starts[idx]
        to = np.asarray(light.position, np.float32) - start
        dist = np.sqrt(np.einsum("ij,ij->i", to, to))
        to /= dist[:, None]
        blocked = occluded(start, to, dist - np.float32(SHADOW_OFFSET))
        lit = e[idx]
        lit[blocked] = 0.0
        shade[idx] += lit
    return soft_clip(shade).astype(np.float32)
