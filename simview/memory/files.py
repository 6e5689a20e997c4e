"""The memory directory's format: its header records, tables and atomic save (one owner).

A memory directory (docs/contracts.md, memory) holds

- ``vectors.npy``: (N, d) float32 or float16, L2-normalised rows, sorted by instance id
  (then obs_id), so each instance's vectors are one contiguous segment;
- ``observations.parquet``: row i ↔ vector i: ``obs_id`` int64 (unique in the memory),
  ``instance_id`` int32, ``crop`` str (absolute path), ``source`` int32 (index into the
  header's ``sources``), ``source_obs_id`` int64 (the obs_id in that observation directory);
- ``instances.parquet``: one row per instance of the map(s): ``instance_id`` int32,
  ``category`` str, ``region`` int32, ``cx cy cz`` float64 centroid (null when unknown),
  ``min_x min_y min_z max_x max_y max_z`` float64 bounds (null when unknown), ``n_obs`` int32;
- ``header.json``: ``format_version`` (int), ``encoder``, ``encoder_spec``, ``weights``,
  ``weights_sha256``, ``preprocess``, ``dim``, ``simview_version``, ``sources`` (one entry per
  observation directory: ``path``, ``scene``, ``scene_dir``, ``free_space_dir``, ``n_obs``,
  ``obs_id_offset``), ``dtype``, ``count``, ``n_instances``, ``precision``, ``created``.

obs_ids stay unique when several observation directories are registered (at once or with
``append``): the obs_ids of source ``s`` are shifted by ``sources[s].obs_id_offset``
(0 for the first source, so a one-directory memory keeps the directory's obs_ids); the original
id is kept in ``source_obs_id``. All sources must describe the same scene.

Saving is atomic: everything is written and fsynced into a temporary directory next to the
target, then the old directory is renamed away, the new one renamed in and the old one deleted.
A crash between the two renames leaves the complete old memory at ``.NAME.old-*``;
Saving is atomic: everything is written and fsynced into a temporary directory next to the
target, then the old directory is renamed away, the new one renamed in and the old one deleted.
A crash between the two renames leaves the complete old memory at ``.NAME.old-*``;
:func:`load_memory_dir` and :func:`save_memory_dir` put it back.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from simview import __version__
from simview.errors import SimViewError
from simview.memory.encoding import EncoderSignature

log = logging.getLogger(__name__)

#: Memory format version written by this code; newer versions are refused on load.
FORMAT_VERSION = 1
#: Vector dtypes a memory may store.
DTYPES = ("float32", "float16")

_BOUND_COLS = ("min_x", "min_y", "min_z", "max_x", "max_y", "max_z")


@dataclass(frozen=True)
class Source:
    """One observation directory registered into a memory.

    Attributes:
        path: absolute path of the observation directory.
        scene: scene name from its ``instances.json`` (None when absent).
        scene_dir: absolute scene directory from ``instances.json`` (None when not known).
        free_space_dir: directory holding ``free_space.npy/json`` (None when not explored).
        n_obs: number of observations (vectors) taken from it.
        obs_id_offset: added to its obs_ids to make them unique in the memory.
    """

    path: str
    scene: str | None
    scene_dir: str | None
    free_space_dir: str | None
    n_obs: int
    obs_id_offset: int


@dataclass(frozen=True)
class MemoryHeader:
    """The contents of ``header.json``; see the module docstring."""

    encoder: str
    encoder_spec: str
    weights: str | None
    weights_sha256: str
    preprocess: dict[str, Any]
    dim: int
    dtype: str
    count: int
    n_instances: int
    sources: tuple[Source, ...]
    precision: str = "auto"
    simview_version: str = __version__
    created: str = ""
    format_version: int = FORMAT_VERSION

    @property
    def signature(self) -> EncoderSignature:
        """The encoder signature the vectors were made with."""
        return EncoderSignature(self.encoder, self.weights_sha256, self.preprocess, self.dim)

    def to_json(self) -> dict[str, Any]:
        """JSON-compatible dict (``format_version`` first)."""
        d = asdict(self)
        d["sources"] = [asdict(s) for s in self.sources]
        return {"format_version": d.pop("format_version"), **d}

    @classmethod
    def from_json(cls, d: dict[str, Any], where: Path) -> MemoryHeader:
        """Parse a header dict; refuses a newer format version with a clear error."""
        version = d.get("format_version")
        if not isinstance(version, int):
            raise SimViewError(f"{where}: header.json has no integer format_version; not a memory")
        if version > FORMAT_VERSION:
            raise SimViewError(
                f"{where}: memory format version {version} is newer than this simview "
                f"({__version__}) reads (up to {FORMAT_VERSION}); upgrade simview or re-register"
            )
        try:
            sources = tuple(Source(**s) for s in d["sources"])
            fields = {k: d[k] for k in cls.__dataclass_fields__ if k in d and k != "sources"}
            return cls(sources=sources, **fields)
        except (KeyError, TypeError) as e:
            raise SimViewError(f"{where}: header.json is incomplete or malformed ({e})") from None


@dataclass(frozen=True)
class InstanceRecord:
    """One instance of the memory.

    Attributes:
        instance_id: instance id.
        category: category name.
        region: region id (-1 when unknown).
        centroid: (x, y, z) in metres, None when unknown.
        bounds_min: (x, y, z) lower corner in metres, None when unknown.
        bounds_max: (x, y, z) upper corner in metres, None when unknown.
        n_obs: number of stored vectors.
    """

    instance_id: int
    category: str
    region: int
    centroid: tuple[float, float, float] | None
    bounds_min: tuple[float, float, float] | None
    bounds_max: tuple[float, float, float] | None
    n_obs: int


@dataclass(frozen=True)
class MemoryContents:
    """Everything a memory directory holds, as arrays (see :class:`~simview.memory.Memory`)."""

    header: MemoryHeader
    vectors: np.ndarray
    obs_id: np.ndarray
    instance_id: np.ndarray
    crop: np.ndarray
    source: np.ndarray
    source_obs_id: np.ndarray
    instances: dict[int, InstanceRecord]


def vec3(v: Any) -> tuple[float, float, float] | None:
    """Three finite floats as a tuple; None for None or anything else."""
    if v is None:
        return None
    a = [float(x) for x in v]
    if len(a) != 3 or not all(np.isfinite(a)):
        return None
    return (a[0], a[1], a[2])


def save_memory_dir(m: MemoryContents, out_dir: Path | str) -> Path:
    """Write the memory directory atomically; returns its absolute path.

    Everything goes into a temporary sibling directory (fsynced), which then replaces
    ``out_dir``: a crash at any point leaves either the old or the new memory.
    """
    out = Path(out_dir).expanduser().resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    _recover(out)
    if out.exists() and not (out / "header.json").is_file():
        if not out.is_dir() or any(out.iterdir()):
            raise SimViewError(f"{out} exists and is not a memory directory; choose another --out")
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    try:
        _write_files(m, tmp)
        _fsync_dir(tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _swap_in(tmp, out)
    return out


def _write_files(m: MemoryContents, d: Path) -> None:
    with open(d / "vectors.npy", "wb") as f:
        np.save(f, np.ascontiguousarray(m.vectors, dtype=m.header.dtype))
        f.flush()
        os.fsync(f.fileno())
    obs = pa.table(
        {
            "obs_id": pa.array(m.obs_id, pa.int64()),
            "instance_id": pa.array(m.instance_id, pa.int32()),
            "crop": pa.array(m.crop.tolist(), pa.string()),
            "source": pa.array(m.source, pa.int32()),
            "source_obs_id": pa.array(m.source_obs_id, pa.int64()),
        }
    )
    _write_parquet(obs, d / "observations.parquet")
    recs = [m.instances[i] for i in sorted(m.instances)]
    nan3 = (None, None, None)
    cent = [r.centroid or nan3 for r in recs]
    bounds = [
        (*r.bounds_min, *r.bounds_max)
        if r.bounds_min is not None and r.bounds_max is not None
        else nan3 + nan3
        for r in recs
    ]
    cols: dict[str, Any] = {
        "instance_id": pa.array([r.instance_id for r in recs], pa.int32()),
        "category": pa.array([r.category for r in recs], pa.string()),
        "region": pa.array([r.region for r in recs], pa.int32()),
    }
    for j, name in enumerate(("cx", "cy", "cz")):
        cols[name] = pa.array([c[j] for c in cent], pa.float64())
    for j, name in enumerate(_BOUND_COLS):
        cols[name] = pa.array([b[j] for b in bounds], pa.float64())
    cols["n_obs"] = pa.array([r.n_obs for r in recs], pa.int32())
    _write_parquet(pa.table(cols), d / "instances.parquet")
    # The header goes last: a directory with header.json is complete.
    with open(d / "header.json", "w") as fh:
        json.dump(m.header.to_json(), fh, indent=2)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())


def load_memory_dir(mem_dir: Path | str, *, mmap: bool = True) -> MemoryContents:
    """Read a memory directory.

    Args:
        mem_dir: the directory written by :func:`save_memory_dir`.
        mmap: memory-map ``vectors.npy`` read-only instead of reading it into RAM.

    Raises:
        SimViewError: when it is not a (complete) memory or has a newer format version.
    """
    d = Path(mem_dir).expanduser().resolve()
    _recover(d)
    hp = d / "header.json"
    if not hp.is_file():
        raise SimViewError(f"{d}: not a memory directory (no header.json); run `simview register`")
    try:
        raw = json.loads(hp.read_text())
    except ValueError as e:
        raise SimViewError(f"{hp}: not valid JSON ({e})") from None
    header = MemoryHeader.from_json(raw, d)
    try:
        vectors = np.load(d / "vectors.npy", mmap_mode="r" if mmap else None)
        obs = pq.read_table(d / "observations.parquet")
        ins = pq.read_table(d / "instances.parquet")
    except (OSError, ValueError) as e:
        raise SimViewError(f"{d}: memory files are missing or unreadable ({e})") from None
    if vectors.shape != (header.count, header.dim) or str(vectors.dtype) != header.dtype:
        raise SimViewError(
            f"{d}: vectors.npy is {vectors.shape} {vectors.dtype}, header says "
            f"({header.count}, {header.dim}) {header.dtype}; the memory is corrupt"
        )
    if obs.num_rows != header.count:
        raise SimViewError(
            f"{d}: observations.parquet has {obs.num_rows} rows, expected {header.count}"
        )
    instances: dict[int, InstanceRecord] = {}
    cols = {name: ins.column(name).to_pylist() for name in ins.column_names}
    for k in range(ins.num_rows):
        c = [cols[n][k] for n in ("cx", "cy", "cz")]
        b = [cols[n][k] for n in _BOUND_COLS]
        iid = int(cols["instance_id"][k])
        instances[iid] = InstanceRecord(
            instance_id=iid,
            category=str(cols["category"][k]),
            region=int(cols["region"][k]),
            centroid=None if None in c else vec3(c),
            bounds_min=None if None in b else vec3(b[:3]),
            bounds_max=None if None in b else vec3(b[3:]),
            n_obs=int(cols["n_obs"][k]),
        )
    return MemoryContents(
        header,
        vectors,
        np.asarray(obs.column("obs_id").to_numpy(), np.int64),
        np.asarray(obs.column("instance_id").to_numpy(), np.int32),
        np.asarray(obs.column("crop").to_pylist(), dtype=object),
        np.asarray(obs.column("source").to_numpy(), np.int32),
        np.asarray(obs.column("source_obs_id").to_numpy(), np.int64),
        instances,
    )


def _write_parquet(table: pa.Table, path: Path) -> None:
    with open(path, "wb") as f:
        pq.write_table(table, f)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _swap_in(tmp: Path, out: Path) -> None:
    """Replace ``out`` by the complete directory ``tmp``: rename old away, new in, delete old."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
        os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        if old is not None and not out.exists():
            os.rename(old, out)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(out.parent)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _recover(out: Path) -> None:
    """Undo an interrupted swap: put back ``.NAME.old-*`` when ``out`` is missing."""
    parent = out.parent
    if not parent.is_dir():
        return
    olds = sorted(
        (p for p in parent.glob(f".{out.name}.old-*") if (p / "header.json").is_file()),
        key=lambda p: p.stat().st_mtime,
    )
    if not out.exists() and olds:
        log.warning("%s: restoring the memory left at %s by an interrupted save", out, olds[-1])
        os.rename(olds[-1], out)
        olds = olds[:-1]
    if out.exists():
        for p in olds:
            shutil.rmtree(p, ignore_errors=True)
