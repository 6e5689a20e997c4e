"""Observation directories as a memory reads them: rows, crops, instances, fingerprints.

:func:`read_observations` reads one directory (its table through
:func:`simview.observe.table.read_observations`, its ``instances.json``) into an
:class:`ObservationSet`; :func:`read_all` reads several and refuses duplicates and copies;
:func:`merge_instances` folds a set's instances into a memory's. :mod:`simview.memory.store`
builds and appends memories from them.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simview.errors import SimViewError
from simview.io import resolve_paths
from simview.memory.files import InstanceRecord, vec3
from simview.observe.table import read_observations as read_observation_table

__all__ = ["ObservationSet", "fingerprint", "merge_instances", "read_all", "read_observations"]

log = logging.getLogger(__name__)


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
        fingerprint: sha256 of the table file and the crops' names and sizes
            (:func:`fingerprint`).
        context: (n,) object str absolute context crop paths, None when the table has none.
        context_factor: their growth factor (:mod:`simview.observe.context`), or None.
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
    fingerprint: str | None = None
    context: np.ndarray | None = None
    context_factor: float | None = None


def fingerprint(table_path: Path, crops: Sequence[str]) -> str:
    """A cheap content fingerprint of an observation directory.

    sha256 over the bytes of its table, then each crop's relative name and size in bytes; two
    byte-identical copies of one directory give the same value wherever they are.
    """
    h = hashlib.sha256()
    with open(table_path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    root = table_path.parent
    inside = str(root).rstrip(os.sep) + os.sep
    for c in crops:
        rel = c[len(inside) :] if c.startswith(inside) else os.path.relpath(c, root)
        h.update(f"\0{rel}\0{os.path.getsize(c)}".encode())
    return h.hexdigest()


def read_observations(obs_dir: Path | str) -> ObservationSet:
    """Read an observation directory's table and ``instances.json`` (docs/contracts.md, observe).

    Raises:
        SimViewError: when the directory, its table or a crop is missing, a crop path leaves the
            directory, an instance id is <= 0, or the table is empty.
    """
    d = Path(obs_dir).expanduser().resolve()
    table = read_observation_table(
        d,
        columns=("obs_id", "instance_id", "crop"),
        optional=("category", "context", "context_factor"),
    )
    where = table.path
    if table.num_rows == 0:
        raise SimViewError(f"{where}: the observation table is empty; nothing to register")
    obs_id = table.array("obs_id", np.int64)
    if len(np.unique(obs_id)) != len(obs_id):
        raise SimViewError(f"{where}: obs_id values are not unique")
    for name in ("obs_id", "instance_id"):
        if table.table.column(name).null_count:
            raise SimViewError(f"{where}: {name} has null values")
    inst = table.array("instance_id", np.int64)
    if inst.min() <= 0 or inst.max() > np.iinfo(np.int32).max:
        bad = int(inst[(inst <= 0) | (inst > np.iinfo(np.int32).max)][0])
        raise SimViewError(
            f"{where}: instance_id {bad} is not a valid instance (ids are 1..2^31-1; 0 is "
            "background); drop those rows"
        )
    inst = inst.astype(np.int32)
    if "category" in table.column_names:
        cat = np.asarray(
            [str(c) if c is not None else "unknown" for c in table.values("category")],
            dtype=object,
        )
    else:
        cat = np.full(len(obs_id), "unknown", dtype=object)
    crops = np.asarray(resolve_paths(table.files("crop")), object)
    # Checking every crop first keeps a long embedding run from failing at its end.
    for c in crops:
        if not os.path.isfile(c):
            raise SimViewError(f"{where}: crop file {c} does not exist")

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
                    centroid=vec3(ent.get("centroid")),
                    bounds_min=vec3(ent.get("bounds_min")),
                    bounds_max=vec3(ent.get("bounds_max")),
                    n_obs=0,
                )
        except (ValueError, KeyError, TypeError) as e:
            raise SimViewError(f"{ij}: malformed instances.json ({e})") from None
    else:
        log.warning("%s: no instances.json; instance positions are unknown", d)
    if scene_dir is not None:
        scene_dir = str(Path(scene_dir).expanduser().resolve())
    fs_dir = str(d) if (d / "free_space.npy").is_file() else None
    fp = fingerprint(table.path, crops.tolist())
    context, factor = None, None
    if "context" in table.column_names and "context_factor" in table.column_names:
        factors = set(table.values("context_factor"))
        if len(factors) != 1 or None in factors:
            raise SimViewError(f"{where}: context_factor must be one value for every row")
        factor = float(factors.pop())  # type: ignore[arg-type]
        context = np.asarray(resolve_paths(table.files("context")), object)
        for c in context:
            if not os.path.isfile(c):
                raise SimViewError(f"{where}: context crop file {c} does not exist")
    return ObservationSet(
        d, obs_id, inst, cat, crops, records, scene, scene_dir, fs_dir, fp, context, factor
    )


def read_all(obs_dirs: Sequence[Path | str] | Path | str) -> list[ObservationSet]:
    """Read one or more observation directories; the same one twice, or copies, are refused."""
    dirs = [obs_dirs] if isinstance(obs_dirs, str | Path) else list(obs_dirs)
    if not dirs:
        raise SimViewError("no observation directory given")
    sets = [read_observations(p) for p in dirs]
    paths = [s.path for s in sets]
    if len(set(paths)) != len(paths):
        raise SimViewError("the same observation directory is given twice")
    prints = [s.fingerprint for s in sets]
    if len(set(prints)) != len(prints):
        raise SimViewError("two of the observation directories given are copies of each other")
    return sets


def merge_instances(instances: dict[int, InstanceRecord], s: ObservationSet) -> None:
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
