"""The lit renderer's colour pass, compiled (numba): albedo, ceiling lights, shadow rays.

:meth:`simview.render.raycast.Renderer.colour` in ``"rooms"`` lighting calls :func:`shade_rooms`
for the pixels a frame needs. It computes the same formula as the NumPy reference
:func:`simview.render.lighting.light_shade` (module docstring there), pixel by pixel in
float32, in three compiled passes around two Embree occlusion queries:

1. every pixel's hit point, normal (turned to the camera) and each light's contribution ``e``;
   shadow rays for the pairs (pixel, light) with ``e`` above
   :data:`~simview.render.lighting.MIN_CONTRIBUTION` at the **anchor** pixels, those whose row
   and column are multiples of ``stride`` (all pixels when ``stride`` is 1);
2. a pair at any other pixel takes the anchors' answer when every anchor around it (the
   nearest ones on its row, its column, or the four corners of its cell) is a pixel of this
   pass on the same instance, faces within :data:`NORMAL_COS` of the same way, traced its ray
   to that light and got the same answer (all lit or all shadowed); otherwise it casts its own
   ray in a second query;
3. shade = ambient + the unshadowed contributions (lights in order), rolled off above the knee
   (:func:`~simview.render.lighting.soft_clip`), times the albedo and the frame's colour gain.

With ``stride`` 1 the pixels are those of the reference to within one level (float32 rounding
of ``exp`` and of sums in another order). With the default ``stride`` 2 a pixel's shadow can
differ from its own ray's only where a shadow's edge or a gap in it is narrower than the anchor
spacing and falls between anchors that agree; docs/benchmarks.md has the share of pixels that
changed and the time saved.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numba
import numpy as np

from simview.render.lighting import (
    KNEE,
    MAX_GAIN,
    MIN_CONTRIBUTION,
    MIN_DIST,
    SHADOW_OFFSET,
    PointLight,
)

#: Anchor spacing of the shadow rays in pixels (1 = every pixel traces its own).
SHADOW_STRIDE = 2
#: Neighbouring anchors share their shadow only when their normals' cosine is at least this.
NORMAL_COS = 0.9

#: Tests occlusion: (origins (N, 3), directions (N, 3), distances (N,)) -> (N,) bool blocked.
OccludedFn = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]

_F32 = np.float32


class AlbedoTables:
    """The per-face colour tables of a renderer, as the compiled pass reads them.

    Args:
        face_color: (F+1, 3) uint8 material colour (last row: misses, black).
        face_kind: (F+1,) uint8 0 flat, 1 textured, 2 vertex colours.
        tex_tab: (F+1, 8) float32 UVs and texture size of textured faces, or None.
        tex_base: (F+1,) int64 offset of each face's texture in ``texels``, or None.
        tex_w: (F+1,) int64 width of each face's texture, or None.
        texels: (T,) uint32 RGBA texels of every texture, or None.
        vc_tab: (F+1, 9) float32 vertex colours of vertex-coloured faces, or None.
    """

    def __init__(
        self,
        face_color: np.ndarray,
        face_kind: np.ndarray,
        tex_tab: np.ndarray | None,
        tex_base: np.ndarray | None,
        tex_w: np.ndarray | None,
        texels: np.ndarray | None,
        vc_tab: np.ndarray | None,
    ) -> None:
        self.face_color = np.ascontiguousarray(face_color, np.uint8)
        self.face_kind = np.ascontiguousarray(face_kind, np.uint8)
        n = len(self.face_kind)
        self.tex_tab = _or_empty(tex_tab, (n, 8), np.float32)
        self.tex_base = _or_empty(tex_base, (n,), np.int64)
        self.tex_w = _or_empty(tex_w, (n,), np.int64)
        self.texels = _or_empty(texels, (1,), np.uint32)
        self.vc_tab = _or_empty(vc_tab, (n, 9), np.float32)


def _or_empty(a: np.ndarray | None, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    if a is None:
        return np.zeros(shape, dtype)
    return np.ascontiguousarray(a, dtype)


class LightTables:
    """A renderer's lights as arrays: positions (L, 3), intensities (L,), 1 / range² (L,)."""

    def __init__(self, lights: Sequence[PointLight]) -> None:
        self.count = len(lights)
        self.position = np.array([lt.position for lt in lights], np.float32).reshape(-1, 3)
        self.intensity = np.array([lt.intensity for lt in lights], np.float32)
        # as the reference: float32 of the float64 1 / (R * R)
        self.inv_range2 = np.array([1.0 / (lt.range * lt.range) for lt in lights], np.float32)


