"""Small parsing helpers shared by the CLI modules."""

from __future__ import annotations

import argparse

from simview import validate
from simview.errors import SimViewError


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``WIDTHxHEIGHT`` into (width, height) within the frame limits.

    Raises:
        argparse.ArgumentTypeError: not ``WxH``, < 1, or over :func:`simview.validate.frame_size`.
    """
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    try:
        return validate.frame_size(w, h, "size")
    except SimViewError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def parse_vec3(text: str) -> tuple[float, float, float]:
    """Parse ``X,Y,Z`` into three finite floats."""
    try:
        x, y, z = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z (three numbers), got {text!r}") from None
    try:
        a, b, c = validate.vector([x, y, z], 3, "X,Y,Z")
    except SimViewError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return a, b, c


def positive(value: float, what: str) -> float:
    """Return ``value`` or raise a one-line error when it is not a finite number > 0."""
    return validate.positive(value, what)
