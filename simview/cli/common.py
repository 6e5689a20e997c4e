"""Small parsing helpers shared by the CLI modules."""

from __future__ import annotations

import argparse

from simview.errors import SimViewError


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT`` into positive (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return w, h


def parse_vec3(text: str) -> tuple[float, float, float]:
    """Parse ``X,Y,Z`` into three floats."""
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}") from None
    return x, y, z


def positive(value: float, what: str) -> float:
    """Return ``value`` or raise a one-line error when it is not > 0."""
    if not value > 0:
        raise SimViewError(f"{what} must be > 0, got {value}")
    return value