def shade_rooms(
    face: np.ndarray,
    t: np.ndarray,
    bary: np.ndarray,
    dirs: np.ndarray,
    origin: np.ndarray,
    pixels: np.ndarray,
    width: int,
    height: int,
    face_normal: np.ndarray,
    face_instance: np.ndarray,
    albedo: AlbedoTables,
    lights: LightTables,
    ambient: float,
    gain: np.ndarray | None,
    occluded: OccludedFn,
    stride: int = SHADOW_STRIDE,
) -> np.ndarray:
    """(n, 3) uint8 lit colour of the given pixels of one frame (passes in the module docstring).

    Args:
        face: (H*W,) int32 triangle hit by each pixel's ray (-1 = miss), row-major.
        t: (H*W,) float32 distance along each ray.
        bary: (H*W, 2) float32 Embree (u, v) of each hit.
        dirs: (H*W, 3) float32 world ray directions.
        origin: (3,) float32 camera centre.
        pixels: (n,) int64 row-major indices of the pixels to colour, ascending; the result
            is the same whatever the other pixels are (the anchors around them are traced too).
        width: the frame's width in pixels.
        height: its height.
        face_normal: (F, 3) float32 unit face normals.
        face_instance: (F+1,) int32 instance id per face (last row: misses).
        albedo: the colour tables.
        lights: the lights.
        ambient: ambient term.
        gain: (3,) float32 colour factors of the frame, or None.
        occluded: the shadow-ray query (Embree).
        stride: anchor spacing of the shadow rays (1 = every pixel).
    """
    f32 = _F32
    stride = max(1, int(stride))
    wanted = np.ascontiguousarray(pixels, np.int64)
    if stride > 1:  # the anchors around every wanted pixel join the pass (not coloured out)
        mark = np.zeros(width * height, np.uint8)
        _mark_anchors(wanted, width, height, stride, mark)
        px = np.flatnonzero(mark).astype(np.int64)
    else:
        px = wanted
    g = np.ones(3, np.float32) if gain is None else np.ascontiguousarray(gain, np.float32)
    n, nl = len(px), lights.count
    # every array is allocated by NumPy: numba's own allocations cost a page fault per page here
    pts = np.zeros((3, n), np.float32)
    nrm = np.zeros((3, n), np.float32)
    e = np.empty((nl, n), np.float32)
    index = np.full(width * height, -1, np.int32)
    _contributions(
        face, t, dirs, np.ascontiguousarray(origin, np.float32), px, face_normal,
        lights.position, lights.intensity, lights.inv_range2, pts, nrm, e, index,
    )  # fmt: skip
    vis = np.full((nl, n), -1, np.int8)  # -1 not traced, 0 lit, 1 shadowed
    if nl:
        nb = np.empty((n, 4), np.int64)
        _neighbours(px, index, width, stride, face, face_instance, nrm, f32(NORMAL_COS), nb)
        pairs = np.empty(n * nl, np.int64)
        for first in (True, False):
            m = _pairs(e, nb, vis, first, pairs)
            if not m:
                continue
            starts = np.empty((m, 3), np.float32)
            to = np.empty((m, 3), np.float32)
            far = np.empty(m, np.float32)
            _rays(pts, nrm, lights.position, pairs[:m], n, starts, to, far)
            blocked = np.asarray(occluded(starts, to, far), bool)
            vis.reshape(-1)[pairs[:m]] = blocked.astype(np.int8)
    out = np.zeros((n, 3), np.uint8)
    _colour(
        face, bary, px, e, vis, f32(ambient), g,
        albedo.face_color, albedo.face_kind, albedo.tex_tab, albedo.tex_base, albedo.tex_w,
        albedo.texels, albedo.vc_tab, out,
    )  # fmt: skip
    if px is wanted:
        return out
    return out[mark[px] == 2]


