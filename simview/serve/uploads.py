"""Observations a robot pushes: unpacked, checked against the map, embedded and appended.

Two forms (docs/serve.md):

- an observation directory (``observations.parquet``, ``crops/``, optionally ``instances.json``)
  packed as a zip or tar (``Content-Type`` ``application/zip``, ``application/x-tar``,
  ``application/gzip`` or ``application/octet-stream``). Only those files are unpacked, by
  name: no member outside ``crops/`` or the top level, no ``..``, no absolute name, no link,
  at most :attr:`Limits.max_archive_members` members and :attr:`Limits.max_extract_bytes`
  bytes (counted while unpacking, not trusted from the headers);
- JSON ``{"crops": [{"image_base64", "instance_id", "position"?, "rotation"?, "hfov"?}]}``,
  written as an observation directory with :class:`simview.observe.table.ObservationWriter`.

Either becomes a directory under :attr:`Home.uploads_dir` (the memory's crops point there),
every crop goes through :func:`simview.images.open_rgb`, and every instance id must be one of
the map's. Then, under the home's write lock, :meth:`Memory.append` builds a new memory, it is
saved atomically and swapped in. Anything refused leaves the memory and its files unchanged.
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import re
import secrets
import shutil
import stat
import tarfile
import time
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

from simview import validate
from simview.errors import SimViewError
from simview.images import open_rgb
from simview.io import write_json
from simview.memory.calibrate import CalibrationConfig, calibrate
from simview.memory.files import Calibration
from simview.memory.store import Memory
from simview.memory.store import read_observations as read_observation_set
from simview.observe.table import ObservationRecord, ObservationWriter
from simview.observe.table import read_observations as read_observation_table
from simview.serve.homes import Home
from simview.serve.limits import Limits

#: Files of an observation directory that an archive may carry (others are skipped).
TOP_FILES = ("observations.parquet", "instances.json")
_CROP_FILE = re.compile(r"^[A-Za-z0-9._-]{1,200}$")


class Conflict(SimViewError):
    """The pushed observations are already in the memory (HTTP 409)."""


def push(home: Home, body: bytes, content_type: str, limits: Limits) -> tuple[int, int]:
    """Append pushed observations to a home's memory.

    Returns:
        (observations added, vectors in the memory now).

    Raises:
        SimViewError: a bad upload, an instance the map lacks, or a failed append; the memory
            is unchanged.
        Conflict: the same observations were pushed before.
    """
    if not body:
        raise SimViewError("the request body is empty: send an observation archive or JSON crops")
    home.uploads_dir.mkdir(parents=True, exist_ok=True)
    name = time.strftime("%Y%m%d-%H%M%S-") + secrets.token_hex(4)
    out = home.uploads_dir / name
    try:
        if content_type.startswith("application/json"):
            _write_json_crops(home, body, out, limits)
        else:
            _unpack(body, out, limits)
            _complete(home, out, limits)
        return _append(home, out)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise


def _append(home: Home, obs_dir: Path) -> tuple[int, int]:
    with home.write_lock:
        memory: Memory = home.snapshot.memory
        table = read_observation_table(obs_dir, columns=("instance_id", "crop"))
        ids = np.unique(table.array("instance_id", np.int64)).tolist()
        lacking = [i for i in ids if i not in memory.instances]
        if lacking:
            raise SimViewError(
                f"observations of instance {', '.join(map(str, lacking[:5]))}, which the map of "
                f"home {home.name!r} lacks; nothing appended"
            )
        fp = read_observation_set(obs_dir).fingerprint
        if any(s.fingerprint == fp for s in memory.header.sources):
            raise Conflict("these observations are already in the memory; nothing appended")
        new = memory.append([obs_dir], home.encoder)
        new.calibration = _recalibrate(memory, new)
        new.save(home.mem_dir)
        home.swap(new)
        return len(new) - len(memory), len(new)


def _recalibrate(old: Memory, new: Memory) -> Calibration | None:
    """The appended memory's "is it in this home" calibration, with the old one's settings.

    A calibration is made for one vector count (docs/queries.md), so an append would leave the
    memory uncalibrated; a calibrated home stays calibrated. An uncalibrated one stays so.
    """
    cal = old.calibration
    if cal is None:
        return None
    st = cal.settings
    cfg = CalibrationConfig(
        folds=int(st.get("folds", 3)),
        per_instance=int(st.get("per_instance", 4)),
        seed=int(st.get("seed", 0)),
        ridge=float(st.get("ridge", 1e-2)),
        operating_point=cal.operating_point,
    )
    try:
        return calibrate(new, cfg)
    except SimViewError:
        return None


# ---------------------------------------------------------------------------- JSON crops
def _write_json_crops(home: Home, body: bytes, out: Path, limits: Limits) -> None:
    try:
        doc = json.loads(body)
    except (ValueError, UnicodeDecodeError):
        raise SimViewError("the request body is not valid JSON") from None
    crops = doc.get("crops") if isinstance(doc, dict) else None
    if not isinstance(crops, list) or not crops:
        raise SimViewError(
            'JSON observations need {"crops": [{"image_base64", "instance_id"}, ...]}'
        )
    instances = home.snapshot.memory.instances
    rows = []
    for k, c in enumerate(crops):
        where = f"crops[{k}]"
        if not isinstance(c, dict) or not isinstance(c.get("image_base64"), str):
            raise SimViewError(f"{where} needs an image_base64 string")
        iid = validate.integer(
            c.get("instance_id"), f"{where}.instance_id", min_value=1, max_value=2**31 - 1
        )
        if iid not in instances:
            raise SimViewError(
                f"{where}: instance {iid} is not in the map of home {home.name!r}; nothing appended"
            )
        try:
            data = base64.b64decode(c["image_base64"], validate=True)
        except (binascii.Error, ValueError):
            raise SimViewError(f"{where}.image_base64 is not valid base64") from None
        rgb = open_rgb(data, what="crop", name=where, max_pixels=limits.max_image_pixels)
        pos = validate.vector(c.get("position", (0.0, 0.0, 0.0)), 3, f"{where}.position")
        rot = validate.unit_quaternion(c.get("rotation", (0.0, 0.0, 0.0, 1.0)), f"{where}.rotation")
        hfov = validate.in_range(c.get("hfov", 90.0), f"{where}.hfov", 1.0, 179.0)
        rows.append((iid, rgb, pos, rot, hfov))
    with ObservationWriter(out) as w:
        for k, (iid, rgb, pos, rot, hfov) in enumerate(rows):
            h, wd = rgb.shape[:2]
            rel = w.write_crop(f"{k:06d}_{iid}", rgb)
            w.add(
                ObservationRecord(
                    instance_id=iid,
                    category=instances[iid].category,
                    frame_id=k,
                    point_id=-1,
                    position=(pos[0], pos[1], pos[2]),
                    rotation=(rot[0], rot[1], rot[2], rot[3]),
                    hfov=hfov,
                    width=wd,
                    height=h,
                    bbox=(0, 0, wd, h),
                    mask_area=wd * h,
                    truncated=False,
                    crop=rel,
                )
            )
        w.finish(instances=_instances_doc(home), summary={"pushed": len(rows), "source": "serve"})


def _instances_doc(home: Home) -> dict[str, object]:
    """``instances.json`` of the memory's own map (scene of its first source)."""
    m = home.snapshot.memory
    src = m.header.sources[0] if m.header.sources else None

    def v(x: tuple[float, float, float] | None) -> list[float] | None:
        return None if x is None else list(x)

    return {
        "scene": src.scene if src else None,
        "scene_dir": src.scene_dir if src else None,
        "instances": [
            {
                "id": r.instance_id,
                "category": r.category,
                "region": r.region,
                "centroid": v(r.centroid),
                "bounds_min": v(r.bounds_min),
                "bounds_max": v(r.bounds_max),
            }
            for r in (m.instances[i] for i in sorted(m.instances))
        ],
    }


