"""The Sweet Home 3D furniture catalogs: ``PluginFurnitureCatalog.properties`` as typed records.

A library is a ``.sh3f`` file: a zip holding ``PluginFurnitureCatalog.properties`` (Java
properties: ``name#N``, ``category#N``, ``model#N``, ``width#N`` ... per piece N, and
library-wide ``id``, ``name``, ``license``) and the pieces' OBJ, MTL and texture files.
:func:`load_catalog` reads every library of a directory into :class:`CatalogEntry` records; a file
that is not a zip, lacks its catalog, or a piece with impossible sizes or a missing model is left
out with one warning naming it.
"""

from __future__ import annotations

import logging
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

#: The catalog file inside a library.
CATALOG_FILE = "PluginFurnitureCatalog.properties"
#: Sizes (cm) a piece of furniture may have; anything outside is an impossible catalog line.
SIZE_RANGE_CM = (0.05, 3000.0)
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
_ESCAPES = {"t": "\t", "n": "\n", "r": "\r", "f": "\f"}


@dataclass(frozen=True)
class CatalogEntry:
    """One piece of a furniture library.

    Attributes:
        library: the library's file stem (``BlendSwap-CC-0``).
        index: N of the ``#N`` keys in the catalog.
        id: the piece's catalog id (``Blend Swap CC-0#armchair``; ``library/N`` when absent).
        name: display name (``Armchair``).
        category: the catalog's category (``Living room``, ``Bathroom``, ...).
        tags: lower-case tags.
        model: path of the OBJ inside the zip (no leading slash).
        width: size along x in cm (Sweet Home 3D: the model's bounding box is scaled to it).
        depth: size along z in cm.
        height: size along y in cm.
        elevation: height of its bottom above the floor in cm.
        model_rotation: row-major 3x3 rotation applied to the model before scaling.
        door_or_window: whether it is a door or a window.
        creator: the model's author.
        license: the library's license line.
    """

    library: str
    index: int
    id: str
    name: str
    category: str
    tags: tuple[str, ...]
    model: str
    width: float
    depth: float
    height: float
    elevation: float
    model_rotation: tuple[float, ...]
    door_or_window: bool
    creator: str
    license: str

    @property
    def key(self) -> str:
        """A stable, file-name-safe key: ``library-N``."""
        return f"{self.library}-{self.index}"


@dataclass(frozen=True)
class Library:
    """One ``.sh3f`` file and its catalog.

    Attributes:
        path: the file.
        name: its file stem.
        title: the catalog's ``name`` (``Blend Swap CC-0``).
        license: the catalog's ``license`` line (``Public domain``, ``Creative Commons ...``).
        entries: its pieces, in catalog order.
    """

    path: Path
    name: str
    title: str
    license: str
    entries: tuple[CatalogEntry, ...]


def parse_properties(text: str) -> dict[str, str]:
    r"""Parse Java ``.properties`` text into a dict (later keys win).

    Handles comments (``#``, ``!``), continuation lines, ``=`` / ``:`` / blank separators,
    backslash escapes and ``\uXXXX``.
    """
    out: dict[str, str] = {}
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i].lstrip(" \t\f")
        i += 1
        if not line or line[0] in "#!":
            continue
        while _continues(line) and i < len(lines):
            line = line[:-1] + lines[i].lstrip(" \t\f")
            i += 1
        if _continues(line):
            line = line[:-1]
        key, value = _split(line)
        out[_unescape(key)] = _unescape(value)
    return out


def _continues(line: str) -> bool:
    n = len(line) - len(line.rstrip("\\"))
    return n % 2 == 1


def _split(line: str) -> tuple[str, str]:
    k = 0
    while k < len(line):
        c = line[k]
        if c == "\\":
            k += 2
            continue
        if c in "=: \t\f":
            break
        k += 1
    key, rest = line[:k], line[k:]
    rest = rest.lstrip(" \t\f")
    if rest[:1] in ("=", ":"):
        rest = rest[1:].lstrip(" \t\f")
    return key, rest


