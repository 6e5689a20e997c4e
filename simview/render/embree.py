"""Embree 4 called from compiled loops: the ray queries of :mod:`simview.render.raycast`.

embreex (our Embree binding) traces one ray at a time behind a Python call that builds a dict
of result arrays; on a 640x480 exploration frame of the default home that wrapper is a fifth of
the cast. This module calls the same library (the ``libembree4`` that embreex's wheel bundles)
directly: numba loops fill Embree's 8-ray packets (``rtcIntersect8`` / ``rtcOccluded8``) from
the caller's arrays and read the hits back, with no Python per ray or per packet. The BVH is
built at Embree's high quality (spatial splits), which traces faster than embreex's medium
build; ``bench/shading.py`` measures both against embreex, and docs/benchmarks.md keeps the
numbers ("Rendering: Embree called directly").

Results equal embreex's except at ties: a ray through a shared edge may report the other face
of the two (the BVHs differ), never another distance beyond float rounding.

Where the bundled library cannot be found or loaded, :func:`available` is False and
:class:`~simview.render.raycast.Renderer` keeps using embreex.
"""

from __future__ import annotations

import ctypes
import logging
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba import types

log = logging.getLogger(__name__)

__all__ = ["Tracer", "available"]

# Embree 4 C API constants (rtcore_common.h, rtcore_buffer.h, rtcore_geometry.h)
_GEOMETRY_TRIANGLE = 0
_BUFFER_INDEX = 0
_BUFFER_VERTEX = 1
_FORMAT_UINT3 = 0x5003
_FORMAT_FLOAT3 = 0x9003
_BUILD_QUALITY = {"low": 0, "medium": 1, "high": 2}
_INVALID = 0xFFFFFFFF

# RTCRayHit8 as 32-bit words: the ray's 12 fields of 8 lanes, then the hit's
_ORG, _TNEAR, _DIR, _TIME, _TFAR, _MASK, _ID, _FLAGS = 0, 24, 32, 56, 64, 72, 80, 88
_U, _V, _PRIM, _GEOM = 120, 128, 136, 144
_WORDS = 256  # >= sizeof(RTCRayHit8) / 4 with every optional hit field

_lib: Any = None
_tried = False


def _library_path() -> Path | None:
    import embreex

    libs = Path(embreex.__file__).resolve().parent.parent / "embreex.libs"
    found = sorted(libs.glob("libembree4*.so*")) if libs.is_dir() else []
    return found[0] if found else None


def _load() -> Any:
    """The ctypes library, its symbols also made visible to numba's linker; None if absent."""
    global _lib, _tried
    if _tried:
        return _lib
    _tried = True
    try:
        path = _library_path()
        if path is None:
            log.info("no bundled libembree4 next to embreex; ray casts go through embreex")
            return None
        import llvmlite.binding as llvm

        lib = ctypes.CDLL(str(path))
        llvm.load_library_permanently(str(path))
    except (OSError, ImportError, RuntimeError) as e:
        log.info("cannot load libembree4 (%s); ray casts go through embreex", e)
        return None
    p = ctypes.c_void_p
    lib.rtcNewDevice.restype = p
    lib.rtcNewDevice.argtypes = [ctypes.c_char_p]
    lib.rtcNewScene.restype = p
    lib.rtcNewScene.argtypes = [p]
    lib.rtcNewGeometry.restype = p
    lib.rtcNewGeometry.argtypes = [p, ctypes.c_int]
    lib.rtcSetNewGeometryBuffer.restype = p
    lib.rtcSetNewGeometryBuffer.argtypes = [
        p, ctypes.c_int, ctypes.c_uint, ctypes.c_int, ctypes.c_size_t, ctypes.c_size_t
    ]  # fmt: skip
    lib.rtcSetSceneBuildQuality.argtypes = [p, ctypes.c_int]
    lib.rtcCommitGeometry.argtypes = [p]
    lib.rtcAttachGeometry.argtypes = [p, p]
    lib.rtcAttachGeometry.restype = ctypes.c_uint
    lib.rtcReleaseGeometry.argtypes = [p]
    lib.rtcCommitScene.argtypes = [p]
    lib.rtcReleaseScene.argtypes = [p]
    lib.rtcReleaseDevice.argtypes = [p]
    lib.rtcGetDeviceError.argtypes = [p]
    lib.rtcGetDeviceError.restype = ctypes.c_int
    _lib = lib
    return lib