# ---------------------------------------------------------------------------- archives
def _complete(home: Home, out: Path, limits: Limits) -> None:
    """Check an unpacked directory's crops; give it the memory's map when it has none."""
    table = read_observation_table(out, columns=("instance_id", "crop"))
    if table.num_rows == 0:
        raise SimViewError("the uploaded observation table is empty")
    for path in table.files("crop"):
        if not path.is_file():
            raise SimViewError(
                f"the upload's table names crop {path.relative_to(out)}, which it lacks"
            )
        open_rgb(
            path, what="crop", name=str(path.relative_to(out)), max_pixels=limits.max_image_pixels
        )
    if not (out / "instances.json").is_file():
        write_json(out / "instances.json", _instances_doc(home))


def _unpack(data: bytes, out: Path, limits: Limits) -> None:
    """Unpack the observation files of a zip or tar archive into ``out`` (see the module doc)."""
    out.mkdir()
    members = list(_members(data))
    if len(members) > limits.max_archive_members:
        raise SimViewError(f"the archive has over {limits.max_archive_members} members")
    names = [n for n, _ in members]
    prefix = _common_prefix(names)
    total = 0
    kept = 0
    for name, opener in members:
        rel = name[len(prefix) :]
        if rel in TOP_FILES or (rel.startswith("crops/") and _CROP_FILE.match(rel[6:] or "")):
            dest = out / rel
            dest.parent.mkdir(exist_ok=True)
            try:
                with opener() as src, open(dest, "xb") as f:
                    while block := src.read(1 << 16):
                        total += len(block)
                        if total > limits.max_extract_bytes:
                            raise SimViewError(
                                f"the archive unpacks to over {limits.max_extract_bytes} bytes"
                            )
                        f.write(block)
            except FileExistsError:
                raise SimViewError(f"the archive holds {rel} twice") from None
            except (zipfile.BadZipFile, tarfile.TarError, EOFError, zlib.error, OSError) as e:
                raise SimViewError(f"the archive is truncated or corrupt at {rel} ({e})") from None
            kept += 1
    if not (out / "observations.parquet").is_file():
        raise SimViewError(
            "the archive holds no observations.parquet (at its top or in one folder)"
        )


