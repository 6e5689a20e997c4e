"""Procedural, seeded, tileable textures (numpy only) for the generated homes.

Every function takes a :class:`numpy.random.Generator` and returns an (H, W, 3) uint8 image
that tiles seamlessly (the renderer wraps UVs), except the one-shot images (``screen``,
``painting``, ``rug``) which are mapped exactly once onto a quad. Colours are RGB in 0..255.
Row 0 is the top of the image (glTF convention).
"""

from __future__ import annotations

import numpy as np

Color = tuple[float, ...] | np.ndarray


def _smooth(t: np.ndarray) -> np.ndarray:
    return t * t * (3.0 - 2.0 * t)


def _upsample_periodic(grid: np.ndarray, h: int, w: int) -> np.ndarray:
    """Smoothly interpolate a (cy, cx) grid onto (h, w) pixels, wrapping at the edges."""
    cy, cx = grid.shape
    y = np.arange(h) * cy / h
    x = np.arange(w) * cx / w
    y0, x0 = np.floor(y).astype(np.int64), np.floor(x).astype(np.int64)
    fy, fx = _smooth(y - y0)[:, None], _smooth(x - x0)[None, :]
    y1, x1 = (y0 + 1) % cy, (x0 + 1) % cx
    a = grid[y0][:, x0]
    b = grid[y0][:, x1]
    c = grid[y1][:, x0]
    d = grid[y1][:, x1]
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def noise(
    rng: np.random.Generator,
    shape: tuple[int, int],
    cells: tuple[int, int],
    octaves: int = 4,
    persistence: float = 0.5,
) -> np.ndarray:
    """Tileable fractal value noise.

    Args:
        rng: random generator.
        shape: (H, W) output size in pixels.
        cells: (cy, cx) lattice cells of the first octave (more = finer).
        octaves: number of octaves, each with twice the cells.
        persistence: amplitude factor per octave.

    Returns:
        (H, W) float64 in [0, 1].
    """
    h, w = shape
    out = np.zeros((h, w))
    amp, total = 1.0, 0.0
    cy, cx = cells
    for _ in range(octaves):
        cy, cx = min(cy, h), min(cx, w)
        out += amp * _upsample_periodic(rng.random((cy, cx)), h, w)
        total += amp
        amp *= persistence
        cy, cx = cy * 2, cx * 2
    out /= total
    lo, hi = out.min(), out.max()
    return (out - lo) / max(hi - lo, 1e-9)


