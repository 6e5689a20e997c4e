"""The homes a service answers for: one memory each, its encoder loaded once.

A :class:`Home` holds a :class:`Snapshot` (a complete memory and its obs_id index) that readers
take once per request. Appending builds a complete new memory beside it, saves it atomically
(:meth:`simview.memory.store.Memory.save`) and only then swaps the snapshot, under the home's
write lock: a reader sees the old memory or the new one, never a mix.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from simview.errors import SimViewError
from simview.memory.query import memory_encoder
from simview.memory.store import Memory
from simview.nav.locate import GoalCache, load_goal_context, memory_free_space_dir
from simview.observe.freespace import FreeSpace

if TYPE_CHECKING:
    from simview.models import Encoder

#: Characters allowed in a home's name (it is part of URLs).
_NAME_OK = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


class NotFound(SimViewError):
    """A home, instance or observation the request names does not exist (HTTP 404)."""


@dataclass(frozen=True)
class Snapshot:
    """A complete memory and what is derived from it, swapped as one.

    Attributes:
        memory: the memory.
        row_of_obs: obs_id → row of the memory's arrays.
    """

    memory: Memory
    row_of_obs: Mapping[int, int]

    @classmethod
    def of(cls, memory: Memory) -> Snapshot:
        """The snapshot of a memory."""
        return cls(memory, {int(o): k for k, o in enumerate(memory.obs_id.tolist())})

    def rows_of(self, instance_id: int) -> np.ndarray:
        """Rows of an instance's observations (the memory is sorted by instance id)."""
        ids = self.memory.instance_id
        lo, hi = np.searchsorted(ids, [instance_id, instance_id + 1])
        return np.arange(lo, hi)


class Home:
    """One memory served under a name.

    Attributes:
        name: the home's name in URLs.
        mem_dir: the memory directory (rewritten atomically on append).
        encoder: the memory's encoder, built once.
        goals: navigation goals of its instances (cached).
        free_space: the free-space map recorded with the memory, None when absent.
        goal_note: why goals are not placed ("" when they are).
        write_lock: held while observations are appended.
    """

    def __init__(
        self,
        name: str,
        mem_dir: Path,
        memory: Memory,
        encoder: Encoder,
        goals: GoalCache,
        free_space: FreeSpace | None,
        goal_note: str = "",
    ) -> None:
        self.name = name
        self.mem_dir = mem_dir
        self.encoder = encoder
        self.goals = goals
        self.free_space = free_space
        self.goal_note = goal_note
        self.write_lock = threading.Lock()
        self._snapshot = Snapshot.of(memory)

    @property
    def snapshot(self) -> Snapshot:
        """The current memory (take it once per request)."""
        return self._snapshot

    @property
    def uploads_dir(self) -> Path:
        """Where pushed observation directories are kept (the memory's crops point there)."""
        return self.mem_dir.parent / f"{self.mem_dir.name}-observations"

    def swap(self, memory: Memory) -> Snapshot:
        """Make a complete new memory the current one (call with :attr:`write_lock` held)."""
        snap = Snapshot.of(memory)
        self._snapshot = snap
        return snap


class Homes(Mapping[str, Home]):
    """The served homes by name, in the order given."""

    def __init__(self, homes: Sequence[Home]) -> None:
        self._homes = {h.name: h for h in homes}
        if len(self._homes) != len(homes):
            raise SimViewError("two homes have the same name")

    def __getitem__(self, name: str) -> Home:
        return self._homes[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._homes)

    def __len__(self) -> int:
        return len(self._homes)

    def get_home(self, name: str) -> Home:
        """The home of that name.

        Raises:
            NotFound: naming the homes there are.
        """
        home = self._homes.get(name)
        if home is None:
            raise NotFound(f"no home named {name!r}; homes: {', '.join(self._homes) or 'none'}")
        return home


def name_homes(args: Sequence[str]) -> list[tuple[str, Path]]:
    """Name each memory directory (``DIR`` or ``NAME=DIR``).

    A home is named by its directory; when two share a directory name, parent directories are
    added (``home-0-effnet-lite0``) until the names differ.

    Raises:
        SimViewError: a bad name, the same directory twice, or names that cannot be told apart.
    """
    given: list[tuple[str | None, Path]] = []
    for a in args:
        name, sep, d = a.partition("=")
        if sep and name and "/" not in name:
            given.append((name, Path(d).expanduser().resolve()))
        else:
            given.append((None, Path(a).expanduser().resolve()))
    dirs = [d for _, d in given]
    if len(set(dirs)) != len(dirs):
        raise SimViewError("the same memory directory is given twice")
    depth = 1
    while True:
        names = [n or _dir_name(d, depth) for n, d in given]
        if len(set(names)) == len(names):
            break
        if depth > max(len(d.parts) for d in dirs):
            raise SimViewError(f"homes cannot be told apart by name ({', '.join(names)}); "
                               "name them with NAME=DIR")  # fmt: skip
        depth += 1
    for n in names:
        if not _NAME_OK.match(n):
            raise SimViewError(
                f"home name {n!r} may hold only letters, digits, '.', '_' and '-'; "
                "name it with NAME=DIR"
            )
    return list(zip(names, dirs, strict=True))


def _dir_name(d: Path, depth: int) -> str:
    parts = [p for p in reversed(d.parts) if p not in ("/", "")][:depth]
    return re.sub(r"[^A-Za-z0-9._-]", "-", "-".join(parts))


def load_home(name: str, mem_dir: Path, *, scene_dir: Path | None = None) -> Home:
    """Load a memory, build its encoder and load what its navigation goals need.

    Raises:
        SimViewError: not a memory, or its encoder cannot be built.
    """
    memory = Memory.load(mem_dir)
    encoder = memory_encoder(memory)
    ctx, note = load_goal_context(memory, scene_dir)
    fs_dir = memory_free_space_dir(memory)
    free_space = FreeSpace.load(fs_dir) if fs_dir is not None else None
    if ctx is not None:
        free_space = ctx.free_space
    return Home(name, mem_dir, memory, encoder, GoalCache(ctx), free_space, note)


def load_homes(dirs: Sequence[str], *, scenes: Mapping[str, Path] | None = None) -> Homes:
    """Load every memory (``DIR`` or ``NAME=DIR``), named by :func:`name_homes`.

    Args:
        dirs: memory directories.
        scenes: scene directories to use instead of the recorded ones, by home name
            (``"*"``: every home).
    """
    scenes = scenes or {}
    homes = []
    for name, d in name_homes(dirs):
        homes.append(load_home(name, d, scene_dir=scenes.get(name, scenes.get("*"))))
    unknown = set(scenes) - {h.name for h in homes} - {"*"}
    if unknown:
        raise SimViewError(f"--scene names no home: {', '.join(sorted(unknown))}")
    return Homes(homes)
