"""One family of number checks for every value a user or a file gives us.

Each check takes the value and the name of the parameter it came from (a flag such as
``--spacing``, or a place in a file such as ``intrinsics.json: fx``) and returns the value in its
plain Python / NumPy type, or raises :class:`~simview.errors.SimViewError` with one line that
names the parameter and shows what was given. Booleans are never numbers here (JSON ``true`` is
not ``1``), and strings are never parsed: a file that writes ``"hfov": "90"`` is refused.

Limits in force (see ``docs/security.md``):

- :data:`MAX_FRAME_SIDE` and :data:`MAX_FRAME_PIXELS` bound every frame we are asked to render
  or allocate (``--size``, an episode file's ``image_dimensions``, ``intrinsics.json``).
"""

from __future__ import annotations

import math
from numbers import Integral, Real
from typing import Any

import numpy as np

from simview.errors import SimViewError

#: Largest width or height of a frame we render or allocate, in pixels.
MAX_FRAME_SIDE = 8192
#: Largest number of pixels of such a frame (4096 x 4096): a ray-cast frame of this size needs
#: about 2 GiB of working memory.
MAX_FRAME_PIXELS = 4096 * 4096


def _is_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool | np.bool_)


def finite(value: Any, name: str) -> float:
    """``value`` as a finite float.

    Raises:
        SimViewError: when ``value`` is not a number (strings, None and booleans included) or is
            NaN or infinite.
    """
    if not _is_number(value):
        raise SimViewError(f"{name} must be a number, got {value!r}")
    try:
        out = float(value)
    except (OverflowError, ValueError):
        raise SimViewError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(out):
        raise SimViewError(f"{name} must be a finite number, got {value!r}")
    return out


def positive(value: Any, name: str) -> float:
    """``value`` as a finite float > 0.

    Raises:
        SimViewError: not a finite number, or <= 0.
    """
    out = finite(value, name)
    if not out > 0:
        raise SimViewError(f"{name} must be > 0, got {value!r}")
    return out


def non_negative(value: Any, name: str) -> float:
    """``value`` as a finite float >= 0.

    Raises:
        SimViewError: not a finite number, or < 0.
    """
    out = finite(value, name)
    if out < 0:
        raise SimViewError(f"{name} must be >= 0, got {value!r}")
    return out


def in_range(
    value: Any,
    name: str,
    lo: float,
    hi: float,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    unit: str = "",
) -> float:
    """``value`` as a finite float in ``[lo, hi]`` (an end is excluded when ``*_open``).

    Args:
        value: the value to check.
        name: the parameter, for the message.
        lo: lower end.
        hi: upper end.
        lo_open: exclude ``lo``.
        hi_open: exclude ``hi``.
        unit: appended to the range in the message (e.g. ``"degrees"``).

    Raises:
        SimViewError: not a finite number, or outside the range.
    """
    out = finite(value, name)
    below = out <= lo if lo_open else out < lo
    above = out >= hi if hi_open else out > hi
    if below or above:
        span = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        raise SimViewError(f"{name} must be in {span}{' ' + unit if unit else ''}, got {value!r}")
    return out


def integer(
    value: Any, name: str, *, min_value: int | None = None, max_value: int | None = None
) -> int:
    """``value`` as an int (a float with no fractional part, such as JSON ``512.0``, is accepted).

    Raises:
        SimViewError: not a whole number, or outside ``[min_value, max_value]``.
    """
    if isinstance(value, Integral) and not isinstance(value, bool | np.bool_):
        out = int(value)
    elif _is_number(value) and math.isfinite(float(value)) and float(value).is_integer():
        out = int(float(value))
    else:
        raise SimViewError(f"{name} must be a whole number, got {value!r}")
    if min_value is not None and out < min_value:
        raise SimViewError(f"{name} must be >= {min_value}, got {value!r}")
    if max_value is not None and out > max_value:
        raise SimViewError(f"{name} must be <= {max_value}, got {value!r}")
    return out


