"""``NAME.semantic.txt``: the HM3D instance annotation file (parse and write).

First line ``HM3D Semantic Annotations``, then one line per instance
``ID,HEXCOLOR,"category",regionID`` (the category quoted, ``""`` for a quote inside it).
"""

from __future__ import annotations

import csv
import os
import re
from dataclasses import dataclass
from pathlib import Path

from simview.errors import SimViewError

#: First line of every semantic annotation file.
HEADER = "HM3D Semantic Annotations"
#: An instance colour: six hex digits, no ``#``.
HEX_COLOR = re.compile(r"^[0-9A-Fa-f]{6}$")


@dataclass(frozen=True)
class SemanticEntry:
    """One line of ``NAME.semantic.txt``.

    Attributes:
        id: instance id (> 0).
        color: instance colour in the semantic mesh, ``"RRGGBB"`` upper-case hex.
        category: category name (may contain commas).
        region: region (room) id; -1 when unknown.
    """

    id: int
    color: str
    category: str
    region: int


# --------------------------------------------------------------------------- annotation txt


def parse_semantic_txt(path: str | os.PathLike[str]) -> list[SemanticEntry]:
    """Read an HM3D semantic annotation file.

    Args:
        path: ``NAME.semantic.txt``.

    Returns:
        Entries in file order.

    Raises:
        SimViewError: missing file, wrong header, a malformed line (names file and line number),
            or an id listed twice.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise SimViewError(f"semantic annotation file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise SimViewError(f"cannot read semantic annotation file {p}: {e}") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:60] if lines else ""
        raise SimViewError(
            f"{p}:1: first line must be {HEADER!r}, got {first!r} (is this an HM3D .semantic.txt?)"
        )
    entries: list[SemanticEntry] = []
    seen: dict[int, int] = {}
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        entry = _parse_line(line, p, lineno)
        if entry.id in seen:
            raise SimViewError(
                f"{p}:{lineno}: instance id {entry.id} already listed on line {seen[entry.id]}"
            )
        seen[entry.id] = lineno
        entries.append(entry)
    return entries


def _parse_line(line: str, path: Path, lineno: int) -> SemanticEntry:
    where = f"{path}:{lineno}"
    try:
        fields = next(csv.reader([line], skipinitialspace=True, strict=True))
    except csv.Error as e:
        raise SimViewError(f"{where}: malformed line ({e}): {line.strip()[:80]!r}") from None
    if len(fields) != 4:
        raise SimViewError(
            f'{where}: expected ID,HEXCOLOR,"category",regionID (4 fields, category quoted '
            f"if it has commas), got {len(fields)} fields: {line.strip()[:80]!r}"
        )
    sid, color, category, sregion = (f.strip() if i != 2 else f for i, f in enumerate(fields))
    try:
        iid = int(sid)
    except ValueError:
        raise SimViewError(f"{where}: instance id must be an integer, got {sid!r}") from None
    if iid <= 0:
        raise SimViewError(f"{where}: instance id must be > 0 (0 means unknown), got {iid}")
    if not HEX_COLOR.match(color):
        raise SimViewError(f"{where}: colour must be 6 hex digits like 1A2B3C, got {color!r}")
    try:
        region = int(sregion)
    except ValueError:
        raise SimViewError(f"{where}: region id must be an integer, got {sregion!r}") from None
    return SemanticEntry(id=iid, color=color.upper(), category=category, region=region)


def format_semantic_txt(entries: list[SemanticEntry]) -> str:
    """Text of a semantic annotation file: the header, then one line per entry, LF line ends."""
    out = [HEADER]
    for e in entries:
        if "\n" in e.category or "\r" in e.category:
            raise ValueError(f"category of instance {e.id} contains a line break")
        cat = e.category.replace('"', '""')
        out.append(f'{e.id},{e.color.upper()},"{cat}",{e.region}')
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- loading
