"""The optional selective-verification files of a memory directory (docs/verify.md).

``verify_features.npz`` (no pickle: the verification views' local features) and
``verify_calibration.json`` (the fitted calibration), written by
:func:`write_verification` after the memory itself, read by :func:`read_verification`.
The rest of the memory directory's format is :mod:`simview.memory.files`, which re-exports these.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.io import atomic_path, write_json

__all__ = ["VERIFY_CALIBRATION", "VERIFY_FEATURES", "read_verification", "write_verification"]

#: Optional files of a memory prepared for selective verification (see the module docstring).
VERIFY_CALIBRATION = "verify_calibration.json"
VERIFY_FEATURES = "verify_features.npz"
_VERIFY_ARRAYS = {
    "obs_id": (np.int64, 1),
    "offsets": (np.int64, 1),
    "keypoints": (np.float32, 2),
    "descriptors": (np.float16, 2),  # float32 in files of before 2026-12-17, still read
    "sizes": (np.int64, 2),
}


def write_verification(
    mem_dir: Path | str, calibration: dict[str, Any], arrays: dict[str, np.ndarray]
) -> Path:
    """Add (or replace) a memory's verification files, each atomically, calibration last.

    Args:
        mem_dir: an existing memory directory.
        calibration: the calibration document (JSON-serialisable).
        arrays: the ``verify_features.npz`` arrays named in the module docstring.

    Raises:
        SimViewError: ``mem_dir`` is not a memory, or an array is missing.
    """
    d = Path(mem_dir).expanduser().resolve()
    if not (d / "header.json").is_file():
        raise SimViewError(f"{d}: not a memory directory (no header.json); run `simview register`")
    missing = sorted(set(_VERIFY_ARRAYS) - set(arrays))
    if missing:
        raise SimViewError(f"verification features lack {', '.join(missing)}")
    with atomic_path(d / VERIFY_FEATURES) as tmp, open(tmp, "wb") as fh:
        named: dict[str, Any] = {
            k: np.asarray(arrays[k], t) for k, (t, _) in _VERIFY_ARRAYS.items()
        }
        np.savez(fh, **named)
    write_json(d / VERIFY_CALIBRATION, calibration)
    return d


def read_verification(
    mem_dir: Path | str,
) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
    """A memory's verification files, or None when it has none (older memories).

    Returns:
        (calibration document, arrays as :func:`write_verification` took them).

    Raises:
        SimViewError: a malformed file (one line naming it).
    """
    d = Path(mem_dir).expanduser().resolve()
    cp, fp = d / VERIFY_CALIBRATION, d / VERIFY_FEATURES
    if not cp.is_file():
        return None
    try:
        doc = json.loads(cp.read_text())
    except (ValueError, OSError) as e:
        raise SimViewError(f"{cp}: not valid JSON ({e}); re-run the calibration") from None
    if not isinstance(doc, dict):
        raise SimViewError(f"{cp}: not a calibration document; re-run the calibration")
    try:
        with np.load(fp, allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k]) for k in _VERIFY_ARRAYS}
    except (OSError, ValueError, KeyError) as e:
        raise SimViewError(f"{fp}: unreadable ({e}); re-run the calibration") from None
    for k, (t, nd) in _VERIFY_ARRAYS.items():
        ok = (t, np.float32) if k == "descriptors" else (t,)
        if arrays[k].ndim != nd or arrays[k].dtype not in ok:
            raise SimViewError(f"{fp}: {k} is {arrays[k].dtype} {arrays[k].shape}; re-run it")
    off = arrays["offsets"]
    v = len(arrays["obs_id"])
    if (
        len(off) != v + 1
        or len(arrays["sizes"]) != v
        or (v and (off[0] != 0 or np.any(np.diff(off) < 0)))
        or off[-1] != len(arrays["keypoints"])
        or len(arrays["keypoints"]) != len(arrays["descriptors"])
    ):
        raise SimViewError(f"{fp}: offsets and arrays disagree; re-run the calibration")
    return doc, arrays