def _members(data: bytes) -> Iterator[tuple[str, Any]]:
    """(checked name, opener) of each regular file of a zip or tar archive."""
    buf = io.BytesIO(data)
    if data[:4] == b"PK\x03\x04" or data[:4] == b"PK\x05\x06":
        try:
            zf = zipfile.ZipFile(buf)
            infos = zf.infolist()
        except (zipfile.BadZipFile, EOFError, ValueError) as e:
            raise SimViewError(f"the upload is not a readable zip archive ({e})") from None
        for info in infos:
            mode = info.external_attr >> 16
            if stat.S_ISLNK(mode):
                raise SimViewError(f"the archive holds a link ({_short(info.filename)}); refused")
            if info.flag_bits & 0x1:
                raise SimViewError("the archive is encrypted")
            if info.is_dir():
                continue
            yield _check_name(info.filename), (lambda i=info: zf.open(i))
        return
    try:
        tf = tarfile.open(fileobj=buf, mode="r:*")
        tinfos = tf.getmembers()
    except (tarfile.TarError, EOFError, zlib.error, OSError) as e:
        raise SimViewError(
            f"the upload is not a zip or tar archive, or it is truncated ({e})"
        ) from None
    for t in tinfos:
        if t.isdir():
            continue
        if not t.isreg():
            raise SimViewError(f"the archive holds a link or device ({_short(t.name)}); refused")
        yield _check_name(t.name), (lambda t=t: _tar_member(tf, t))


def _tar_member(tf: tarfile.TarFile, t: tarfile.TarInfo) -> IO[bytes]:
    f = tf.extractfile(t)
    if f is None:
        raise SimViewError(f"the archive member {_short(t.name)} cannot be read")
    return f


def _check_name(name: str) -> str:
    n = name.replace("\\", "/")
    while n.startswith("./"):
        n = n[2:]
    parts = n.split("/")
    if (
        not n
        or n.startswith("/")
        or "\0" in n
        or any(p in ("..", "") for p in parts)
        or re.match(r"^[A-Za-z]:", n)
    ):
        raise SimViewError(f"the archive member {_short(name)} leaves the directory; refused")
    return n


def _common_prefix(names: list[str]) -> str:
    """``DIR/`` when the table sits in one top-level folder, else ""."""
    if "observations.parquet" in names:
        return ""
    tops = {n.split("/", 1)[0] for n in names if "/" in n}
    if len(tops) == 1:
        top = tops.pop()
        if f"{top}/observations.parquet" in names:
            return f"{top}/"
    return ""


def _short(text: str) -> str:
    return repr(text[:80])