def _unescape(s: str) -> str:
    if "\\" not in s:
        return s
    out: list[str] = []
    k = 0
    while k < len(s):
        c = s[k]
        if c != "\\" or k + 1 == len(s):
            out.append(c)
            k += 1
            continue
        n = s[k + 1]
        if n == "u" and re.fullmatch(r"[0-9a-fA-F]{4}", s[k + 2 : k + 6]):
            out.append(chr(int(s[k + 2 : k + 6], 16)))
            k += 6
            continue
        out.append(_ESCAPES.get(n, n))
        k += 2
    return "".join(out)


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # the Java default for .properties files


def _number(props: dict[str, str], key: str, default: float | None = None) -> float:
    raw = props.get(key)
    if raw is None:
        if default is None:
            raise ValueError(f"{key} is missing")
        return default
    v = float(raw)
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError(f"{key} is not finite")
    return v


def _entry(
    props: dict[str, str], n: int, library: str, license: str, names: set[str]
) -> CatalogEntry:
    model = props.get(f"model#{n}", "").lstrip("/")
    if not model:
        raise ValueError("no model")
    if model not in names:
        raise ValueError(f"model {model} is not in the library")
    w, d, h = (_number(props, f"{k}#{n}") for k in ("width", "depth", "height"))
    lo, hi = SIZE_RANGE_CM
    if not all(lo <= v <= hi for v in (w, d, h)):
        raise ValueError(f"impossible size {w} x {d} x {h} cm")
    elevation = _number(props, f"elevation#{n}", 0.0)
    if not 0.0 <= elevation <= hi:
        raise ValueError(f"impossible elevation {elevation} cm")
    rot_raw = props.get(f"modelRotation#{n}")
    rot = _IDENTITY if rot_raw is None else tuple(float(x) for x in rot_raw.split())
    if len(rot) != 9 or not all(abs(x) <= 1.0001 for x in rot):
        raise ValueError(f"modelRotation {rot_raw!r} is not a 3x3 rotation")
    tags = tuple(t.strip().lower() for t in props.get(f"tags#{n}", "").split(",") if t.strip())
    return CatalogEntry(
        library=library,
        index=n,
        id=props.get(f"id#{n}", f"{library}/{n}"),
        name=props.get(f"name#{n}", "").strip(),
        category=props.get(f"category#{n}", "").strip(),
        tags=tags,
        model=model,
        width=w,
        depth=d,
        height=h,
        elevation=elevation,
        model_rotation=rot,
        door_or_window=props.get(f"doorOrWindow#{n}", "false").strip().lower() == "true",
        creator=props.get(f"creator#{n}", "").strip(),
        license=license,
    )


def read_library(path: Path) -> Library | None:
    """One library's catalog; None (with one warning) when the file is not a usable library.

    Pieces whose lines are impossible (sizes, rotation) or whose model is not in the zip are left
    out with one warning each.
    """
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if CATALOG_FILE not in names:
                log.warning("furniture library %s has no %s; skipped", path, CATALOG_FILE)
                return None
            text = _decode(z.read(CATALOG_FILE))
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        log.warning("furniture library %s is not a readable zip (%s); skipped", path, e)
        return None
    props = parse_properties(text)
    name = path.stem
    license = props.get("license", "").strip() or "see the library's LICENSE.TXT"
    indices = sorted(
        {int(m.group(1)) for k in props if (m := re.fullmatch(r"model#(\d+)", k)) is not None}
    )
    entries = []
    for n in indices:
        try:
            entries.append(_entry(props, n, name, license, names))
        except ValueError as e:
            what = props.get(f"id#{n}", f"#{n}")
            log.warning("furniture %s (%s, entry %d): %s; skipped", what, path.name, n, e)
    return Library(path, name, props.get("name", name).strip(), license, tuple(entries))


def load_catalog(directory: Path) -> list[Library]:
    """Every usable library (``*.sh3f``) of a directory, sorted by file name."""
    libs = []
    for p in sorted(Path(directory).glob("*.sh3f")):
        lib = read_library(p)
        if lib is not None:
            libs.append(lib)
    return libs
