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
  ``obs_id_offset``), ``dtype``, ``count``, ``n_instances``, ``precision``, ``created``,
  ``context_factor`` (a number when the memory holds context features, else null or absent);
- ``context.npy`` (only when ``context_factor`` is set): (N, d) like ``vectors.npy``, row i the
  feature of row i's context crop (:mod:`simview.observe.context`, :mod:`simview.memory.context`).
  A memory written before context features existed has neither and loads as before.
- ``calibration.json`` (optional; memories written before it, or by ``Memory.save`` without a
  calibration, lack it and answer "uncalibrated"): the "is it in this home" calibration of
  :mod:`simview.memory.calibrate` (:class:`Calibration`: ``method``, ``slope``, ``intercept``,
  ``threshold``, ``operating_point``, ``positives``, ``negatives``, ``auroc``, ``count`` (the
  vectors it was computed on; a calibration of another count is ignored with a warning),
  ``settings``, ``created``).

obs_ids stay unique when several observation directories are registered (at once or with
``append``): the obs_ids of source ``s`` are shifted by ``sources[s].obs_id_offset``
(0 for the first source, so a one-directory memory keeps the directory's obs_ids); the original
id is kept in ``source_obs_id``. All sources must describe the same scene.

A memory prepared for selective verification (:mod:`simview.memory.verification`) also holds

- ``verify_features.npz`` (no pickle): the local features of its verification views,
  ``obs_id`` (V,) int64, ``offsets`` (V + 1,) int64 into ``keypoints`` (K, 2) float32 and
  ``descriptors`` (K, D) float32, ``sizes`` (V, 2) int64 (width, height of the resized image);
- ``verify_calibration.json``: the fitted calibration
  (:class:`~simview.verify.calibrate.VerifyCalibration`), written last (its presence marks the
  pair complete).

Both are optional: memories without them load as before (and are verified only after
``simview register --verify-calibrate``). Re-saving a memory drops them (its rows changed).

Saving is atomic: everything is written and fsynced into a temporary directory next to the
target, then the old directory is renamed away, the new one renamed in and the old one deleted.
A crash between the two renames leaves the complete old memory at ``.NAME.old-*``;
:func:`load_memory_dir` and :func:`save_memory_dir` put it back (:class:`simview.io.StagedDir`).

Loading trusts nothing: ``vectors.npy`` is read without pickle and checked against the header
(dtype, shape, finite values), the tables' columns, types, nulls and row counts are checked, and
every problem is one :class:`~simview.errors.SimViewError` line naming the file.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from simview import __version__, validate
from simview.errors import SimViewError
from simview.io import StagedDir, recover_swap, write_json
from simview.memory.encoding import EncoderSignature
from simview.memory.verify_files import (  # noqa: F401  (re-exported: part of the format)
    VERIFY_CALIBRATION,
    VERIFY_FEATURES,
    read_verification,
    write_verification,
)

log = logging.getLogger(__name__)

#: The optional calibration file of a memory directory.
CALIBRATION_FILE = "calibration.json"

#: Memory format version written by this code; newer versions are refused on load.
FORMAT_VERSION = 1
#: Vector dtypes a memory may store.
DTYPES = ("float32", "float16")

#: The context features' file (present when the header's ``context_factor`` is set).
CONTEXT_FILE = "context.npy"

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
        fingerprint: sha256 of its observation table and crop names and sizes (None in
            memories written before it was recorded); a copy of a registered directory has the
            same one and is refused by ``--append``.
    """

    path: str
    scene: str | None
    scene_dir: str | None
    free_space_dir: str | None
    n_obs: int
    obs_id_offset: int
    fingerprint: str | None = None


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
    context_factor: float | None = None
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
        if not isinstance(d, dict):
            raise SimViewError(f"{where}: header.json is not a JSON object; not a memory")
        version = d.get("format_version")
        if not isinstance(version, int):
            raise SimViewError(f"{where}: header.json has no integer format_version; not a memory")
        if version > FORMAT_VERSION:
            raise SimViewError(
                f"{where}: memory format version {version} is newer than this simview "
                f"({__version__}) reads (up to {FORMAT_VERSION}); upgrade simview or re-register"
            )
        hp = where / "header.json"
        try:
            sources = tuple(Source(**s) for s in d["sources"])
            fields = {k: d[k] for k in cls.__dataclass_fields__ if k in d and k != "sources"}
            header = cls(sources=sources, **fields)
        except (KeyError, TypeError) as e:
            raise SimViewError(f"{where}: header.json is incomplete or malformed ({e})") from None
        validate.integer(header.dim, f"{hp}: dim", min_value=1)
        validate.integer(header.count, f"{hp}: count", min_value=0)
        validate.integer(header.n_instances, f"{hp}: n_instances", min_value=0)
        if header.dtype not in DTYPES:
            raise SimViewError(
                f"{hp}: dtype must be one of {', '.join(DTYPES)}, got {header.dtype!r}"
            )
        for k, src in enumerate(header.sources):
            if not isinstance(src.path, str):
                raise SimViewError(f"{hp}: sources[{k}].path must be a string, got {src.path!r}")
            validate.integer(src.n_obs, f"{hp}: sources[{k}].n_obs", min_value=0)
            validate.integer(src.obs_id_offset, f"{hp}: sources[{k}].obs_id_offset")
        if not isinstance(header.preprocess, dict):
            raise SimViewError(f"{hp}: preprocess must be an object")
        return header


@dataclass(frozen=True)
class Calibration:
    """The memory's "is it in this home" calibration (:mod:`simview.memory.calibrate`).

    confidence(s) = 1 / (1 + exp(-(slope · s + intercept))) for an answer's top score s;
    the answer is ``found`` when confidence ≥ ``operating_point``, i.e. s ≥ ``threshold``.

    Attributes:
        method: how it was computed (``"held-out-blocks/1"``).
        slope: logistic slope on the score.
        intercept: logistic intercept.
        threshold: the top score at the operating point.
        operating_point: the confidence at and above which an answer is ``found``.
        positives: held-out views scored against the memory without their block.
        negatives: the same views scored with their instance removed.
        auroc: AUROC of the top score, positives against negatives.
        count: vectors of the memory it was computed on.
        settings: the calibration settings (folds, views per instance, seed, ridge).
        created: ISO time.
    """

    method: str
    slope: float
    intercept: float
    threshold: float
    operating_point: float
    positives: int
    negatives: int
    auroc: float
    count: int
    settings: dict[str, Any]
    created: str = ""

    def confidence(self, score: float) -> float:
        """The calibrated confidence that an answer of top score ``score`` is in this home."""
        z = self.slope * float(score) + self.intercept
        return float(1.0 / (1.0 + np.exp(-np.clip(z, -60.0, 60.0))))

    def to_json(self) -> dict[str, Any]:
        """JSON-compatible dict."""
        return asdict(self)


def save_calibration(mem_dir: Path | str, cal: Calibration) -> Path:
    """Write ``calibration.json`` into an existing memory directory (atomically)."""
    d = Path(mem_dir).expanduser().resolve()
    if not (d / "header.json").is_file():
        raise SimViewError(f"{d}: not a memory directory (no header.json)")
    return write_json(d / CALIBRATION_FILE, cal.to_json())


def load_calibration(mem_dir: Path | str, count: int | None = None) -> Calibration | None:
    """The memory's calibration, None when it has none (or one made for other vectors).

    Args:
        mem_dir: the memory directory.
        count: the memory's vector count; a calibration of another count is stale (the memory
            was appended to since) and ignored with a warning.

    Raises:
        SimViewError: a ``calibration.json`` that is not valid JSON or lacks fields.
    """
    p = Path(mem_dir).expanduser().resolve() / CALIBRATION_FILE
    if not p.is_file():
        return None
    try:
        d = json.loads(p.read_text())
        fields = {k: d[k] for k in Calibration.__dataclass_fields__ if k in d}
        cal = Calibration(**fields)
        for name in ("slope", "intercept", "threshold", "operating_point", "auroc"):
            validate.finite(float(getattr(cal, name)), f"{p}: {name}")
    except (ValueError, OSError, TypeError) as e:
        raise SimViewError(f"{p}: not a valid calibration ({e}); run `simview calibrate`") from None
    if count is not None and cal.count != count:
        log.warning("%s: made for %d vectors, the memory has %d; run `simview calibrate`",
                    p, cal.count, count)  # fmt: skip
        return None
    return cal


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
    calibration: Calibration | None = None
    context: np.ndarray | None = None


def vec3(v: Any) -> tuple[float, float, float] | None:
    """Three finite floats as a tuple; None for None or anything else."""
    if not isinstance(v, list | tuple | np.ndarray) or len(v) != 3:
        return None
    try:
        a = [float(x) for x in v]
    except (TypeError, ValueError):
        return None
    if not all(np.isfinite(a)):
        return None
    return (a[0], a[1], a[2])


def save_memory_dir(m: MemoryContents, out_dir: Path | str) -> Path:
    """Write the memory directory atomically; returns its absolute path.

    Everything goes into a temporary sibling directory (fsynced), which then replaces
    ``out_dir`` (:class:`~simview.io.StagedDir`): a crash at any point leaves either the old or
    the new memory. The output is locked while written; temporaries of dead runs are removed.

    Raises:
        SimViewError: ``out_dir`` exists and is not a memory, is locked or cannot be written.
    """
    out = Path(out_dir).expanduser().resolve()
    with StagedDir(out, overwrite=True, marker="header.json", what="memory directory") as tmp:
        _write_files(m, tmp)
    return out


def _write_files(m: MemoryContents, d: Path) -> None:
    with open(d / "vectors.npy", "wb") as f:
        np.save(f, np.ascontiguousarray(m.vectors, dtype=m.header.dtype))
        f.flush()
        os.fsync(f.fileno())
    if (m.context is None) != (m.header.context_factor is None):
        raise ValueError("context features and the header's context_factor go together")
    if m.context is not None:
        if m.context.shape != m.vectors.shape:
            raise ValueError(f"context {m.context.shape} differs from vectors {m.vectors.shape}")
        with open(d / CONTEXT_FILE, "wb") as f:
            np.save(f, np.ascontiguousarray(m.context, dtype=m.header.dtype))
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
    if m.calibration is not None and m.calibration.count == len(m.vectors):
        with open(d / CALIBRATION_FILE, "w") as fc:
            json.dump(m.calibration.to_json(), fc, indent=2)
            fc.flush()
            os.fsync(fc.fileno())
    # The header goes last: a directory with header.json is complete.
    with open(d / "header.json", "w") as fh:
        json.dump(m.header.to_json(), fh, indent=2)
        fh.write("\n")
        fh.flush()
        os.fsync(fh.fileno())


def load_memory_dir(mem_dir: Path | str, *, mmap: bool = True) -> MemoryContents:
    """Read a memory directory, trusting none of its files.

    Args:
        mem_dir: the directory written by :func:`save_memory_dir`.
        mmap: memory-map ``vectors.npy`` read-only instead of reading it into RAM.

    Raises:
        SimViewError: one line naming the file: not a (complete) memory, a newer format version,
            a malformed ``header.json``, an empty, truncated, pickled or non-finite
            ``vectors.npy`` or one whose dtype / shape differs from the header, tables with
            missing columns, nulls, wrong types or row counts, or a crop outside its source.
    """
    d = Path(mem_dir).expanduser().resolve()
    recover_swap(d, "header.json")
    hp = d / "header.json"
    if not hp.is_file():
        raise SimViewError(f"{d}: not a memory directory (no header.json); run `simview register`")
    try:
        raw = json.loads(hp.read_text())
    except (ValueError, OSError) as e:
        raise SimViewError(f"{hp}: not valid JSON ({e})") from None
    header = MemoryHeader.from_json(raw, d)
    vectors = _load_vectors(d / "vectors.npy", header, mmap)
    context = None
    if header.context_factor is not None:
        validate.in_range(header.context_factor, f"{hp}: context_factor", 1, 8)
        context = _load_vectors(d / CONTEXT_FILE, header, mmap)
    obs = _read_columns(d / "observations.parquet", _OBS_COLUMNS, header.count)
    ins = _read_columns(d / "instances.parquet", _INSTANCE_COLUMNS, None)
    op = d / "observations.parquet"
    source = np.asarray(obs["source"].to_numpy(), np.int32)
    if len(source) and (source.min() < 0 or source.max() >= len(header.sources)):
        raise SimViewError(f"{op}: source index outside the header's {len(header.sources)} sources")
    crop = np.asarray(obs["crop"].to_pylist(), dtype=object)
    roots = [os.path.normpath(s.path) + os.sep for s in header.sources]
    for r, (c, si) in enumerate(zip(crop.tolist(), source.tolist(), strict=True)):
        if c == "":
            continue  # a memory made without crop files (it cannot be verified)
        if "\x00" in c or not os.path.isabs(c) or not os.path.normpath(c).startswith(roots[si]):
            raise SimViewError(
                f"{op}: row {r} crop {c!r} is not inside its source {header.sources[si].path}"
            )
    instance_id = np.asarray(obs["instance_id"].to_numpy(), np.int32)
    if len(instance_id) and (instance_id.min() <= 0 or np.any(np.diff(instance_id) < 0)):
        raise SimViewError(f"{op}: instance_id must be > 0 and sorted; the memory is corrupt")
    obs_id = np.asarray(obs["obs_id"].to_numpy(), np.int64)
    if len(np.unique(obs_id)) != len(obs_id):
        raise SimViewError(f"{op}: obs_id values are not unique; the memory is corrupt")
    instances: dict[int, InstanceRecord] = {}
    cols = {name: ins[name].to_pylist() for name in _INSTANCE_COLUMNS}
    ip = d / "instances.parquet"
    for k in range(len(cols["instance_id"])):
        c = [cols[n][k] for n in ("cx", "cy", "cz")]
        b = [cols[n][k] for n in _BOUND_COLS]
        iid, cat, region, n_obs = (
            cols[n][k] for n in ("instance_id", "category", "region", "n_obs")
        )
        if iid is None or cat is None or region is None or n_obs is None:
            raise SimViewError(f"{ip}: row {k} has a null instance_id, category, region or n_obs")
        instances[int(iid)] = InstanceRecord(
            instance_id=int(iid),
            category=str(cat),
            region=int(region),
            centroid=None if None in c else vec3(c),
            bounds_min=None if None in b else vec3(b[:3]),
            bounds_max=None if None in b else vec3(b[3:]),
            n_obs=int(n_obs),
        )
    unknown = set(np.unique(instance_id).tolist()) - set(instances)
    if unknown:
        raise SimViewError(f"{ip}: no row for instance {min(unknown)} of observations.parquet")
    return MemoryContents(
        header,
        vectors,
        obs_id,
        instance_id,
        crop,
        source,
        np.asarray(obs["source_obs_id"].to_numpy(), np.int64),
        instances,
        calibration=load_calibration(d, header.count),
        context=context,
    )


#: Columns of the memory's tables and their types.
_OBS_COLUMNS = {
    "obs_id": pa.int64(),
    "instance_id": pa.int32(),
    "crop": pa.string(),
    "source": pa.int32(),
    "source_obs_id": pa.int64(),
}
_INSTANCE_COLUMNS = {
    "instance_id": pa.int32(),
    "category": pa.string(),
    "region": pa.int32(),
    **{n: pa.float64() for n in ("cx", "cy", "cz", *_BOUND_COLS)},
    "n_obs": pa.int32(),
}


def _load_vectors(path: Path, header: MemoryHeader, mmap: bool) -> np.ndarray:
    """``vectors.npy``, no pickle, checked against the header (dtype, shape, finite)."""
    try:
        vectors = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except FileNotFoundError:
        raise SimViewError(f"{path}: missing; the memory is incomplete") from None
    except (OSError, ValueError, EOFError) as e:
        raise SimViewError(
            f"{path}: not a readable .npy array ({e}); the memory is corrupt"
        ) from None
    if not isinstance(vectors, np.ndarray):
        raise SimViewError(f"{path}: not a single .npy array; the memory is corrupt")
    if vectors.shape != (header.count, header.dim) or str(vectors.dtype) != header.dtype:
        raise SimViewError(
            f"{path}: {vectors.shape} {vectors.dtype}, header says "
            f"({header.count}, {header.dim}) {header.dtype}; the memory is corrupt"
        )
    for start in range(0, len(vectors), 65536):  # in blocks: a memory-mapped file stays mapped
        if not np.all(np.isfinite(vectors[start : start + 65536])):
            raise SimViewError(f"{path}: holds NaN or infinite values; the memory is corrupt")
    return vectors


def _read_columns(path: Path, types: dict[str, pa.DataType], rows: int | None) -> pa.Table:
    """A memory table with these columns (types as given, no nulls where not allowed)."""
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise SimViewError(f"{path}: missing; the memory is incomplete") from None
    except (pa.ArrowException, OSError, UnicodeDecodeError) as e:
        raise SimViewError(f"{path}: not a readable parquet table ({e})") from None
    try:
        names = table.column_names
    except UnicodeDecodeError:  # a damaged schema: a column name that is not UTF-8
        raise SimViewError(f"{path}: column names are not text; the memory is corrupt") from None
    missing = [c for c in types if c not in names]
    if missing:
        raise SimViewError(f"{path}: lacks columns {missing}; the memory is corrupt")
    for name, typ in types.items():
        col = table.column(name)
        if col.type != typ:
            raise SimViewError(f"{path}: column {name} is {col.type}, expected {typ}")
        if typ != pa.float64() and col.null_count:
            raise SimViewError(f"{path}: column {name} has {col.null_count} null value(s)")
    if rows is not None and table.num_rows != rows:
        raise SimViewError(f"{path}: {table.num_rows} rows, the header says {rows}")
    return table


def _write_parquet(table: pa.Table, path: Path) -> None:
    with open(path, "wb") as f:
        pq.write_table(table, f)
        f.flush()
        os.fsync(f.fileno())