def available() -> bool:
    """Whether the bundled Embree library loaded (else the renderer uses embreex)."""
    return _load() is not None


# (valid*, scene, rayhit8*, args*): pointers passed as 64-bit integers (same registers)
_sig = types.void(types.uint64, types.uint64, types.uint64, types.uint64)
_intersect8: Any = types.ExternalFunction("rtcIntersect8", _sig)
_occluded8: Any = types.ExternalFunction("rtcOccluded8", _sig)


@numba.njit(cache=True, nogil=True)
def _packet(buf):  # noqa: ANN001, ANN202
    """The RTCRayHit8 and the lane mask inside ``buf``, both 64-byte aligned as Embree wants.

    Returns float32 and uint32 views of the packet, its address, the int32 mask and its address.
    """
    base = (buf.ctypes.data + 63) // 64 * 64
    off = (base - buf.ctypes.data) // 4
    f = buf[off : off + _WORDS]
    valid = buf[off + _WORDS : off + _WORDS + 8].view(np.int32)
    return f, f.view(np.uint32), np.uint64(base), valid, np.uint64(base + 4 * _WORDS)


@numba.njit(cache=True, nogil=True)
def _load_rays(f, u, valid, o, d, far, s, m):  # noqa: ANN001, ANN202
    """Rays ``s .. s+m`` into the packet (unused lanes invalid)."""
    shared = len(o) == 1
    for j in range(8):
        k = s + j if j < m else s
        q = 0 if shared else k
        valid[j] = -1 if j < m else 0
        f[_ORG + j] = o[q, 0]
        f[_ORG + 8 + j] = o[q, 1]
        f[_ORG + 16 + j] = o[q, 2]
        f[_TNEAR + j] = 0.0
        f[_DIR + j] = d[k, 0]
        f[_DIR + 8 + j] = d[k, 1]
        f[_DIR + 16 + j] = d[k, 2]
        f[_TIME + j] = 0.0
        f[_TFAR + j] = far[k] if len(far) else np.inf
        u[_MASK + j] = 0xFFFFFFFF
        u[_ID + j] = k
        u[_FLAGS + j] = 0
        u[_GEOM + j] = 0xFFFFFFFF


@numba.njit(cache=True, nogil=True)
def _intersect(scene, o, d, face, t, bary, buf):  # noqa: ANN001, ANN202
    f, u, addr, valid, vaddr = _packet(buf)
    none = np.zeros(0, np.float32)
    n = len(d)
    for s in range(0, n, 8):
        m = min(8, n - s)
        _load_rays(f, u, valid, o, d, none, s, m)
        _intersect8(vaddr, scene, addr, np.uint64(0))
        for j in range(m):
            k = s + j
            if u[_GEOM + j] == 0xFFFFFFFF:
                face[k] = -1
                t[k] = np.inf
                bary[k, 0] = 0.0
                bary[k, 1] = 0.0
            else:
                face[k] = np.int32(u[_PRIM + j])
                t[k] = f[_TFAR + j]
                bary[k, 0] = f[_U + j]
                bary[k, 1] = f[_V + j]


@numba.njit(cache=True, nogil=True)
def _occluded(scene, o, d, far, hit, buf):  # noqa: ANN001, ANN202
    f, u, addr, valid, vaddr = _packet(buf)
    n = len(d)
    for s in range(0, n, 8):
        m = min(8, n - s)
        _load_rays(f, u, valid, o, d, far, s, m)
        _occluded8(vaddr, scene, addr, np.uint64(0))
        for j in range(m):
            hit[s + j] = f[_TFAR + j] == -np.inf  # Embree marks an occluded ray tfar = -inf


