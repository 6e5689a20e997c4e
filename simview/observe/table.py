"""Observation and query tables: schema, and the one reader and writer for every stage.

An observation directory holds ``crops/*.png``, ``instances.json``, ``summary.json`` and, written
last, ``observations.parquet`` (one row per crop). A query directory is the same with
``queries.parquet`` and ``images/*.png``. Because the table is written last and atomically, a
directory without a table is an interrupted run, and a table never names a missing crop.

Importers of real data use :class:`ObservationWriter` the same way :func:`simview.observe.explore`
does: write crops, :meth:`~ObservationWriter.add` rows, then :meth:`~ObservationWriter.finish`.
Every stage reads the tables here: :func:`read_observations` gives an :class:`ObservationTable`,
:func:`read_queries` a :class:`QueryTable` (both check the path and the columns, optionally the
crop files), and :func:`read_table` the bare pyarrow table of whichever a directory holds.
(A memory directory's own ``observations.parquet`` is the memory's format:
:mod:`simview.memory.format`.)
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from simview.errors import SimViewError
from simview.io import StagedDir, atomic_path, resolve_paths, write_json, write_png
from simview.scene.types import Scene

__all__ = [
    "CONTEXT_COLUMNS",
    "OBS_SCHEMA",
    "OBS_TABLE",
    "QUERY_SCHEMA",
    "QUERY_TABLE",
    "RUN_ENTRIES",
    "RUN_FILES",
    "ObservationRecord",
    "ObservationTable",
    "ObservationWriter",
    "PATH_COLUMNS",
    "QueryTable",
    "check_inside",
    "instances_json",
    "read_observations",
    "read_queries",
    "read_table",
    "records_to_table",
    "write_json",
    "write_png",
    "write_table",
]

OBS_TABLE = "observations.parquet"
QUERY_TABLE = "queries.parquet"

#: Columns of ``observations.parquet``, in order.
OBS_SCHEMA = pa.schema(
    [
        ("obs_id", pa.int64()),
        ("instance_id", pa.int32()),
        ("category", pa.string()),
        ("frame_id", pa.int32()),
        ("point_id", pa.int32()),
        ("pos_x", pa.float32()),
        ("pos_y", pa.float32()),
        ("pos_z", pa.float32()),
        ("qx", pa.float32()),
        ("qy", pa.float32()),
        ("qz", pa.float32()),
        ("qw", pa.float32()),
        ("hfov", pa.float32()),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("x0", pa.int32()),
        ("y0", pa.int32()),
        ("x1", pa.int32()),
        ("y1", pa.int32()),
        ("mask_area", pa.int32()),
        ("truncated", pa.bool_()),
        ("crop", pa.string()),
    ]
)
#: Optional columns of ``observations.parquet`` (after :data:`OBS_SCHEMA`'s, all or none):
#: ``context`` the context crop's path (``context/*.png``), ``context_factor`` its growth of
#: the square crop's side (:mod:`simview.observe.context`). Tables without them still load.
CONTEXT_COLUMNS = pa.schema([("context", pa.string()), ("context_factor", pa.float32())])
#: Columns of ``queries.parquet``: the observation columns plus these three.
QUERY_SCHEMA = pa.schema(
    [
        ("query_id", pa.int64()),
        *OBS_SCHEMA,
        ("visibility", pa.float32()),
        ("image", pa.string()),
    ]
)

#: Files an exploration or query run writes (glob patterns; removed by ``overwrite``, in order).
RUN_FILES = (
    OBS_TABLE,
    QUERY_TABLE,
    "summary.json",
    "instances.json",
    "free_space.npy",
    "free_space.json",
    "free_space.png",
    "free_space_*.npy",  # the upper floors of a several-floor home
    "free_space_*.json",
    "free_space_*.png",
    "crops/*.png",
    "images/*.png",
    "context/*.png",
)


@dataclass(frozen=True)
class ObservationRecord:
    """One crop (a row of the table without its ids).

    Attributes:
        instance_id: instance id (> 0).
        category: category name.
        frame_id: frame the crop came from.
        point_id: exploration point (-1 if none).
        position: camera centre (x, y, z) in metres, y up.
        rotation: camera-to-world quaternion (x, y, z, w); the camera looks along -z.
        hfov: horizontal field of view in degrees.
        width: frame width in pixels.
        height: frame height in pixels.
        bbox: tight mask box (x0, y0, x1, y1), x1/y1 exclusive.
        mask_area: mask pixels.
        truncated: the box touches the frame border.
        crop: crop PNG path relative to the directory.
        visibility: unoccluded fraction of the object's pixels (queries only).
        image: full goal image path relative to the directory (queries only).
        context: context crop PNG path relative to the directory, or None.
        context_factor: the context crop's growth factor (None without a context crop).
    """

    instance_id: int
    category: str
    frame_id: int
    point_id: int
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    hfov: float
    width: int
    height: int
    bbox: tuple[int, int, int, int]
    mask_area: int
    truncated: bool
    crop: str
    visibility: float | None = None
    image: str | None = None
    context: str | None = None
    context_factor: float | None = None


def records_to_table(records: Sequence[ObservationRecord], *, queries: bool = False) -> pa.Table:
    """Rows with ``obs_id`` (and ``query_id``) = 0, 1, 2, … in the given order."""
    n = len(records)
    cols: dict[str, object] = {
        "obs_id": np.arange(n, dtype=np.int64),
        "instance_id": [r.instance_id for r in records],
        "category": [r.category for r in records],
        "frame_id": [r.frame_id for r in records],
        "point_id": [r.point_id for r in records],
    }
    for k, name in enumerate(("pos_x", "pos_y", "pos_z")):
        cols[name] = [r.position[k] for r in records]
    for k, name in enumerate(("qx", "qy", "qz", "qw")):
        cols[name] = [r.rotation[k] for r in records]
    cols["hfov"] = [r.hfov for r in records]
    cols["width"] = [r.width for r in records]
    cols["height"] = [r.height for r in records]
    for k, name in enumerate(("x0", "y0", "x1", "y1")):
        cols[name] = [r.bbox[k] for r in records]
    cols["mask_area"] = [r.mask_area for r in records]
    cols["truncated"] = [bool(r.truncated) for r in records]
    cols["crop"] = [r.crop for r in records]
    schema = OBS_SCHEMA
    if queries:
        if any(r.visibility is None or r.image is None for r in records):
            raise ValueError("query records need visibility and image")
        cols["query_id"] = np.arange(n, dtype=np.int64)
        cols["visibility"] = [r.visibility for r in records]
        cols["image"] = [r.image for r in records]
        schema = QUERY_SCHEMA
    with_context = [r.context is not None for r in records]
    if any(with_context):
        if not all(with_context) or any(r.context_factor is None for r in records):
            raise ValueError("either every record has a context crop and factor or none has")
        cols["context"] = [r.context for r in records]
        cols["context_factor"] = [r.context_factor for r in records]
        schema = pa.schema([*schema, *CONTEXT_COLUMNS])
    arrays = [pa.array(cols[f.name], type=f.type) for f in schema]
    return pa.Table.from_arrays(arrays, schema=schema)


def write_table(table: pa.Table, path: str | os.PathLike[str]) -> Path:
    """Write a parquet table atomically (temp file in the same directory, then rename).

    Raises:
        SimViewError: when the directory cannot be written.
    """
    p = Path(path)
    try:
        with atomic_path(p) as tmp:
            pq.write_table(table, tmp)
    except OSError as e:
        raise SimViewError(f"cannot write {p}: {e.strerror}; choose a writable --out") from None
    return p


# ----------------------------------------------------------------------------------- reading


@dataclass(frozen=True)
class ObservationTable:
    """A checked ``observations.parquet`` (or, as :class:`QueryTable`, ``queries.parquet``).

    Every stage reads these tables through :func:`read_observations` / :func:`read_queries`
    (or :func:`read_table`), so the path and column checks live here only.

    Attributes:
        dir: the observation (query) directory; relative paths in the table are relative to it.
        path: the parquet file.
        table: the rows (all columns, or those asked for).
    """

    dir: Path
    path: Path
    table: pa.Table

    @property
    def num_rows(self) -> int:
        """Number of rows."""
        return int(self.table.num_rows)

    def __len__(self) -> int:
        """Number of rows."""
        return self.num_rows

    @property
    def column_names(self) -> list[str]:
        """Columns present."""
        return list(self.table.column_names)

    def values(self, name: str) -> list[object]:
        """One column as a Python list."""
        return list(self.table.column(name).to_pylist())

    def array(self, name: str, dtype: npt.DTypeLike | None = None) -> np.ndarray:
        """One numeric column as a NumPy array (of ``dtype`` when given)."""
        return np.asarray(self.table.column(name).to_numpy(), dtype=dtype)

    def files(self, name: str = "crop") -> list[Path]:
        """A path column (``crop``, or ``image`` for queries) joined to :attr:`dir`.

        Every path was checked on reading to stay inside :attr:`dir` (:func:`check_inside`).
        """
        return [self.dir / str(rel) for rel in self.values(name)]


@dataclass(frozen=True)
class QueryTable(ObservationTable):
    """A checked ``queries.parquet``.

    Its columns are the observation columns plus ``query_id``, ``visibility`` and ``image``
    (the full goal image; :meth:`files` ``("image")`` gives the paths).
    """


def _locate(path: str | os.PathLike[str], names: Sequence[str]) -> tuple[Path, Path]:
    """(directory, table file) for a directory holding one of ``names`` (first wins) or a file.

    Raises:
        SimViewError: no such path, or a directory without any of the tables.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        for name in names:
            if (p / name).is_file():
                return p, p / name
        raise SimViewError(
            f"no {' or '.join(names)} in {p} (an unfinished run?); "
            "run `simview explore` / `simview queries` again"
        )
    if p.is_file():
        return p.parent, p
    raise SimViewError(f"{p} does not exist; pass a directory holding {' or '.join(names)}")