@numba.njit(cache=True, nogil=True)
def _mark_anchors(wanted, width, height, stride, mark):  # noqa: ANN001, ANN202
    """``mark``: 2 at the wanted pixels, 1 at the other anchors around them (in the frame)."""
    for p in wanted:
        row = p // width
        col = p - row * width
        ra = row % stride
        ca = col % stride
        for i in range(2 if ra else 1):
            rr = row - ra + i * stride
            for jj in range(2 if ca else 1):
                cc = col - ca + jj * stride
                if rr < height and cc < width and mark[rr * width + cc] == 0:
                    mark[rr * width + cc] = 1
    for p in wanted:
        mark[p] = 2


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _contributions(face, t, dirs, origin, px, face_normal, lpos, lint, linv_r2, pts, nrm, e, index):  # noqa: ANN001, ANN202, PLR0913
    """Fills hit points, camera-facing normals, contributions and the pixel → column map.

    Points and normals are (3, n) (normals left 0 at misses), contributions (L, n): light-major,
    so that the inner loop runs over pixels (SIMD).
    """
    n = len(px)
    nl = len(lint)
    zero = np.float32(0.0)
    for k in range(n):
        p = px[k]
        index[p] = k
        f = face[p]
        if f < 0:
            continue
        tk = t[p]
        d0, d1, d2 = dirs[p, 0], dirs[p, 1], dirs[p, 2]
        pts[0, k] = origin[0] + tk * d0
        pts[1, k] = origin[1] + tk * d1
        pts[2, k] = origin[2] + tk * d2
        a, b, c = face_normal[f, 0], face_normal[f, 1], face_normal[f, 2]
        if a * d0 + b * d1 + c * d2 > zero:
            a, b, c = -a, -b, -c
        nrm[0, k], nrm[1, k], nrm[2, k] = a, b, c
    c075 = np.float32(0.75)
    c025 = np.float32(0.25)
    one = np.float32(1.0)
    min_d2 = np.float32(MIN_DIST**2)
    x, y, z = pts[0], pts[1], pts[2]
    nx, ny, nz = nrm[0], nrm[1], nrm[2]
    for j in range(nl):
        lx, ly, lz = lpos[j, 0], lpos[j, 1], lpos[j, 2]
        inv_r2 = linv_r2[j]
        inten = lint[j]
        ej = e[j]
        for k in range(n):
            dx = lx - x[k]
            dy = ly - y[k]
            dz = lz - z[k]
            dd = dx * dx
            dd += dy * dy
            dd += dz * dz
            cos_d = nx[k] * dx
            cos_d += ny[k] * dy
            cos_d += nz[k] * dz
            cos_d = max(cos_d, zero)
            inv_d = one / np.sqrt(dd)
            emit = max(dy * inv_d, zero) * c075 + c025
            w = dd * inv_r2
            w = w * w
            w = max(one - w, zero)
            w = w * w
            v = cos_d * inv_d
            v = v * emit
            v = v * w
            v = v * inten
            ej[k] = v / max(dd, min_d2)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _neighbours(px, index, width, stride, face, face_instance, nrm, ncos, nb):  # noqa: ANN001, ANN202
    """Fills (n, 4) ``nb``: the anchors around each pixel that may share their shadows with it.

    A row is ``[-1, -2, -2, -2]`` for an anchor pixel itself; the columns of the 2 or 4 anchors
    around a pixel, padded with -2, when they may share; ``[-1, -1, -1, -1]`` when one of them
    is outside this pass, on another instance or facing another way (it casts its own rays).
    """
    n = len(px)
    npix = len(index)
    for k in range(n):
        p = px[k]
        row = p // width
        col = p - row * width
        ra = row % stride
        ca = col % stride
        nb[k, 0], nb[k, 1], nb[k, 2], nb[k, 3] = -1, -2, -2, -2
        if ra == 0 and ca == 0:
            continue
        inst = face_instance[face[p]]
        cnt = 0
        ok = True
        for i in range(2 if ra else 1):
            rr = row - ra + i * stride
            for jj in range(2 if ca else 1):
                cc = col - ca + jj * stride
                q = rr * width + cc
                ka = index[q] if cc < width and q < npix else -1
                if ka < 0 or face_instance[face[px[ka]]] != inst:
                    ok = False
                elif (
                    nrm[0, k] * nrm[0, ka] + nrm[1, k] * nrm[1, ka] + nrm[2, k] * nrm[2, ka] < ncos
                ):
                    ok = False
                nb[k, cnt] = ka
                cnt += 1
        if not ok:
            nb[k, 0], nb[k, 1], nb[k, 2], nb[k, 3] = -1, -1, -1, -1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pairs(e, nb, vis, first, pairs):  # noqa: ANN001, ANN202
    """Writes the (light, pixel) pairs of one shadow query into ``pairs``; returns their count.

    Pairs are ``j * n + k``. First the anchors' pairs; then the other pixels' pairs that their
    anchors (``nb``) cannot decide: one of them did not trace that light or they disagree (the
    decided ones get the anchors' answer in ``vis``).
    """
    nl, n = e.shape
    m = 0
    thr = np.float32(MIN_CONTRIBUTION)
    for j in range(nl):
        ej = e[j]
        vj = vis[j]
        for k in range(n):
            if not ej[k] > thr:
                continue
            a0 = nb[k, 0]
            if first:
                if a0 == -1 and nb[k, 1] == -2:  # an anchor
                    pairs[m] = j * n + k
                    m += 1
                continue
            if a0 == -1 and nb[k, 1] == -2:
                continue  # anchors were traced in the first query
            agreed = -1
            if a0 >= 0:
                agreed = vj[a0]
                for i in range(1, 4):
                    ka = nb[k, i]
                    if ka == -2:
                        break
                    if vj[ka] != agreed:
                        agreed = -1
                        break
            if agreed >= 0:
                vj[k] = agreed
            else:
                pairs[m] = j * n + k
                m += 1
    return m


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rays(pts, nrm, lpos, pairs, n, starts, to, far):  # noqa: ANN001, ANN202
    """Fills the shadow rays of ``pairs``: start (off the surface), unit direction, length."""
    off = np.float32(SHADOW_OFFSET)
    for i in range(len(pairs)):
        j = pairs[i] // n
        k = pairs[i] - j * n
        sx = pts[0, k] + off * nrm[0, k]
        sy = pts[1, k] + off * nrm[1, k]
        sz = pts[2, k] + off * nrm[2, k]
        tx = lpos[j, 0] - sx
        ty = lpos[j, 1] - sy
        tz = lpos[j, 2] - sz
        dist = np.sqrt(tx * tx + ty * ty + tz * tz)
        starts[i, 0], starts[i, 1], starts[i, 2] = sx, sy, sz
        to[i, 0], to[i, 1], to[i, 2] = tx / dist, ty / dist, tz / dist
        far[i] = dist - off


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _colour(
    face,
    bary,
    px,
    e,
    vis,
    ambient,
    gain,
    face_color,
    face_kind,
    tex_tab,
    tex_base,
    tex_w,
    texels,
    vc_tab,
    out,
):  # noqa: ANN001, ANN202, PLR0913
    """Fills ``out`` with albedo × soft-clipped shade × gain, rounded as the reference rounds."""
    nl, n = e.shape
    knee = np.float32(KNEE)
    span = np.float32(MAX_GAIN - KNEE)
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    top = np.float32(255.0)
    for k in range(n):
        p = px[k]
        f = face[p]
        if f < 0:
            continue
        s = np.float32(ambient)
        for j in range(nl):
            if vis[j, k] == 0:
                s += e[j, k]
        if s > knee:
            over = max(s - knee, zero)
            s = knee + span * (one - np.exp(-over / span))
        kind = face_kind[f]
        w1 = bary[p, 0]
        w2 = bary[p, 1]
        r = np.float32(face_color[f, 0])
        g = np.float32(face_color[f, 1])
        b = np.float32(face_color[f, 2])
        if kind == 1:
            u = tex_tab[f, 0] + w1 * tex_tab[f, 2] + w2 * tex_tab[f, 4]
            v = tex_tab[f, 1] + w1 * tex_tab[f, 3] + w2 * tex_tab[f, 5]
            u -= np.floor(u)
            v -= np.floor(v)
            tw = tex_tab[f, 6]
            th = tex_tab[f, 7]
            col = np.int64(min(u * tw, tw - one))
            row = np.int64(min(v * th, th - one))
            texel = texels[tex_base[f] + row * tex_w[f] + col]
            r = np.float32(texel & 0xFF)
            g = np.float32((texel >> 8) & 0xFF)
            b = np.float32((texel >> 16) & 0xFF)
        elif kind == 2:
            cr = vc_tab[f, 0] + w1 * vc_tab[f, 3] + w2 * vc_tab[f, 6] + half
            cg = vc_tab[f, 1] + w1 * vc_tab[f, 4] + w2 * vc_tab[f, 7] + half
            cb = vc_tab[f, 2] + w1 * vc_tab[f, 5] + w2 * vc_tab[f, 8] + half
            r = np.float32(np.uint8(min(max(cr, zero), top)))
            g = np.float32(np.uint8(min(max(cg, zero), top)))
            b = np.float32(np.uint8(min(max(cb, zero), top)))
        out[k, 0] = np.uint8(min(r * (s * gain[0]) + half, top))
        out[k, 1] = np.uint8(min(g * (s * gain[1]) + half, top))
        out[k, 2] = np.uint8(min(b * (s * gain[2]) + half, top))