def _scratch() -> np.ndarray:
    """Room for an aligned packet and lane mask, per call (so threads may share a tracer)."""
    return np.zeros(_WORDS + 8 + 16, np.float32)


class Tracer:
    """One triangle mesh in an Embree 4 scene, queried by compiled loops.

    Args:
        vertices: (V, 3) float vertices.
        faces: (F, 3) int vertex indices.
        quality: Embree's BVH build quality, ``low`` | ``medium`` | ``high``.

    Raises:
        RuntimeError: the library is not available or Embree refused the mesh.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, quality: str = "high") -> None:
        if quality not in _BUILD_QUALITY:
            raise ValueError(f"quality must be one of {', '.join(_BUILD_QUALITY)}, got {quality!r}")
        lib = _load()
        if lib is None:
            raise RuntimeError("the bundled Embree library is not available")
        self._lib = lib
        verts = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
        tris = np.ascontiguousarray(faces, dtype=np.uint32).reshape(-1, 3)
        self._device = lib.rtcNewDevice(None)
        if not self._device:
            raise RuntimeError("rtcNewDevice failed")
        self._scene = lib.rtcNewScene(self._device)
        lib.rtcSetSceneBuildQuality(self._scene, _BUILD_QUALITY[quality])
        geom = lib.rtcNewGeometry(self._device, _GEOMETRY_TRIANGLE)
        vb = lib.rtcSetNewGeometryBuffer(geom, _BUFFER_VERTEX, 0, _FORMAT_FLOAT3, 12, len(verts))
        ib = lib.rtcSetNewGeometryBuffer(geom, _BUFFER_INDEX, 0, _FORMAT_UINT3, 12, len(tris))
        if not (vb and ib):
            lib.rtcReleaseGeometry(geom)
            self.close()
            raise RuntimeError(f"Embree refused the buffers (error {lib.rtcGetDeviceError(0)})")
        ctypes.memmove(vb, verts.ctypes.data, verts.nbytes)
        ctypes.memmove(ib, tris.ctypes.data, tris.nbytes)
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self._scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self._scene)
        err = lib.rtcGetDeviceError(self._device)
        if err:
            self.close()
            raise RuntimeError(f"Embree could not build the scene (error {err})")
        self._handle = np.uint64(self._scene)

    def intersect(
        self, origins: np.ndarray, directions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest hits: (face (N,) int32, -1 = miss; t (N,) float32, inf = miss; (N, 2) u, v).

        ``origins`` is (N, 3), or (1, 3) shared by every ray; float32 C-contiguous arrays.
        """
        self._check_open()
        n = len(directions)
        face = np.empty(n, np.int32)
        t = np.empty(n, np.float32)
        bary = np.empty((n, 2), np.float32)
        if n:
            _intersect(self._handle, origins, directions, face, t, bary, _scratch())
        return face, t, bary

    def occluded(self, origins: np.ndarray, directions: np.ndarray, far: np.ndarray) -> np.ndarray:
        """(N,) bool: does anything lie on each ray before ``far`` (float32 arrays as above)."""
        self._check_open()
        n = len(directions)
        hit = np.empty(n, np.bool_)
        if n:
            _occluded(self._handle, origins, directions, far, hit, _scratch())
        return hit

    def _check_open(self) -> None:
        if not getattr(self, "_scene", None):
            raise RuntimeError("this Embree tracer is closed")

    def close(self) -> None:
        """Release the scene and device (also on garbage collection)."""
        lib = getattr(self, "_lib", None)
        if lib is None:
            return
        if getattr(self, "_scene", None):
            lib.rtcReleaseScene(self._scene)
            self._scene = None
        if getattr(self, "_device", None):
            lib.rtcReleaseDevice(self._device)
            self._device = None

    def __del__(self) -> None:
        self.close()
