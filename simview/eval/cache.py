"""Stage caching for the evaluation pipeline: stamp files keyed by config + input fingerprints.

A stage writes its outputs, then (last) a stamp JSON holding the SHA-256 key of its config
and of its inputs' fingerprints. A later run reuses the outputs when the stamp exists, its key
is the same and every output still exists; an interrupted stage has no stamp and is redone.
No torch.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simview.eval.homes import HomeSource
from simview.io import atomic_write

log = logging.getLogger(__name__)

__all__ = [
    "Progress",
    "StageCache",
    "Timings",
    "file_fingerprint",
    "is_fresh",
    "safe_name",
    "stage_key",
    "write_stamp",
]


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


Progress = Callable[[str], None]


@dataclass
class Timings:
    """Stage timings of a run (written to ``timings.json``)."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    t0: float = field(default_factory=time.perf_counter)

    def add(self, home: str, stage: str, seconds: float, cached: bool) -> None:
        """Record one stage."""
        self.rows.append(
            {"home": home, "stage": stage, "seconds": round(seconds, 3), "cached": cached}
        )

    def per_stage(self) -> dict[str, float]:
        """Seconds per stage name, summed over homes."""
        out: dict[str, float] = {}
        for r in self.rows:
            out[r["stage"]] = round(out.get(r["stage"], 0.0) + r["seconds"], 3)
        return out

    def to_json(self, budgets: Sequence[tuple[str, float]]) -> dict[str, Any]:
        """The ``timings.json`` document."""
        per = self.per_stage()
        bud = dict(budgets)
        return {
            "total_s": round(time.perf_counter() - self.t0, 3),
            "per_stage_s": per,
            "budget_s": bud,
            "over_budget": [k for k, v in per.items() if k in bud and v > bud[k]],
            "stages": self.rows,
        }


class StageCache:
    """Runs stages unless their outputs are up to date; times them and reports progress.

    Args:
        work: ``REPORT_DIR/work``.
        timings: where stage timings are recorded.
        progress: called with one line per stage.
    """

    def __init__(self, work: Path, timings: Timings, progress: Progress | None = None) -> None:
        self.work = work
        self.timings = timings
        self._say = progress or (lambda s: None)

    def say(self, msg: str) -> None:
        """Log ``msg`` and pass it to the progress callback."""
        log.info(msg)
        self._say(msg)

    def home_dir(self, home: HomeSource) -> Path:
        """The work directory of ``home`` (created)."""
        d = self.work / safe_name(home.name)
        d.mkdir(parents=True, exist_ok=True)
        return d

    def run(
        self,
        home: HomeSource,
        stage: str,
        key_obj: Any,
        stamp: Path,
        outputs: Sequence[Path],
        fn: Callable[[], None],
    ) -> bool:
        """Run ``fn`` unless its outputs are fresh; returns True when reused."""
        key = stage_key(key_obj)
        t0 = time.perf_counter()
        if is_fresh(stamp, key, outputs):
            self.timings.add(home.name, stage, time.perf_counter() - t0, True)
            self.say(f"[{home.name}] {stage}: reusing {stamp.parent}")
            return True
        self.say(f"[{home.name}] {stage} ...")
        fn()
        dt = time.perf_counter() - t0
        write_stamp(stamp, key, key_obj, dt)
        self.timings.add(home.name, stage, dt, False)
        self.say(f"[{home.name}] {stage}: {dt:.1f} s")
        return False