def vector(value: Any, n: int, name: str) -> tuple[float, ...]:
    """``value`` (a list or array of ``n`` numbers) as a tuple of finite floats.

    Raises:
        SimViewError: not a sequence of exactly ``n`` finite numbers.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple) or len(value) != n:
        raise SimViewError(f"{name} must be {n} finite numbers, got {_short(value)}")
    if not all(_is_number(v) and math.isfinite(float(v)) for v in value):
        raise SimViewError(f"{name} must be {n} finite numbers, got {_short(value)}")
    return tuple(float(v) for v in value)


def unit_quaternion(value: Any, name: str, *, atol: float = 1e-3) -> tuple[float, ...]:
    """A quaternion ``(x, y, z, w)`` within ``atol`` of unit norm, returned normalised.

    Raises:
        SimViewError: not 4 finite numbers, or ``| |q| - 1 | > atol``.
    """
    q = vector(value, 4, name)
    norm = math.sqrt(sum(v * v for v in q))
    if abs(norm - 1.0) > atol:
        raise SimViewError(
            f"{name} {list(q)} is not a unit quaternion [x, y, z, w] (|q| = {norm:.4f})"
        )
    return tuple(v / norm for v in q)


def rotation_matrix(value: Any, name: str, *, atol: float = 1e-3) -> np.ndarray:
    """A (3, 3) rotation: finite, orthonormal within ``atol``, determinant +1.

    Returns:
        (3, 3) float64 copy of the matrix.

    Raises:
        SimViewError: wrong shape, non-finite entries, not orthonormal, or a reflection.
    """
    r = number_array(value, name, shape=(3, 3))
    if not np.allclose(r @ r.T, np.eye(3), atol=atol):
        raise SimViewError(f"{name}: rotation is not orthonormal (not a rotation)")
    if np.linalg.det(r) < 0:
        raise SimViewError(f"{name}: rotation has determinant -1 (a reflection, not a rotation)")
    return r


def number_array(value: Any, name: str, *, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` (nested lists of numbers or an array) as a finite float64 array.

    Args:
        value: the value to check.
        name: the parameter, for the message.
        shape: the exact shape required, if any.

    Raises:
        SimViewError: not numbers (strings, None, booleans), ragged, wrong shape, or non-finite.
    """
    arr = _numeric(value, name, "numbers")
    if shape is not None and arr.shape != shape:
        dims = "x".join(str(s) for s in shape)
        raise SimViewError(f"{name} must be a {dims} array of numbers, got shape {arr.shape}")
    out = arr.astype(np.float64)
    if not np.all(np.isfinite(out)):
        raise SimViewError(f"{name} must hold finite numbers only (found NaN or inf)")
    return out


def int_array(
    value: Any, name: str, *, min_value: int | None = None, max_value: int | None = None
) -> np.ndarray:
    """``value`` (a flat list of whole numbers or an integer array) as a 1-D int64 array.

    Raises:
        SimViewError: not a flat list of whole numbers, or an entry outside
            ``[min_value, max_value]`` (the message shows the first offender and its index).
    """
    arr = _numeric(value, name, "whole numbers")
    if arr.ndim != 1:
        raise SimViewError(f"{name} must be a flat list of whole numbers, got shape {arr.shape}")
    if arr.dtype.kind == "f":
        ok = np.isfinite(arr) & (np.abs(arr) < 2.0**63)
        ok[ok] = arr[ok] == np.round(arr[ok])
        if not ok.all():
            i = int(np.argmin(ok))
            raise SimViewError(f"{name}[{i}] must be a whole number, got {arr[i]!r}")
    out = arr.astype(np.int64)
    if min_value is not None and (out < min_value).any():
        i = int(np.argmax(out < min_value))
        raise SimViewError(f"{name}[{i}] must be >= {min_value}, got {int(out[i])}")
    if max_value is not None and (out > max_value).any():
        i = int(np.argmax(out > max_value))
        raise SimViewError(f"{name}[{i}] must be <= {max_value}, got {int(out[i])}")
    return out


def frame_size(width: Any, height: Any, name: str = "frame size") -> tuple[int, int]:
    """A frame's ``(width, height)`` in pixels, checked against the frame limits.

    Each side must be in ``1..MAX_FRAME_SIDE`` and ``width * height <= MAX_FRAME_PIXELS``.

    Raises:
        SimViewError: not whole numbers, < 1, or over a limit (names the limit).
    """
    w = integer(width, f"{name} width", min_value=1)
    h = integer(height, f"{name} height", min_value=1)
    if w > MAX_FRAME_SIDE or h > MAX_FRAME_SIDE or w * h > MAX_FRAME_PIXELS:
        raise SimViewError(
            f"{name} {w}x{h} is over the limit (each side <= {MAX_FRAME_SIDE} px, "
            f"width x height <= {MAX_FRAME_PIXELS} px, e.g. 4096x4096)"
        )
    return w, h


def _numeric(value: Any, name: str, what: str) -> np.ndarray:
    """``value`` as an int or float array; strings, None, booleans and ragged lists refused."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise SimViewError(f"{name} must be {what}, got {_short(value)}") from None
    if arr.size == 0 and isinstance(value, list | tuple):
        return np.zeros(arr.shape, np.int64)  # NumPy makes [] float64; it holds no bad entry
    if arr.dtype.kind not in "iuf":
        raise SimViewError(f"{name} must be {what}, got {_short(value)}")
    return arr


def _short(value: Any, n: int = 60) -> str:
    """``repr(value)`` cut to ``n`` characters for a one-line message."""
    s = repr(value)
    return s if len(s) <= n else s[: n - 3] + "..."


__all__ = [
    "MAX_FRAME_PIXELS",
    "MAX_FRAME_SIDE",
    "finite",
    "frame_size",
    "in_range",
    "int_array",
    "integer",
    "non_negative",
    "number_array",
    "positive",
    "rotation_matrix",
    "unit_quaternion",
    "vector",
]
