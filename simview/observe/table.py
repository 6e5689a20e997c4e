"""Observation / query directories: table schema, atomic I/O and a writer (docs/contracts.md).

An observation directory holds ``crops/*.png``, ``instances.json``, ``summary.json`` and, written
last, ``observations.parquet`` (one row per crop). A query directory is the same with
``queries.parquet`` and ``images/*.png``. Because the table is written last and atomically, a
directory without a table is an interrupted run, and a table never names a missing crop.

Importers of real data use :class:`ObservationWriter` the same way :func:`simview.observe.explore`
does: write crops, :meth:`~ObservationWriter.add` rows, then :meth:`~ObservationWriter.finish`.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from simview.errors import SimViewError
from simview.io import atomic_path
from simview.scene.types import Scene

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

#: Files a run writes at the top of its directory (removed by ``overwrite``).
_OWN_FILES = (
    OBS_TABLE,
    QUERY_TABLE,
    "summary.json",
    "instances.json",
    "free_space.npy",
    "free_space.json",
    "free_space.png",
)
_OWN_DIRS = ("crops", "images")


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


def read_table(path: str | os.PathLike[str], *, check_crops: bool = False) -> pa.Table:
    """Read an observation or query table.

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
    p = Path(path)
    if p.is_dir():
        d = p
        for name in (OBS_TABLE, QUERY_TABLE):
            if (p / name).is_file():
                p = p / name
                break
        else:
            raise SimViewError(
                f"no {OBS_TABLE} or {QUERY_TABLE} in {d} (an unfinished run?); "
                "run `simview explore` / `simview queries` again"
            )
    elif p.is_file():
        d = p.parent
    else:
        raise SimViewError(f"observation table {p} does not exist")
    try:
        table = pq.read_table(p)
    except (pa.ArrowInvalid, OSError) as e:
        raise SimViewError(f"cannot read table {p}: {e}") from None
    need = QUERY_SCHEMA if p.name == QUERY_TABLE else OBS_SCHEMA
    missing = [f.name for f in need if f.name not in table.column_names]
    if missing:
        raise SimViewError(f"table {p} lacks columns {missing}; it is not a SimView table")
    if check_crops:
        gone = [c for c in table.column("crop").to_pylist() if not (d / c).is_file()]
        if gone:
            raise SimViewError(f"table {p} names {len(gone)} missing crops, e.g. {d / gone[0]}")
    return table


def prepare_out_dir(out: str | os.PathLike[str], *, overwrite: bool = False) -> Path:
    """Create (or, with ``overwrite``, clear the outputs of) a run's output directory.

    Only files a run writes are removed (tables first, so no table outlives its crops).

    Raises:
        SimViewError: empty path, not a directory, not writable, or not empty without overwrite.
    """
    if str(out).strip() == "":
        raise SimViewError("output directory is empty; pass --out DIR")
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise SimViewError(f"output {d} exists and is not a directory; choose another --out")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".write-test.")
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise SimViewError(
            f"cannot write to output directory {d}: {e.strerror}; choose a writable --out"
        ) from None
    entries = [e for e in d.iterdir()]
    if entries and not overwrite:
        raise SimViewError(
            f"output directory {d} is not empty; pass --overwrite or choose another --out"
        )
    if overwrite:
        for name in _OWN_FILES:
            (d / name).unlink(missing_ok=True)
        for sub in _OWN_DIRS:
            if (d / sub).is_dir():
                for f in (d / sub).glob("*.png"):
                    f.unlink()
    return d


def write_png(path: str | os.PathLike[str], image: np.ndarray, compress_level: int = 1) -> None:
    """Write an (H, W, 3) uint8 image as PNG (temp file + rename, so no half-written crop)."""
    from PIL import Image

    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    Image.fromarray(np.ascontiguousarray(image)).save(
        tmp, format="PNG", compress_level=compress_level
    )
    os.replace(tmp, p)


def write_json(path: str | os.PathLike[str], obj: object) -> None:
    """Write JSON atomically."""
    p = Path(path)
    with atomic_path(p) as tmp, open(tmp, "w") as f:
        json.dump(obj, f, indent=2)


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
        self.dir = prepare_out_dir(out_dir, overwrite=overwrite)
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
