"""Crediting the library models a scene uses: :class:`Credit` and ``ATTRIBUTION.txt``."""

from __future__ import annotations

from dataclasses import dataclass

#: The file beside a scene's files that credits the models it uses.
ATTRIBUTION_FILE = "ATTRIBUTION.txt"


@dataclass(frozen=True)
class Credit:
    """One model used in a home.

    Attributes:
        name: the model's catalog name.
        id: its catalog id.
        creator: its author.
        library: the library (file stem) it comes from.
        license: the library's license.
    """

    name: str
    id: str
    creator: str
    library: str
    license: str


def attribution_text(credits: list[Credit]) -> str:
    """``ATTRIBUTION.txt``: a header, then one line per model (sorted by id, each once)."""
    lines = [
        "Furniture models from the Sweet Home 3D libraries (Debian package sweethome3d-furniture).",
        "model | catalog id | creator | library | license",
        "",
    ]
    for c in sorted(set(credits), key=lambda c: c.id):
        lines.append(f"{c.name} | {c.id} | {c.creator} | {c.library} | {c.license}")
    return "\n".join(lines) + "\n"
