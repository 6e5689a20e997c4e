"""Random draws the furniture samplers share: a float, one of several options, a material."""

from __future__ import annotations

import numpy as np

from simview.scene.furniture.palette import Palette


def uniform_float(rng: np.random.Generator, a: float, b: float) -> float:
    """A float drawn uniformly from [a, b)."""
    return float(rng.uniform(a, b))


def pick_one(
    rng: np.random.Generator, options: list[str] | tuple[str, ...], p: list[float] | None = None
) -> str:
    """One of ``options`` (with probabilities ``p``, default uniform)."""
    return str(options[int(rng.choice(len(options), p=p))])


def pick_upholstery(rng: np.random.Generator, pal: Palette, leather_p: float = 0.2) -> int:
    """A leather (probability ``leather_p``) or fabric material of the palette."""
    if rng.random() < leather_p:
        return pal.get("leather", int(rng.integers(pal.n("leather"))))
    return pal.get("fabric", int(rng.integers(pal.n("fabric"))))


def pick_wood(rng: np.random.Generator, pal: Palette) -> int:
    """One of the palette's woods."""
    return pal.get("wood", int(rng.integers(pal.n("wood"))))


def pick_metal(rng: np.random.Generator, pal: Palette) -> int:
    """One of the palette's metals."""
    return pal.get("metal", int(rng.integers(pal.n("metal"))))


def pick_paint(rng: np.random.Generator, pal: Palette) -> int:
    """One of the palette's paints."""
    return pal.get("paint", int(rng.integers(pal.n("paint"))))