#: Columns holding file paths relative to the table's directory.
PATH_COLUMNS = ("crop", "image", "context")


def check_inside(d: Path, rels: Sequence[object], table: Path, column: str) -> None:
    """Refuse a path column whose entries leave the directory ``d``.

    Each entry must be a non-empty relative path (no absolute path, no null) and its
    ``resolve()`` (symlinks followed, ``..`` applied) must lie inside ``d.resolve()``, so a table
    can only name files of its own directory.

    Raises:
        SimViewError: naming the first offending row.
    """
    root = d.resolve()
    for k, rel in enumerate(rels):
        if not isinstance(rel, str) or rel.strip() == "":
            raise SimViewError(f"table {table}: row {k} has no {column} path ({rel!r})")
        if "\x00" in rel:
            raise SimViewError(f"table {table}: row {k} {column} path {rel!r} holds a NUL byte")
        if os.path.isabs(rel) or Path(rel).is_absolute():
            raise SimViewError(
                f"table {table}: row {k} {column} path {rel!r} is absolute; paths must be "
                "relative to the table's directory"
            )
    inside = str(root).rstrip(os.sep) + os.sep
    targets = resolve_paths([os.path.join(root, str(rel)) for rel in rels])
    for k, (rel, target) in enumerate(zip(rels, targets, strict=True)):
        if target != str(root) and not target.startswith(inside):
            raise SimViewError(
                f"table {table}: row {k} {column} path {rel!r} points outside {root}; "
                "refusing to read it"
            )


