"""Where models run: ``auto`` (CUDA when present), ``cpu`` or ``cuda`` (docs/scale.md).

The one resolver of a device name for the model stages (embedding, fine-tuning, keypoint
verification). ``SIMVIEW_DEVICE`` (set by the CLI's ``--device``, inherited by Ray tasks)
is the default of :func:`default_device`.
"""

from __future__ import annotations

import os

import torch

from simview.errors import SimViewError

__all__ = ["DEVICES", "DEVICE_ENV", "default_device", "resolve_device"]

DEVICES = ("auto", "cpu", "cuda")
DEVICE_ENV = "SIMVIEW_DEVICE"


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when a GPU is visible, else CPU; ``cuda`` without one is refused.

    Raises:
        SimViewError: an unknown name, or ``cuda`` on a machine without a CUDA GPU.
    """
    if name not in DEVICES:
        raise SimViewError(f"device must be one of {', '.join(DEVICES)}, got {name!r}")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise SimViewError("device cuda requested but no CUDA GPU is available; use --device cpu")
    return torch.device(name)


def default_device() -> torch.device:
    """The device of ``SIMVIEW_DEVICE`` (default ``auto``)."""
    return resolve_device(os.environ.get(DEVICE_ENV, "auto") or "auto")
