"""The one import site of Open3D (the ``mapping`` extra): ``pip install open3d-cpu``."""

from __future__ import annotations

from types import ModuleType

from simview.errors import SimViewError

#: What to install for ``simview map``.
INSTALL_HINT = "pip install open3d-cpu==0.19.0 (Debian: also apt-get install libusb-1.0-0)"


def open3d() -> ModuleType:
    """The ``open3d`` module.

    Raises:
        SimViewError: Open3D is not installed or cannot load (a missing system library such as
            ``libusb-1.0.so.0``), naming what to install.
    """
    try:
        import open3d as o3d  # heavy optional library: imported on use only
    except ImportError as e:
        raise SimViewError(
            f"simview map needs Open3D, which cannot be imported ({e}); {INSTALL_HINT}"
        ) from None
    return o3d