def _read(
    path: str | os.PathLike[str],
    names: Sequence[str],
    columns: Sequence[str] | None,
    optional: Sequence[str],
    check_crops: bool,
) -> tuple[Path, Path, pa.Table]:
    d, p = _locate(path, names)
    try:
        present = pq.read_schema(p).names
        need = list(columns) if columns is not None else None
        if need is None:
            need = (QUERY_SCHEMA if p.name == QUERY_TABLE else OBS_SCHEMA).names
        missing = [c for c in need if c not in present]
        if missing:
            raise SimViewError(f"table {p} lacks columns {missing}; it is not a SimView table")
        read = None if columns is None else [*need, *(c for c in optional if c in present)]
        table = pq.read_table(p, columns=read)
    except (pa.ArrowException, OSError) as e:
        raise SimViewError(f"cannot read table {p}: {e}") from None
    for name in PATH_COLUMNS:
        if name in table.column_names:
            check_inside(d, table.column(name).to_pylist(), p, name)
    if check_crops:
        gone = [c for c in table.column("crop").to_pylist() if not (d / c).is_file()]
        if gone:
            raise SimViewError(
                f"table {p} names {len(gone)} missing crops: {d / gone[0]} does not exist"
            )
    return d, p, table


def read_observations(
    path: str | os.PathLike[str],
    *,
    columns: Sequence[str] | None = None,
    optional: Sequence[str] = (),
    check_crops: bool = False,
) -> ObservationTable:
    """Read an observation directory's ``observations.parquet`` (docs/contracts.md, observe).

    Args:
        path: the observation directory or the parquet file itself.
        columns: read only these columns (each required); None reads all and requires those
            of :data:`OBS_SCHEMA`.
        optional: with ``columns``, also read these when the table has them.
        check_crops: also check that every crop file exists.

    Raises:
        SimViewError: no table, a table missing required columns, a path (``crop``) that is
            absolute or leaves the directory, or a missing crop.
    """
    d, p, t = _read(path, (OBS_TABLE,), columns, optional, check_crops)
    return ObservationTable(d, p, t)