def _mix(a: Color, b: Color, t: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    return a * (1 - t[..., None]) + b * t[..., None]


def _u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def wood(rng: np.random.Generator, light: Color, dark: Color, size: int = 256) -> np.ndarray:
    """Wood grain running along the image width (u): rings warped by noise, plus fine streaks."""
    h = w = size
    warp = noise(rng, (h, w), (2, 3), octaves=3)
    rings_per_tile = int(rng.integers(9, 17))
    y = np.arange(h)[:, None] / h
    phase = (y * rings_per_tile + 0.9 * warp) % 1.0
    ring = np.abs(np.sin(np.pi * phase)) ** 0.6
    streak = noise(rng, (h, w), (32, 2), octaves=3)
    t = np.clip(0.55 * ring + 0.45 * streak, 0, 1)
    img = _mix(dark, light, t)
    img *= (0.92 + 0.16 * noise(rng, (h, w), (4, 4), octaves=2))[..., None]
    return _u8(img)


def planks(rng: np.random.Generator, light: Color, dark: Color, size: int = 256) -> np.ndarray:
    """Wooden floor boards: rows of planks with their own tone, staggered joints, dark seams."""
    h = w = size
    base = wood(rng, light, dark, size).astype(np.float64)
    n_rows = int(rng.choice([4, 6, 8]))
    ph = h // n_rows
    out = base.copy()
    for r in range(n_rows):
        rows = slice(r * ph, (r + 1) * ph if r < n_rows - 1 else h)
        shift = int(rng.integers(0, w))
        band = np.roll(base[rows], shift, axis=1) * rng.uniform(0.82, 1.12)
        joint = int(rng.integers(0, w))
        band[:, max(joint - 1, 0) : joint + 1] *= 0.55
        out[rows] = band
        out[r * ph, :] *= 0.5
    return _u8(out)


def fabric(
    rng: np.random.Generator,
    color: Color,
    size: int = 128,
    weave: str = "plain",
    accent: Color | None = None,
) -> np.ndarray:
    """Woven upholstery.

    Args:
        rng: random generator.
        color: base colour.
        size: pixels per side.
        weave: ``plain``, ``twill``, ``herringbone``, ``stripe``, ``check``, ``boucle`` or
            ``velvet``.
        accent: second colour for stripes and checks.
    """
    h = w = size
    y, x = np.mgrid[0:h, 0:w]
    c = np.asarray(color, np.float64)
    acc = c * 0.6 if accent is None else np.asarray(accent, np.float64)
    if weave == "plain":
        pat = ((x // 2 + y // 2) % 2) * 0.5 + 0.25
    elif weave == "twill":
        pat = (((x + y) // 2) % 4 < 2) * 0.6 + 0.2
    elif weave == "herringbone":
        band = (x // 16) % 2
        d = np.where(band == 0, x + y, x - y)
        pat = ((d // 2) % 4 < 2) * 0.6 + 0.2
    elif weave == "velvet":
        pat = 0.5 * noise(rng, (h, w), (8, 8), octaves=3) + 0.25
    elif weave == "boucle":
        pat = noise(rng, (h, w), (32, 32), octaves=2)
        pat = (pat > 0.55) * 0.7 + 0.15 * pat
    else:  # stripe / check: two colours
        pat = ((x // 2 + y // 2) % 2) * 0.4 + 0.3
    thread = noise(rng, (h, w), (h // 2, 4), octaves=2)
    t = 0.65 * pat + 0.35 * thread
    img = c * (0.78 + 0.4 * (t[..., None] - 0.5))
    if weave in ("stripe", "check"):
        period = int(rng.choice([16, 32, 64]))
        width = max(2, int(period * rng.uniform(0.15, 0.45)))
        mask = (x % period) < width
        if weave == "check":
            mask = mask | ((y % period) < width)
        img = np.where(mask[..., None], acc * (0.8 + 0.3 * (t[..., None] - 0.5)), img)
    img *= (0.93 + 0.14 * noise(rng, (h, w), (4, 4), octaves=2))[..., None]
    return _u8(img)


def leather(rng: np.random.Generator, color: Color, size: int = 128) -> np.ndarray:
    """Leather: soft mottling and fine creases."""
    h = w = size
    mott = noise(rng, (h, w), (4, 4), octaves=3)
    grain = noise(rng, (h, w), (48, 48), octaves=2)
    crease = np.abs(grain - 0.5) < 0.04
    img = np.asarray(color, np.float64) * (0.8 + 0.35 * mott[..., None])
    img[crease] *= 0.82
    img *= 1.0 + 0.1 * (grain[..., None] - 0.5)
    return _u8(img)


def plaster(
    rng: np.random.Generator, color: Color, size: int = 128, strength: float = 0.08
) -> np.ndarray:
    """Painted plaster: a low-contrast blend of coarse and fine noise."""
    h = w = size
    n = 0.6 * noise(rng, (h, w), (4, 4), octaves=4) + 0.4 * noise(rng, (h, w), (32, 32), octaves=2)
    img = np.asarray(color, np.float64) * (1.0 - strength + 2 * strength * n[..., None])
    return _u8(img)


def paint(rng: np.random.Generator, color: Color, size: int = 64) -> np.ndarray:
    """Lacquered or painted surface: almost flat with faint unevenness."""
    return plaster(rng, color, size, strength=0.035)


def tile(
    rng: np.random.Generator,
    color: Color,
    grout: Color,
    size: int = 256,
    n: int = 4,
    second: Color | None = None,
) -> np.ndarray:
    """Ceramic tiles: an n x n grid per texture repeat with grout lines and per-tile tone.

    ``second`` makes a checkerboard of two tile colours.
    """
    h = w = size
    y, x = np.mgrid[0:h, 0:w]
    ts = size // n
    ty, tx = y // ts, x // ts
    tone = rng.uniform(0.9, 1.08, (n, n))[np.minimum(ty, n - 1), np.minimum(tx, n - 1)]
    base = np.broadcast_to(np.asarray(color, np.float64), (h, w, 3)).copy()
    if second is not None:
        chk = ((ty + tx) % 2 == 1)[..., None]
        base = np.where(chk, np.asarray(second, np.float64), base)
    glaze = 0.94 + 0.1 * noise(rng, (h, w), (8, 8), octaves=3)
    img = base * (tone * glaze)[..., None]
    g = max(1, ts // 24)
    line = ((x % ts) < g) | ((y % ts) < g)
    img[line] = np.asarray(grout, np.float64)
    return _u8(img)


def carpet(rng: np.random.Generator, color: Color, size: int = 128) -> np.ndarray:
    """Carpet: dense speckled pile with a soft low-frequency shade."""
    h = w = size
    pile = rng.random((h, w))
    low = noise(rng, (h, w), (4, 4), octaves=3)
    img = np.asarray(color, np.float64) * (
        0.78 + 0.22 * pile[..., None] + 0.18 * (low[..., None] - 0.5)
    )
    return _u8(img)


def metal(rng: np.random.Generator, color: Color, size: int = 128) -> np.ndarray:
    """Brushed metal: fine streaks along u and a faint sheen gradient."""
    h = w = size
    streak = noise(rng, (h, w), (64, 2), octaves=3)
    sheen = noise(rng, (h, w), (2, 2), octaves=2)
    img = np.asarray(color, np.float64) * (
        0.82 + 0.18 * streak[..., None] + 0.12 * sheen[..., None]
    )
    return _u8(img)


def marble(rng: np.random.Generator, color: Color, vein: Color, size: int = 256) -> np.ndarray:
    """Stone worktop: turbulent veins over a mottled base."""
    h = w = size
    n = noise(rng, (h, w), (3, 3), octaves=5, persistence=0.6)
    x = np.arange(w)[None, :] / w
    v = np.abs(np.sin(2 * np.pi * (x * 2 + 3.0 * n)))
    t = np.clip(1 - v, 0, 1) ** 6
    base = _mix(color, np.asarray(color, np.float64) * 0.9, noise(rng, (h, w), (8, 8), octaves=3))
    img = base * (1 - t[..., None]) + np.asarray(vein, np.float64) * t[..., None]
    return _u8(img)


def ceramic(rng: np.random.Generator, color: Color, size: int = 64) -> np.ndarray:
    """Glazed ceramic: smooth with soft highlights."""
    return plaster(rng, color, size, strength=0.05)


def terracotta(rng: np.random.Generator, color: Color, size: int = 128) -> np.ndarray:
    """Unglazed clay: coarse mottling and grit."""
    h = w = size
    m = noise(rng, (h, w), (6, 6), octaves=3)
    grit = rng.random((h, w)) > 0.97
    img = np.asarray(color, np.float64) * (0.82 + 0.3 * m[..., None])
    img[grit] *= 0.8
    return _u8(img)


def wicker(rng: np.random.Generator, color: Color, size: int = 128) -> np.ndarray:
    """Basket weave for plant pots."""
    h = w = size
    y, x = np.mgrid[0:h, 0:w]
    cell = 8
    over = ((x // cell + y // cell) % 2) == 0
    lx, ly = (x % cell) / cell, (y % cell) / cell
    bump = np.where(over, np.sin(np.pi * ly), np.sin(np.pi * lx))
    img = np.asarray(color, np.float64) * (0.6 + 0.45 * bump[..., None])
    img *= (0.9 + 0.2 * noise(rng, (h, w), (8, 8), octaves=2))[..., None]
    return _u8(img)


def leaves(
    rng: np.random.Generator, color: Color, size: int = 128, variegated: bool = False
) -> np.ndarray:
    """Leaf surface: veins along u, mottled tone, optional pale variegation."""
    h = w = size
    y, x = np.mgrid[0:h, 0:w]
    c = np.asarray(color, np.float64)
    m = noise(rng, (h, w), (4, 4), octaves=3)
    img = c * (0.75 + 0.45 * m[..., None])
    mid = np.abs(y - h / 2) < max(1, h // 64)
    side = np.abs(((x + np.abs(y - h / 2) * 1.2) % (w / 6)) - 1) < 1
    img[mid] = c * 1.35
    img[side] = c * 1.15
    if variegated:
        v = noise(rng, (h, w), (6, 3), octaves=3) > 0.62
        img[v] = _mix(c, (225, 230, 170), np.full(int(v.sum()), 0.7))
    return _u8(img)


def soil(rng: np.random.Generator, size: int = 64) -> np.ndarray:
    """Potting soil: dark, grainy."""
    h = w = size
    img = np.asarray((70, 52, 38), np.float64) * (0.6 + 0.6 * rng.random((h, w, 1)))
    return _u8(img)


def _blobs(
    rng: np.random.Generator, img: np.ndarray, n: int, palette: np.ndarray, soft: bool
) -> None:
    h, w = img.shape[:2]
    y, x = np.mgrid[0:h, 0:w]
    for _ in range(n):
        cy, cx = rng.uniform(0, h), rng.uniform(0, w)
        ry, rx = rng.uniform(0.04, 0.3) * h, rng.uniform(0.04, 0.3) * w
        d = ((y - cy) / ry) ** 2 + ((x - cx) / rx) ** 2
        col = palette[rng.integers(len(palette))] * rng.uniform(0.7, 1.2)
        a = np.clip(1.5 - d, 0, 1) if soft else (d < 1).astype(np.float64)
        img[:] = img * (1 - a[..., None]) + col * a[..., None]


def screen(rng: np.random.Generator, width: int = 256, height: int = 144) -> np.ndarray:
    """Image-like TV content: a random scene (sky, horizon, shapes), a slide or a menu grid."""
    h, w = height, width
    kind = int(rng.integers(3))
    y, x = np.mgrid[0:h, 0:w]
    hue = rng.uniform(0, 255, (6, 3))
    if kind == 0:  # landscape: sky gradient, hills, sun, blobs
        top, bottom = rng.uniform(60, 240, 3), rng.uniform(120, 255, 3)
        img = _mix(top, bottom, np.broadcast_to(y / h, (h, w)).astype(np.float64))
        horizon = h * rng.uniform(0.45, 0.7) + h * 0.12 * (noise(rng, (1, w), (1, 6), 3)[0] - 0.5)
        ground = rng.uniform(30, 160, 3)
        img = np.where(
            (y > horizon[None, :])[..., None], ground * (0.7 + 0.5 * (y / h))[..., None], img
        )
        sx, sy, sr = (
            rng.uniform(0.1, 0.9) * w,
            rng.uniform(0.1, 0.4) * h,
            rng.uniform(0.04, 0.1) * w,
        )
        sun = ((x - sx) ** 2 + (y - sy) ** 2) < sr**2
        img[sun] = rng.uniform(200, 255, 3)
        _blobs(rng, img, int(rng.integers(3, 9)), hue, soft=True)
    elif kind == 1:  # presenter / slide: flat panels, a face-like blob, text bars
        img = np.broadcast_to(rng.uniform(20, 230, 3), (h, w, 3)).copy()
        _blobs(rng, img, int(rng.integers(2, 5)), hue, soft=False)
        for _ in range(int(rng.integers(2, 6))):
            y0 = int(rng.integers(0, h - 8))
            x0 = int(rng.integers(0, w // 2))
            img[y0 : y0 + int(rng.integers(3, 8)), x0 : x0 + int(rng.integers(w // 6, w // 2))] = (
                rng.uniform(0, 255, 3)
            )
    else:  # streaming menu: dark background, a grid of coloured thumbnails
        img = np.broadcast_to(rng.uniform(5, 40, 3), (h, w, 3)).copy()
        nx, ny = int(rng.integers(3, 6)), int(rng.integers(2, 4))
        cw, chh = w // nx, h // (ny + 1)
        for j in range(ny):
            for i in range(nx):
                tile_img = img[(j + 1) * chh + 2 : (j + 2) * chh - 2, i * cw + 3 : (i + 1) * cw - 3]
                tile_img[:] = rng.uniform(30, 255, 3)
                _blobs(rng, tile_img, 2, hue, soft=True)
        img[2 : chh - 4, 4 : w // 2] = rng.uniform(60, 255, 3)
    img *= (0.9 + 0.2 * noise(rng, (h, w), (4, 8), octaves=3))[..., None]
    scan = (y % 3 == 0)[..., None]
    img = np.where(scan, img * 0.93, img)
    return _u8(img)


def painting(rng: np.random.Generator, width: int = 128, height: int = 128) -> np.ndarray:
    """Wall art: abstract blocks and blobs, or a soft landscape."""
    h, w = height, width
    pal = rng.uniform(20, 245, (5, 3))
    if rng.random() < 0.5:
        img = np.broadcast_to(pal[0], (h, w, 3)).copy()
        for _ in range(int(rng.integers(3, 8))):
            y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
            img[
                y0 : y0 + int(rng.integers(h // 8, h // 2)),
                x0 : x0 + int(rng.integers(w // 8, w // 2)),
            ] = pal[rng.integers(1, 5)]
        _blobs(rng, img, int(rng.integers(1, 4)), pal, soft=False)
    else:
        return screen(rng, w, h)
    img *= (0.88 + 0.2 * noise(rng, (h, w), (16, 16), octaves=2))[..., None]
    return _u8(img)


def rug(
    rng: np.random.Generator, colors: np.ndarray, width: int = 256, height: int = 192
) -> np.ndarray:
    """A whole rug (mapped once): border bands plus a medallion, stripes or a lattice field."""
    h, w = height, width
    y, x = np.mgrid[0:h, 0:w]
    c = np.asarray(colors, np.float64)
    kind = int(rng.integers(3))
    u, v = (x + 0.5) / w - 0.5, (y + 0.5) / h - 0.5
    if kind == 0:
        d = np.abs(u) * 1.3 + np.abs(v) * 1.8
        field = (d * rng.uniform(6, 12)).astype(np.int64) % 3
    elif kind == 1:
        field = (x // int(rng.integers(8, 32))) % 3
    else:
        per = int(rng.integers(16, 40))
        field = ((x + y) // per + (x - y + 1000) // per) % 3
    img = c[field % len(c)]
    edge = np.minimum(np.minimum(x, w - 1 - x) / w, np.minimum(y, h - 1 - y) / h)
    band = edge < rng.uniform(0.05, 0.1)
    inner_band = (edge > 0.11) & (edge < 0.13)
    img[band] = c[0] * 0.6
    img[inner_band] = c[-1]
    pile = rng.random((h, w))
    img = img * (0.8 + 0.25 * pile[..., None])
    return _u8(img)
