"""The instance memory: per instance id, the set of its observation vectors (SimView §III-A-3).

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
:meth:`Memory.load` and :meth:`Memory.save` put it back.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from simview import __version__
from simview.errors import SimViewError
from simview.memory import encoding
from simview.memory.encoding import EncoderSignature

log = logging.getLogger(__name__)

#: Memory format version written by this code; newer versions are refused on load.
FORMAT_VERSION = 1
#: Vector dtypes a memory may store.
DTYPES = ("float32", "float16")

_OBS_COLUMNS = ("obs_id", "instance_id", "crop")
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


@dataclass
class ObservationSet:
    """Observations read from one observation directory (crops not yet embedded).

    Attributes:
        path: absolute observation directory.
        obs_id: (n,) int64 obs ids as in the directory.
        instance_id: (n,) int32.
        category: (n,) object str, the row's category.
        crop: (n,) object str absolute crop paths.
        instances: instance records of the map (from ``instances.json``).
        scene: scene name or None.
        scene_dir: absolute scene directory or None.
        free_space_dir: the directory when it holds ``free_space.npy``, else None.
    """

    path: Path
    obs_id: np.ndarray
    instance_id: np.ndarray
    category: np.ndarray
    crop: np.ndarray
    instances: dict[int, InstanceRecord] = field(default_factory=dict)
    scene: str | None = None
    scene_dir: str | None = None
    free_space_dir: str | None = None


def _vec3(v: Any) -> tuple[float, float, float] | None:
    if v is None:
        return None
    a = [float(x) for x in v]
    if len(a) != 3 or not all(np.isfinite(a)):
        return None
    return (a[0], a[1], a[2])


def read_observations(obs_dir: Path | str) -> ObservationSet:
    """Read an observation directory's table and ``instances.json`` (docs/contracts.md, observe).

    Raises:
        SimViewError: when the directory, its table or a crop is missing, or the table is empty.
    """
    import pyarrow.parquet as pq

    d = Path(obs_dir).expanduser().resolve()
    table_path = d / "observations.parquet"
    if not table_path.is_file():
        raise SimViewError(
            f"{d}: no observations.parquet; pass an observation directory written by "
            "`simview explore` or `simview observe-frames`"
        )
    try:
        table = pq.read_table(table_path)
    except Exception as e:  # pyarrow raises several types for a broken file
        raise SimViewError(f"{table_path}: cannot read the observation table ({e})") from None
    missing = [c for c in _OBS_COLUMNS if c not in table.column_names]
    if missing:
        raise SimViewError(f"{table_path}: missing column(s) {', '.join(missing)}")
    if table.num_rows == 0:
        raise SimViewError(f"{table_path}: the observation table is empty; nothing to register")
    obs_id = np.asarray(table.column("obs_id").to_numpy(), dtype=np.int64)
    if len(np.unique(obs_id)) != len(obs_id):
        raise SimViewError(f"{table_path}: obs_id values are not unique")
    inst = np.asarray(table.column("instance_id").to_numpy(), dtype=np.int32)
    if "category" in table.column_names:
        cat = np.asarray(table.column("category").to_pylist(), dtype=object)
    else:
        cat = np.full(len(obs_id), "unknown", dtype=object)
    crops = np.asarray([str((d / c).resolve()) for c in table.column("crop").to_pylist()], object)
    # Checking every crop first keeps a long embedding run from failing at its end.
    for c in crops:
        if not os.path.isfile(c):
            raise SimViewError(f"{table_path}: crop file {c} does not exist")

    records: dict[int, InstanceRecord] = {}
    scene = scene_dir = None
    ij = d / "instances.json"
    if ij.is_file():
        try:
            meta = json.loads(ij.read_text())
            scene = meta.get("scene")
            scene_dir = meta.get("scene_dir")
            for ent in meta.get("instances", []):
                iid = int(ent["id"])
                region = ent.get("region")
                records[iid] = InstanceRecord(
                    instance_id=iid,
                    category=str(ent.get("category", "unknown")),
                    region=-1 if region is None else int(region),
                    centroid=_vec3(ent.get("centroid")),
                    bounds_min=_vec3(ent.get("bounds_min")),
                    bounds_max=_vec3(ent.get("bounds_max")),
                    n_obs=0,
                )
        except (ValueError, KeyError, TypeError) as e:
            raise SimViewError(f"{ij}: malformed instances.json ({e})") from None
    else:
        log.warning("%s: no instances.json; instance positions are unknown", d)
    if scene_dir is not None:
        scene_dir = str(Path(scene_dir).expanduser().resolve())
    fs_dir = str(d) if (d / "free_space.npy").is_file() else None
    return ObservationSet(d, obs_id, inst, cat, crops, records, scene, scene_dir, fs_dir)


class Memory:
    """Per-instance feature sets with a header that names the encoder.

    Rows are sorted by instance id so each instance's vectors form one contiguous segment
    (``segment_starts``); retrieval (:mod:`simview.memory.retrieve`) relies on it.

    Attributes:
        header: the :class:`MemoryHeader`.
        vectors: (N, d) float32 or float16 L2-normalised rows (maybe memory-mapped).
        obs_id: (N,) int64, unique.
        instance_id: (N,) int32, non-decreasing.
        crop: (N,) object str absolute crop paths.
        source: (N,) int32 index into ``header.sources``.
        source_obs_id: (N,) int64 obs_id in the source directory.
        instances: instance id → :class:`InstanceRecord` (every instance of the map).
        segment_starts: (K,) int64 first row of each instance with vectors.
        segment_ids: (K,) int32 instance id of each segment.
    """

    def __init__(
        self,
        header: MemoryHeader,
        vectors: np.ndarray,
        obs_id: np.ndarray,
        instance_id: np.ndarray,
        crop: np.ndarray,
        source: np.ndarray,
        source_obs_id: np.ndarray,
        instances: dict[int, InstanceRecord],
    ) -> None:
        n = len(vectors)
        if vectors.ndim != 2 or vectors.shape[1] != header.dim:
            raise SimViewError(f"vectors must be (N, {header.dim}), got {vectors.shape}")
        if not all(len(a) == n for a in (obs_id, instance_id, crop, source, source_obs_id)):
            raise SimViewError("memory arrays disagree in length")
        if n and np.any(np.diff(instance_id) < 0):
            raise SimViewError("memory rows must be sorted by instance id")
        self.header = header
        self.vectors = vectors
        self.obs_id = obs_id
        self.instance_id = instance_id
        self.crop = crop
        self.source = source
        self.source_obs_id = source_obs_id
        self.instances = instances
        change = np.r_[True, instance_id[1:] != instance_id[:-1]] if n else np.zeros(0, bool)
        self.segment_starts = np.flatnonzero(change).astype(np.int64)
        self.segment_ids = instance_id[self.segment_starts].astype(np.int32)
        self._positions: np.ndarray | None = None
        self._categories: np.ndarray | None = None

    def __len__(self) -> int:
        """Number of stored vectors."""
        return len(self.vectors)

    def __repr__(self) -> str:
        h = self.header
        return (
            f"Memory({len(self)} vectors × {h.dim} {h.dtype}, {len(self.segment_ids)} instances, "
            f"encoder={h.encoder!r})"
        )

    @property
    def signature(self) -> EncoderSignature:
        """The encoder signature the vectors were made with."""
        return self.header.signature

    @property
    def segment_categories(self) -> np.ndarray:
        """(K,) object str category per segment."""
        if self._categories is None:
            self._categories = np.asarray(
                [self.instances[int(i)].category for i in self.segment_ids], dtype=object
            )
        return self._categories

    @property
    def segment_positions(self) -> np.ndarray:
        """(K, 3) float64 centroid per segment (NaN when unknown)."""
        if self._positions is None:
            p = np.full((len(self.segment_ids), 3), np.nan)
            for k, i in enumerate(self.segment_ids):
                c = self.instances[int(i)].centroid
                if c is not None:
                    p[k] = c
            self._positions = p
        return self._positions

    def check_encoder(self, encoder: Any) -> None:
        """Refuse an encoder (or :class:`EncoderSignature`) other than the memory's.

        Raises:
            SimViewError: naming the first difference.
        """
        sig = encoder if isinstance(encoder, EncoderSignature) else encoding.signature_of(encoder)
        why = self.signature.mismatch(sig)
        if why is not None:
            raise SimViewError(
                f"query encoder does not match the memory ({why}); the memory was built with "
                f"{self.header.encoder_spec!r}: query with that encoder or re-register"
            )

    # ------------------------------------------------------------------ building
    @classmethod
    def build(
        cls,
        obs_dirs: Sequence[Path | str] | Path | str,
        encoder: Any,
        *,
        encoder_spec: str | None = None,
        weights: Path | str | None = None,
        batch_size: int = 64,
        precision: str = "auto",
        dtype: str = "float32",
        progress: bool = False,
    ) -> Memory:
        """Embed every crop of one or more observation directories.

        Args:
            obs_dirs: observation directories (docs/contracts.md), all of the same scene.
            encoder: an ``Encoder`` (``simview.models.build_encoder``).
            encoder_spec: the spec the encoder was built from (default ``encoder.name``); stored
                so ``simview query`` can rebuild it.
            weights: the weights file it was loaded from, if given explicitly (stored, absolute).
            batch_size: images per forward pass.
            precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
            dtype: stored vector dtype, ``"float32"`` or ``"float16"``.
            progress: show a progress bar while embedding.

        Raises:
            SimViewError: on a bad observation directory, an empty table or mixed scenes.
        """
        if dtype not in DTYPES:
            raise SimViewError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
        sig = encoding.signature_of(encoder)
        sets = _read_all(obs_dirs)
        header = MemoryHeader(
            encoder=sig.name,
            encoder_spec=encoder_spec or sig.name,
            weights=str(Path(weights).expanduser().resolve()) if weights else None,
            weights_sha256=sig.weights_sha256,
            preprocess=sig.preprocess,
            dim=sig.dim,
            dtype=dtype,
            count=0,
            n_instances=0,
            sources=(),
            precision=precision,
        )
        empty = cls(
            header,
            np.zeros((0, sig.dim), dtype),
            np.zeros(0, np.int64),
            np.zeros(0, np.int32),
            np.zeros(0, object),
            np.zeros(0, np.int32),
            np.zeros(0, np.int64),
            {},
        )
        return empty._extend(sets, encoder, batch_size, precision, progress)

    def append(
        self,
        obs_dirs: Sequence[Path | str] | Path | str,
        encoder: Any,
        *,
        batch_size: int = 64,
        precision: str = "auto",
        progress: bool = False,
    ) -> Memory:
        """A new memory with the observations of more directories added.

        Raises:
            SimViewError: when ``encoder`` differs from the memory's, a directory is already in
                the memory, or the scenes differ.
        """
        self.check_encoder(encoder)
        sets = _read_all(obs_dirs)
        known = {s.path for s in self.header.sources}
        for s in sets:
            if str(s.path) in known:
                raise SimViewError(f"{s.path} is already registered in this memory")
        return self._extend(sets, encoder, batch_size, precision, progress)

    def _extend(
        self,
        sets: list[ObservationSet],
        encoder: Any,
        batch_size: int,
        precision: str,
        progress: bool,
    ) -> Memory:
        scenes = {s.scene for s in self.header.sources} | {s.scene for s in sets}
        if len(scenes) > 1:
            raise SimViewError(
                f"observation directories come from different scenes ({sorted(map(str, scenes))});"
                " register each scene into its own memory"
            )
        instances = dict(self.instances)
        for s in sets:
            _merge_instances(instances, s)
        crops = np.concatenate([s.crop for s in sets])
        vec = encoding.embed(
            encoder, list(crops), batch_size=batch_size, precision=precision, progress=progress
        )
        if vec.shape != (len(crops), self.header.dim):
            raise SimViewError(
                f"encoder returned features of shape {vec.shape}, expected "
                f"({len(crops)}, {self.header.dim})"
            )
        encoding.check_unit_rows(vec, "embedded features")
        sources = list(self.header.sources)
        next_id = int(self.obs_id.max()) + 1 if len(self) else 0
        ids, src_idx = [], []
        for s in sets:
            offset = next_id - int(s.obs_id.min()) if sources else 0
            sources.append(
                Source(str(s.path), s.scene, s.scene_dir, s.free_space_dir, len(s.obs_id), offset)
            )
            ids.append(s.obs_id + offset)
            src_idx.append(np.full(len(s.obs_id), len(sources) - 1, np.int32))
            next_id = int(ids[-1].max()) + 1
        obs_id = np.concatenate([self.obs_id, *ids])
        inst = np.concatenate([self.instance_id, *[s.instance_id for s in sets]])
        order = np.lexsort((obs_id, inst))
        dtype = self.header.dtype
        vectors = np.concatenate([np.asarray(self.vectors), vec.astype(dtype)])[order]
        counts = dict(zip(*np.unique(inst, return_counts=True), strict=True))
        instances = {i: replace(r, n_obs=int(counts.get(i, 0))) for i, r in instances.items()}
        header = replace(
            self.header,
            sources=tuple(sources),
            count=len(vectors),
            n_instances=len(counts),
            precision=precision,
            created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            simview_version=__version__,
        )
        return Memory(
            header,
            np.ascontiguousarray(vectors),
            obs_id[order],
            inst[order].astype(np.int32),
            np.concatenate([self.crop, crops])[order],
            np.concatenate([self.source, *src_idx])[order],
            np.concatenate([self.source_obs_id, *[s.obs_id for s in sets]])[order],
            instances,
        )

    # ------------------------------------------------------------------ persistence
    def save(self, out_dir: Path | str) -> Path:
        """Write the memory directory atomically; returns its absolute path.

        Everything goes into a temporary sibling directory (fsynced), which then replaces
        ``out_dir``: a crash at any point leaves either the old or the new memory.
        """
        out = Path(out_dir).expanduser().resolve()
        out.parent.mkdir(parents=True, exist_ok=True)
        _recover(out)
        if out.exists() and not (out / "header.json").is_file():
            if not out.is_dir() or any(out.iterdir()):
                raise SimViewError(
                    f"{out} exists and is not a memory directory; choose another --out"
                )
        tmp = out.parent / f".{out.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        tmp.mkdir()
        try:
            self._write_files(tmp)
            _fsync_dir(tmp)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _swap_in(tmp, out)
        log.info("wrote %r to %s", self, out)
        return out

    def _write_files(self, d: Path) -> None:
        import pyarrow as pa

        with open(d / "vectors.npy", "wb") as f:
            np.save(f, np.ascontiguousarray(self.vectors, dtype=self.header.dtype))
            f.flush()
            os.fsync(f.fileno())
        obs = pa.table(
            {
                "obs_id": pa.array(self.obs_id, pa.int64()),
                "instance_id": pa.array(self.instance_id, pa.int32()),
                "crop": pa.array(self.crop.tolist(), pa.string()),
                "source": pa.array(self.source, pa.int32()),
                "source_obs_id": pa.array(self.source_obs_id, pa.int64()),
            }
        )
        _write_parquet(obs, d / "observations.parquet")
        recs = [self.instances[i] for i in sorted(self.instances)]
        nan3 = (None, None, None)
        cent = [r.centroid or nan3 for r in recs]
        known = [r.bounds_min is not None and r.bounds_max is not None for r in recs]
        bounds = [
            (*r.bounds_min, *r.bounds_max) if ok else nan3 + nan3  # type: ignore[misc]
            for r, ok in zip(recs, known, strict=True)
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
            json.dump(self.header.to_json(), fh, indent=2)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())

    @classmethod
    def load(cls, mem_dir: Path | str, *, mmap: bool = True) -> Memory:
        """Read a memory directory.

        Args:
            mem_dir: the directory written by :meth:`save`.
            mmap: memory-map ``vectors.npy`` read-only instead of reading it into RAM.

        Raises:
            SimViewError: when it is not a (complete) memory or has a newer format version.
        """
        import pyarrow.parquet as pq

        d = Path(mem_dir).expanduser().resolve()
        _recover(d)
        hp = d / "header.json"
        if not hp.is_file():
            raise SimViewError(
                f"{d}: not a memory directory (no header.json); run `simview register`"
            )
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
                centroid=None if None in c else _vec3(c),
                bounds_min=None if None in b else _vec3(b[:3]),
                bounds_max=None if None in b else _vec3(b[3:]),
                n_obs=int(cols["n_obs"][k]),
            )
        return cls(
            header,
            vectors,
            np.asarray(obs.column("obs_id").to_numpy(), np.int64),
            np.asarray(obs.column("instance_id").to_numpy(), np.int32),
            np.asarray(obs.column("crop").to_pylist(), dtype=object),
            np.asarray(obs.column("source").to_numpy(), np.int32),
            np.asarray(obs.column("source_obs_id").to_numpy(), np.int64),
            instances,
        )


def _read_all(obs_dirs: Sequence[Path | str] | Path | str) -> list[ObservationSet]:
    dirs = [obs_dirs] if isinstance(obs_dirs, str | Path) else list(obs_dirs)
    if not dirs:
        raise SimViewError("no observation directory given")
    sets = [read_observations(p) for p in dirs]
    paths = [s.path for s in sets]
    if len(set(paths)) != len(paths):
        raise SimViewError("the same observation directory is given twice")
    return sets


def _merge_instances(instances: dict[int, InstanceRecord], s: ObservationSet) -> None:
    """Add the instances of ``s`` (from instances.json, else from its rows) to ``instances``."""
    for iid, rec in s.instances.items():
        old = instances.get(iid)
        if old is None or old.centroid is None:
            instances[iid] = rec
        elif old.category != rec.category:
            raise SimViewError(
                f"{s.path}: instance {iid} is a {rec.category!r} there but a {old.category!r} "
                "in the memory; these observations are of a different map"
            )
    ids, first = np.unique(s.instance_id, return_index=True)
    for iid, k in zip(ids.tolist(), first.tolist(), strict=True):
        if iid not in instances:
            log.warning("%s: instance %d is not in instances.json; position unknown", s.path, iid)
            instances[iid] = InstanceRecord(iid, str(s.category[k]), -1, None, None, None, 0)


def _write_parquet(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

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
