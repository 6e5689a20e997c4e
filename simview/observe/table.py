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

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from simview.errors import SimViewError
from simview.io import atomic_path, prepare_out_dir, write_json, write_png
from simview.scene.types import Scene

__all__ = [
    "OBS_SCHEMA",
    "OBS_TABLE",
    "QUERY_SCHEMA",
    "QUERY_TABLE",
    "RUN_FILES",
    "ObservationRecord",
    "ObservationTable",
    "ObservationWriter",
    "QueryTable",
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
    "crops/*.png",
    "images/*.png",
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
        """A path column (``crop``, or ``image`` for queries) joined to :attr:`dir`."""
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
    except (pa.ArrowInvalid, OSError) as e:
        raise SimViewError(f"cannot read table {p}: {e}") from None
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
        SimViewError: no table, a table missing required columns, or a missing crop.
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
        SimViewError: no table, a table missing required columns, or a missing crop.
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


class ObservationWriter:
    """Writes one observation (or query) directory: crops, then metadata, then the table.

    Example:
        >>> w = ObservationWriter(out, overwrite=False)          # doctest: +SKIP
        >>> rel = w.write_crop("000001_12", crop_rgb)             # doctest: +SKIP
        >>> w.add(ObservationRecord(..., crop=rel))               # doctest: +SKIP
        >>> w.finish(instances=instances_json(scene, None), summary={...})  # doctest: +SKIP

    Args:
        out_dir: output directory (created; refused when not empty unless ``overwrite``).
        queries: write ``queries.parquet`` (query schema) instead of ``observations.parquet``.
        overwrite: clear a previous run's files first.
        compress_level: PNG compression level 0–9 (low is fast).
    """

    def __init__(
        self,
        out_dir: str | os.PathLike[str],
        *,
        queries: bool = False,
        overwrite: bool = False,
        compress_level: int = 1,
    ) -> None:
        self.dir = prepare_out_dir(out_dir, overwrite=overwrite, owned=RUN_FILES)
        self.queries = queries
        self.compress_level = compress_level
        (self.dir / "crops").mkdir(exist_ok=True)
        if queries:
            (self.dir / "images").mkdir(exist_ok=True)
        self.records: list[ObservationRecord] = []

    def write_crop(self, name: str, image: np.ndarray, folder: str = "crops") -> str:
        """Write ``folder/name.png``; returns the path relative to the directory."""
        rel = f"{folder}/{name}.png"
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
        """Write ``instances.json``, ``summary.json`` and, last, the table; returns its path.

        Raises:
            SimViewError: when a row names a crop that is not on disk.
        """
        for r in self.records:
            for rel in (r.crop, r.image):
                if rel is not None and not (self.dir / rel).is_file():
                    raise SimViewError(f"crop {self.dir / rel} is missing; the run did not finish")
        write_json(self.dir / "instances.json", instances)
        write_json(self.dir / "summary.json", summary)
        table = records_to_table(self.records, queries=self.queries)
        return write_table(table, self.dir / (QUERY_TABLE if self.queries else OBS_TABLE))
