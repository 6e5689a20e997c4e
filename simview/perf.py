"""Process-wide performance settings.

:func:`tune_malloc` keeps glibc from handing large buffers back to the kernel after every use.
By default glibc serves allocations above 32 MiB with a fresh ``mmap`` and unmaps them on
``free``; PyTorch's activations on 224-px batches are that large (a (32, 96, 112, 112) float32
map is 154 MB), so every training or embedding step page-faults them in again. Measured on the
2-core development machine (2026-12-15, EfficientNet-Lite0, batch 32 pairs): a naive fine-tuning
step spent 0.54 s of 1.49 s in the kernel (390k minor faults); with the thresholds raised it
takes 1.18 s and 4k faults. The ``simview`` command calls it at start-up; set
``SIMVIEW_MALLOC_TUNING=0`` to keep glibc's defaults.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import sys

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Allocations up to this size come from the heap and freed memory up to this size stays there.
THRESHOLD = 1 << 30

_done: bool | None = None


def tune_malloc() -> bool:
    """Raise glibc's mmap and trim thresholds to :data:`THRESHOLD` (once per process).

    Returns:
        True when the thresholds were set; False on other C libraries or platforms, or when
        ``SIMVIEW_MALLOC_TUNING=0``.
    """
    global _done
    if _done is not None:
        return _done
    _done = False
    if os.environ.get("SIMVIEW_MALLOC_TUNING", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    ok = bool(mallopt(_M_MMAP_THRESHOLD, THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, THRESHOLD))
    log.debug("malloc thresholds %s", "raised" if ok else "unchanged (mallopt refused)")
    _done = ok
    return ok
