"""Stage caching for the evaluation pipeline: stamp files keyed by config + input fingerprints.

A stage writes its outputs, then (last) a stamp JSON holding the SHA-256 key of its config
and of its inputs' fingerprints. A later run reuses the outputs when the stamp exists, its key
is the same and every output still exists; an interrupted stage has no stamp and is redone.
No torch.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from simview.io import atomic_write

__all__ = ["file_fingerprint", "is_fresh", "safe_name", "stage_key", "write_stamp"]


def file_fingerprint(paths: Iterable[Path]) -> list[list[Any]]:
    """(path, size, mtime_ns) of every existing file; a missing file is listed with None."""
    out: list[list[Any]] = []
    for p in sorted(Path(x) for x in paths):
        if p.is_file():
            st = p.stat()
            out.append([str(p.resolve()), st.st_size, st.st_mtime_ns])
        else:
            out.append([str(p), None, None])
    return out


def stage_key(obj: Any) -> str:
    """SHA-256 hex of ``obj`` as canonical JSON (keys sorted, non-JSON values as str)."""
    raw = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(raw.encode()).hexdigest()


def is_fresh(stamp: Path, key: str, outputs: Iterable[Path]) -> bool:
    """Whether a stage's outputs can be reused: stamp present with ``key`` and outputs exist."""
    if not stamp.is_file():
        return False
    try:
        data = json.loads(stamp.read_text())
    except (OSError, ValueError):
        return False
    return bool(data.get("key") == key and all(Path(p).exists() for p in outputs))


def write_stamp(stamp: Path, key: str, what: Any, seconds: float) -> None:
    """Write a stage's stamp (atomically), last, after its outputs."""
    doc = {
        "key": key,
        "inputs": what,
        "seconds": round(seconds, 3),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    stamp.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(stamp, json.dumps(doc, indent=1, default=str) + "\n")


def safe_name(name: str) -> str:
    """``name`` usable as one path component (other characters become ``_``)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
