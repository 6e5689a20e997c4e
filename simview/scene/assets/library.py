"""A home's view of the furniture libraries: catalog, roles, models, attribution.

:class:`FurnitureLibrary` reads every library of a directory once, resolves the curated roles
(:mod:`.categories`) to the entries present, and hands out converted models (from the on-disk
cache, or converted on first use). A model that cannot be converted is left out with one warning
naming it, and another model of its role is used.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from simview.errors import SimViewError
from simview.scene.assets.attribution import Credit
from simview.scene.assets.catalog import CatalogEntry, Library, load_catalog
from simview.scene.assets.categories import GOAL_ROLES, ROLES
from simview.scene.assets.fetch import HOW_TO_FETCH, cache_dir, library_dir, library_present
from simview.scene.assets.models import ModelError, ModelMesh, model_for

log = logging.getLogger(__name__)


class FurnitureLibrary:
    """The libraries of one directory, with their roles resolved and models on demand."""

    def __init__(self, directory: Path, cache: Path) -> None:
        self.directory = directory
        self.cache = cache
        self.libraries: list[Library] = load_catalog(directory)
        if not self.libraries:
            raise SimViewError(
                f"no usable Sweet Home 3D furniture library in {directory}; {HOW_TO_FETCH}"
            )
        by_id: dict[str, CatalogEntry] = {}
        self._path: dict[str, Path] = {}
        for lib in self.libraries:
            for e in lib.entries:
                by_id.setdefault(e.id, e)
                self._path.setdefault(e.id, lib.path)
        self.by_id = by_id
        self.roles: dict[str, tuple[CatalogEntry, ...]] = {
            name: tuple(by_id[i] for i in role.ids if i in by_id) for name, role in ROLES.items()
        }
        self._models: dict[str, ModelMesh | None] = {}

    def model(self, entry: CatalogEntry) -> ModelMesh | None:
        """The converted model of an entry; None (warned once) when it cannot be converted."""
        if entry.id not in self._models:
            try:
                self._models[entry.id] = model_for(self._path[entry.id], entry, self.cache)
            except ModelError as e:
                log.warning("furniture %s (%s): %s; skipped", entry.id, entry.library, e)
                self._models[entry.id] = None
        return self._models[entry.id]

    def pick(
        self,
        role: str,
        rng: np.random.Generator,
        *,
        fits: Callable[[CatalogEntry], bool] | None = None,
        avoid: set[str] | frozenset[str] = frozenset(),
    ) -> tuple[CatalogEntry, ModelMesh] | None:
        """A random entry of a role whose model loads (one not in ``avoid`` when it can).

        Draws one number from ``rng`` per candidate tried.
        """
        cands = [e for e in self.roles.get(role, ()) if fits is None or fits(e)]
        fresh = [e for e in cands if e.id not in avoid]
        for pool in (fresh, cands):
            pool = list(pool)
            while pool:
                e = pool.pop(int(rng.integers(len(pool))))
                m = self.model(e)
                if m is not None:
                    return e, m
        return None

    def counts(self) -> dict[str, int]:
        """Models available per SimView category (entries of the mapped roles)."""
        out: dict[str, set[str]] = {}
        for name, entries in self.roles.items():
            out.setdefault(ROLES[name].category, set()).update(e.id for e in entries)
        return {k: len(v) for k, v in sorted(out.items())}

    def goal_counts(self) -> dict[str, int]:
        """Models available per goal category."""
        return {
            cat: len({e.id for r in roles for e in self.roles[r]})
            for cat, roles in GOAL_ROLES.items()
        }

    def credit(self, entry: CatalogEntry) -> Credit:
        """The attribution line of an entry."""
        return Credit(
            entry.name, entry.id, entry.creator or "unknown", entry.library, entry.license
        )


@functools.lru_cache(maxsize=4)
def _open(directory: str, cache: str, stamp: tuple[tuple[str, int, int], ...]) -> FurnitureLibrary:
    return FurnitureLibrary(Path(directory), Path(cache))


def open_library(root: Path | None = None) -> FurnitureLibrary:
    """The libraries under the assets root (kept open for the process while unchanged).

    Raises:
        SimViewError: no library is there (the message says how to fetch it).
    """
    d = library_dir(root)
    files = sorted(d.glob("*.sh3f")) if d.is_dir() else []
    if not files:
        raise SimViewError(f"no Sweet Home 3D furniture library in {d}; {HOW_TO_FETCH}")
    stamp = tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files)
    return _open(str(d), str(cache_dir(root)), stamp)


def default_furniture(root: Path | None = None) -> str:
    """``"sh3d"`` when a library is under the assets root, else ``"procedural"`` (with a warning).

    The warning is one line saying how to get the library.
    """
    if library_present(root):
        return "sh3d"
    log.warning(
        "no furniture library in %s: procedural furniture (`simview assets fetch` gets it)",
        library_dir(root),
    )
    return "procedural"