def read_queries(
    path: str | os.PathLike[str],
    *,
    columns: Sequence[str] | None = None,
    optional: Sequence[str] = (),
    check_crops: bool = False,
) -> QueryTable:
    """Read a query directory's ``queries.parquet``.

    Arguments as :func:`read_observations`; ``columns=None`` requires those of
    :data:`QUERY_SCHEMA`.

    Raises:
        SimViewError: no table, a table missing required columns, a path (``crop``, ``image``)
            that is absolute or leaves the directory, or a missing crop.
    """
    d, p, t = _read(path, (QUERY_TABLE,), columns, optional, check_crops)
    return QueryTable(d, p, t)


def read_table(path: str | os.PathLike[str], *, check_crops: bool = False) -> pa.Table:
    """Read an observation or query table, whichever a directory holds, as a pyarrow table.

    Args:
        path: an observation / query directory (``observations.parquet`` is preferred over
            ``queries.parquet``) or the parquet file itself.
        check_crops: also check that every crop file exists.

    Returns:
        The table; columns at least those of :data:`OBS_SCHEMA` (plus :data:`QUERY_SCHEMA`'s for
        queries).

    Raises:
        SimViewError: no table, or a table missing required columns or crops.
    """
    return _read(path, (OBS_TABLE, QUERY_TABLE), None, (), check_crops)[2]


# ----------------------------------------------------------------------------------- writing


def instances_json(scene: Scene, scene_dir: str | os.PathLike[str] | None) -> dict[str, object]:
    """The ``instances.json`` document for every instance of a map."""
    return {
        "scene": scene.name,
        "scene_dir": str(Path(scene_dir).resolve()) if scene_dir is not None else None,
        "instances": [
            {
                "id": ins.id,
                "category": ins.category,
                "region": ins.region,
                "centroid": list(ins.centroid) if ins.centroid is not None else None,
                "bounds_min": list(ins.bounds_min),
                "bounds_max": list(ins.bounds_max),
            }
            for _, ins in sorted(scene.instances.items())
        ],
    }


#: Names of the entries an observation or query directory holds (what ``--overwrite`` replaces).
RUN_ENTRIES = (
    OBS_TABLE,
    QUERY_TABLE,
    "summary.json",
    "instances.json",
    "sources.json",
    "free_space.npy",
    "free_space.json",
    "free_space.png",
    "free_space_*.npy",
    "free_space_*.json",
    "free_space_*.png",
    "crops",
    "images",
    "context",
)


class ObservationWriter:
    """Writes one observation (or query) directory: crops, then metadata, then the table.

    Everything is written into a temporary directory beside ``out_dir``
    (``.NAME.tmp-PID-RANDOM``, :class:`~simview.io.StagedDir`; :attr:`dir` is where to write) that
    :meth:`finish` renames over ``out_dir`` once complete, so a kill or an error at any moment
    leaves the old output (or none) and a rerun works. The output is locked while being written
    (a second writer is refused), and stale temporaries of dead runs are removed first. Call
    :meth:`abort` on failure (or use the writer as a context manager) to remove the temporary
    directory at once; a killed run's is removed by the next run.

    Example:
        >>> with ObservationWriter(out, overwrite=False) as w:     # doctest: +SKIP
        ...     rel = w.write_crop("000001_12", crop_rgb)
        ...     w.add(ObservationRecord(..., crop=rel))
        ...     w.finish(instances=instances_json(scene, None), summary={...})

    Args:
        out_dir: output directory (refused when it exists, is not empty and ``overwrite`` is
            not given, or holds files no SimView run writes there).
        queries: write ``queries.parquet`` (query schema) instead of ``observations.parquet``.
        overwrite: replace a previous run's directory (only once the new one is complete).
        compress_level: PNG compression level 0–9 (low is fast).

    Raises:
        SimViewError: a bad or locked output directory.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        queries: bool = False,
        overwrite: bool = False,
        compress_level: int = 1,
    ) -> None:
        self.out = Path(out_dir)
        self.queries = queries
        self.compress_level = compress_level
        self._stage = StagedDir(
            out_dir,
            overwrite=overwrite,
            marker=QUERY_TABLE if queries else OBS_TABLE,
            owned=RUN_ENTRIES,
            what="query directory" if queries else "observation directory",
        ).open()
        #: Where the run writes: the temporary directory until :meth:`finish`, then ``out_dir``.
        self.dir = self._stage.tmp
        (self.dir / "crops").mkdir()
        if queries:
            (self.dir / "images").mkdir()
        self.records: list[ObservationRecord] = []

    def write_crop(self, name: str, image: np.ndarray, folder: str = "crops") -> str:
        """Write ``folder/name.png``; returns the path relative to the directory."""
        rel = f"{folder}/{name}.png"
        (self.dir / folder).mkdir(exist_ok=True)
        write_png(self.dir / rel, image, self.compress_level)
        return rel

    def add(self, record: ObservationRecord) -> int:
        """Append a row whose crop is already written; returns its obs_id."""
        self.records.append(record)
        return len(self.records) - 1

    def extend(self, records: Iterable[ObservationRecord]) -> None:
        """Append several rows."""
        for r in records:
            self.add(r)

    def finish(self, *, instances: dict[str, object], summary: dict[str, object]) -> Path:
        """Write the metadata and, last, the table, then rename the directory over ``out_dir``.

        Writes ``instances.json``, ``summary.json`` and the table; afterwards :attr:`dir` is
        ``out_dir``. Returns the table's path there.

        Raises:
            SimViewError: when a row names a crop that is not on disk (nothing is renamed).
        """
        try:
            for r in self.records:
                for rel in (r.crop, r.image, r.context):
                    if rel is not None and not (self.dir / rel).is_file():
                        raise SimViewError(
                            f"crop {self.out / rel} is missing; the run did not finish"
                        )
            write_json(self.dir / "instances.json", instances)
            write_json(self.dir / "summary.json", summary)
            table = records_to_table(self.records, queries=self.queries)
            name = QUERY_TABLE if self.queries else OBS_TABLE
            write_table(table, self.dir / name)
        except BaseException:
            self.abort()
            raise
        self._stage.commit()
        self.dir = self.out
        return self.out / name

    def abort(self) -> None:
        """Remove the temporary directory and release the lock (the old output stays)."""
        self._stage.abort()

    def __enter__(self) -> ObservationWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._stage.done:
            self.abort()
