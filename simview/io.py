"""File writes shared by every stage (no torch): atomic writes and output directories.

A file is written to a temporary file in the target's directory, flushed, then renamed over the
target with :func:`os.replace`, so a reader never sees a half-written file and a crash leaves the
old one intact. :func:`prepare_out_dir` is the one place an output directory is created in
place, checked for writing and, with ``--overwrite``, cleared of a previous run's files.

Whole output directories (observations, queries, memories, episodes) are staged instead:
:func:`staged_dir` yields a temporary directory beside ``--out`` (``.NAME.tmp-PID-RANDOM``) and
renames it over ``--out`` only when complete, so a kill or an error at any moment leaves the old
output or the new one. :func:`output_lock` stops two runs from writing one output. Temporary
names carry the writer's pid; :func:`remove_stale_temps` removes those of dead processes.
"""

from __future__ import annotations

import fnmatch
import json
import logging
import os
import re
import secrets
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType

import numpy as np
from PIL import Image

from simview.errors import SimViewError

log = logging.getLogger(__name__)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it exists, run by another user
    except OverflowError:
        return False
    return True


#: The part after ``.NAME.`` of a temporary name: mkstemp's 8 random characters, or 8 hex digits.
_TEMP_NAME = re.compile(r"(\d+)\.[a-z0-9_]{8}(?:\.\w+)?|(?:tmp|old)-(\d+)-[0-9a-f]{8}")


def _temp_pid(name: str, target: str) -> int | None:
    """The pid in a temporary name of ``target``, or None when ``name`` is not one.

    Temporary names: ``.T.<pid>.<rand><suffix>``, ``.T.tmp-<pid>-<rand>``, ``.T.old-<pid>-<rand>``.
    """
    prefix = f".{target}."
    if not name.startswith(prefix):
        return None
    m = re.fullmatch(r"(?:(\d+)\.[^.]+\..+|(?:tmp|old)-(\d+)-[0-9a-f]+)", name[len(prefix) :])
    if m is None:
        return None
    return int(m[1] or m[2])


def remove_stale_temps(target: Path | str) -> list[Path]:
    """Remove the temporary siblings of ``target`` left by processes that are no longer alive.

    Only names this module makes are touched: ``.NAME.<pid>.<rand>.<suffix>`` (files of
    :func:`atomic_path`) and ``.NAME.tmp-<pid>-<rand>`` (directories of :func:`staged_dir`).
    ``.NAME.old-<pid>-<rand>`` (a complete old output set aside during a swap) is left to
    :func:`recover_swap`, which puts it back when ``NAME`` is missing.

    Returns:
        The paths removed.
    """
    target = Path(target)
    parent = target.parent
    removed: list[Path] = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for e in entries:
        pid = _temp_pid(e.name, target.name)
        if pid is None or e.name.startswith(f".{target.name}.old-") or pid_alive(pid):
            continue
        p = Path(e.path)
        try:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError:
            continue
        log.info("removed %s, left by a run (pid %d) that is no longer alive", p, pid)
        removed.append(p)
    return removed


@contextmanager
def atomic_path(
    path: Path | str, suffix: str = ".tmp", *, clean_stale: bool = True
) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit rename it over ``path``.

    Write the file to the yielded path (any writer: ``torch.save``, ``np.save``, ``savefig``);
    if the block raises, the temporary file is removed and ``path`` is left as it was. The file
    gets the usual permissions (0666 less the umask), not mkstemp's 0600. ``suffix`` is the
    temporary file's extension, for writers that pick a format from it. The temporary name is
    ``.NAME.<pid>.<random><suffix>``; with ``clean_stale`` those of dead processes are removed
    first (:func:`remove_stale_temps`; off for the many crops written into a staged directory).
    """
    path = Path(path)
    if clean_stale:
        remove_stale_temps(path)
    fd, name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=suffix
    )
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: Path | str, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def write_json(path: str | os.PathLike[str], obj: object, *, indent: int = 2) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically; returns the path."""
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        json.dump(obj, f, indent=indent)
    return path


def write_png(path: str | os.PathLike[str], image: np.ndarray, compress_level: int = 1) -> Path:
    """Write an image array (uint8 (H, W, 3) RGB, (H, W) grey) as PNG atomically.

    Stale temporaries are not looked for (a crops folder holds thousands of files): PNGs are
    written into staged directories, which are removed whole when their run dies.
    """
    path = Path(path)
    with atomic_path(path, clean_stale=False) as tmp:
        Image.fromarray(np.ascontiguousarray(image)).save(
            tmp, format="PNG", compress_level=compress_level
        )
    return path


def resolve_paths(paths: Sequence[str | os.PathLike[str]]) -> list[str]:
    """``os.path.realpath`` of many paths (``Path.resolve()`` bar symlink loops), folders once.

    A table of 26,000 crops in one folder costs one ``lstat`` a crop instead of one per path
    component: each path's folder is resolved once and cached, and only a leaf that is itself a
    symbolic link (or is ``.`` / ``..``, or does not exist) is resolved in full.
    """
    folders: dict[str, str] = {}
    out = []
    for p in paths:
        s = os.fspath(p)
        head, leaf = os.path.split(s)
        if leaf in ("", ".", ".."):
            out.append(os.path.realpath(s))
            continue
        real = folders.get(head)
        if real is None:
            real = folders[head] = os.path.realpath(head or ".")
        cand = os.path.join(real, leaf)
        try:
            plain = not stat.S_ISLNK(os.lstat(cand).st_mode)
        except OSError:  # missing: realpath decides (as Path.resolve does)
            plain = False
        out.append(cand if plain else os.path.realpath(cand))
    return out


def prepare_out_dir(
    out: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    owned: Sequence[str] = (),
    marker: str | None = None,
    reuse: bool = False,
    what: str = "output directory",
) -> Path:
    """Create a run's output directory and check that it can be written; the one place that does.

    Args:
        out: the directory (``--out``); created with its parents.
        overwrite: accept a directory that is not empty; the files matching ``owned`` are
            removed first.
        owned: glob patterns (relative to ``out``) of the files a run writes, in the order they
            are removed (put tables first, so no table outlives its crops).
        marker: with ``overwrite``, a non-empty directory must hold this file (it is one of
            this run's directories), else it is refused.
        reuse: a non-empty directory is used as it is (a run that resumes in place).
        what: the directory's name in error messages.

    Returns:
        The directory as a :class:`~pathlib.Path`.

    Raises:
        SimViewError: empty path, not a directory, not writable, or not empty without
            ``overwrite`` (or ``reuse``).
    """
    if str(out).strip() == "":
        raise SimViewError(f"{what} is empty; pass --out DIR")
    d = Path(out)
    if d.exists() and not d.is_dir():
        raise SimViewError(f"{what} {d} exists and is not a directory; choose another --out")
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=d, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise SimViewError(
            f"cannot write to {what} {d}: {e.strerror}; choose a writable --out"
        ) from None
    if reuse or not any(d.iterdir()):
        return d
    if not overwrite:
        raise SimViewError(f"{what} {d} is not empty; pass --overwrite or choose another --out")
    if marker is not None and not (d / marker).is_file():
        raise SimViewError(f"{what} {d} holds no {marker}; refusing to overwrite it")
    for pattern in owned:
        for f in sorted(d.glob(pattern)):
            if f.is_file():
                f.unlink()
    return d


# ------------------------------------------------------------------- locks and staged outputs

#: Lock files this process holds, with their nesting depth (a writer may lock what it calls).
_HELD: dict[Path, int] = {}


def lock_path(target: Path | str) -> Path:
    """The lock file of an output: ``.NAME.lock`` beside it."""
    t = Path(target).expanduser().absolute()
    return t.parent / f".{t.name}.lock"


class OutputLock:
    """A lock on one output path: the file ``.NAME.lock`` beside it, holding the writer's pid.

    It is taken by an atomic create (``O_CREAT | O_EXCL``); a lock file whose pid is no longer
    alive is stale and taken over. The same process may take a lock it holds again (nested).
    Use it as a context manager, or :meth:`acquire` / :meth:`release`.

    Raises:
        SimViewError: (on acquiring) another live process holds the lock, or the directory
            cannot be written.
    """

    def __init__(self, target: Path | str, what: str = "output") -> None:
        self.target = Path(target)
        self.path = lock_path(target)
        self.what = what
        self.held = False

    def acquire(self) -> OutputLock:
        """Take the lock (see the class docstring)."""
        if self.held:
            return self
        if self.path in _HELD:
            _HELD[self.path] += 1
            self.held = True
            return self
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SimViewError(
                f"cannot create the directory of {self.what} {self.target}: {e.strerror}; "
                "choose a writable --out"
            ) from None
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self._take_over_stale():
                    continue
                raise SimViewError(
                    f"{self.what} {self.target} is being written by another simview run "
                    f"(pid {self._owner()}); wait for it, or remove {self.path} if no run is"
                ) from None
            except OSError as e:
                raise SimViewError(
                    f"cannot write beside {self.what} {self.target}: {e.strerror}; "
                    "choose a writable --out"
                ) from None
            with os.fdopen(fd, "w") as f:
                f.write(f"{os.getpid()}\n")
            _HELD[self.path] = 1
            self.held = True
            return self
        raise SimViewError(f"cannot take the lock {self.path}; remove it if no run is writing")

    def release(self) -> None:
        """Give the lock back (the file is removed when the outermost holder releases)."""
        if not self.held:
            return
        self.held = False
        _HELD[self.path] -= 1
        if _HELD[self.path] == 0:
            del _HELD[self.path]
            self.path.unlink(missing_ok=True)

    def _owner(self) -> int | None:
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def _take_over_stale(self) -> bool:
        """Remove the lock file when its writer is dead; True when removed (or gone)."""
        pid = self._owner()
        if pid is None:
            try:  # empty: a writer between create and write, or one killed right there
                age = os.path.getmtime(self.path)
            except FileNotFoundError:
                return True
            if time.time() - age < 10:
                return False
        elif pid_alive(pid):
            return False
        log.warning("%s: taking over a stale lock of a dead run (pid %s)", self.path, pid)
        self.path.unlink(missing_ok=True)
        return True

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()


def output_lock(target: Path | str, what: str = "output") -> OutputLock:
    """Lock the output ``target`` for the block (see :class:`OutputLock`)."""
    return OutputLock(target, what)


def recover_swap(out: Path | str, marker: str) -> None:
    """Undo an interrupted swap of :func:`staged_dir`.

    Puts back ``.NAME.old-*`` of a dead run when ``out`` is missing (a complete old output holds
    ``marker``), and removes such set-aside copies once ``out`` exists.
    """
    out = Path(out)
    parent = out.parent
    if not parent.is_dir():
        return
    olds = []
    for p in parent.glob(f".{out.name}.old-*"):
        pid = _temp_pid(p.name, out.name)
        if pid is not None and not pid_alive(pid) and (p / marker).is_file():
            olds.append(p)
    olds.sort(key=lambda p: p.stat().st_mtime)
    if not out.exists() and olds:
        log.warning("%s: restoring the output left at %s by an interrupted save", out, olds[-1])
        os.rename(olds[-1], out)
        olds = olds[:-1]
    if out.exists():
        for p in olds:
            shutil.rmtree(p, ignore_errors=True)


def check_output(
    out: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    marker: str | None = None,
    owned: Sequence[str] = (),
    what: str = "output directory",
) -> Path:
    """Check, without creating it, that a staged output directory may be written.

    The parent is created and probed for writing. An existing ``out`` must be a directory;
    when not empty it needs ``overwrite``, and then it must be one of this kind of output:
    it holds ``marker``, or every entry in it matches one of the ``owned`` name patterns
    (a run of an older SimView that died mid-way). Nothing else is ever replaced.

    Returns:
        ``out`` as an absolute path.

    Raises:
        SimViewError: one line naming the problem.
    """
    if str(out).strip() == "":
        raise SimViewError(f"{what} is empty; pass --out DIR")
    d = Path(out).expanduser().absolute()
    if d.exists() and not d.is_dir():
        raise SimViewError(f"{what} {d} exists and is not a directory; choose another --out")
    try:
        d.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=d.parent, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise SimViewError(
            f"cannot write beside {what} {d}: {e.strerror}; choose a writable --out"
        ) from None
    if d.is_dir():
        entries = [e.name for e in os.scandir(d)]
        if entries and not overwrite:
            raise SimViewError(f"{what} {d} is not empty; pass --overwrite or choose another --out")
        if entries and not (marker is not None and (d / marker).exists()):
            foreign = [n for n in entries if not any(fnmatch.fnmatch(n, p) for p in owned)]
            if foreign:
                raise SimViewError(
                    f"{what} {d} holds {foreign[0]!r}, which no simview run of this kind "
                    "writes; refusing to overwrite it: choose another --out"
                )
    return d


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class StagedDir:
    """An output directory written beside its target and renamed in when complete.

    :meth:`open` (or ``with``) takes the output's lock, removes stale temporaries of dead
    runs, checks ``out`` (:func:`check_output`) and creates ``.NAME.tmp-PID-RANDOM`` beside it
    (:attr:`tmp`, where everything is written). :meth:`commit` fsyncs it and swaps it in: the old
    output is renamed aside (``.NAME.old-PID-RANDOM``), the new one renamed in, the old one
    removed; a crash between the renames leaves the complete old output aside, which
    :func:`recover_swap` puts back. :meth:`abort` removes the temporary directory. As a context
    manager it commits on a clean exit and aborts on an exception.

    Args:
        out: the output directory (``--out``).
        overwrite: replace an existing non-empty output (see :func:`check_output`).
        marker: the file whose presence makes a directory a complete output of this kind.
        owned: name patterns of the entries such an output holds.
        what: the directory's name in messages.
    """

    def __init__(
        self,
        out: str | os.PathLike[str],
        *,
        overwrite: bool = False,
        marker: str,
        owned: Sequence[str] = (),
        what: str = "output directory",
    ) -> None:
        self.out = Path(out).expanduser().absolute()
        self.overwrite = overwrite
        self.marker = marker
        self.owned = owned
        self.what = what
        self.lock = OutputLock(self.out, what)
        self.tmp = self.out.parent / f".{self.out.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"
        self.done = False

    def open(self) -> StagedDir:
        """Check, lock, clean and create the temporary directory; returns ``self``."""
        self._check()
        self.lock.acquire()
        try:
            recover_swap(self.out, self.marker)
            remove_stale_temps(self.out)
            self._check()
            self.tmp.mkdir()
        except BaseException:
            self.lock.release()
            raise
        return self

    def _check(self) -> None:
        check_output(
            self.out,
            overwrite=self.overwrite,
            marker=self.marker,
            owned=self.owned,
            what=self.what,
        )

    def commit(self) -> Path:
        """Swap the complete temporary directory in; returns the output path."""
        try:
            _fsync_dir(self.tmp)
            old = None
            if self.out.exists():
                old = self.out.parent / f".{self.out.name}.old-{os.getpid()}-{secrets.token_hex(4)}"
                os.rename(self.out, old)
            try:
                os.rename(self.tmp, self.out)
            except BaseException:
                if old is not None and not self.out.exists():
                    os.rename(old, self.out)
                raise
            _fsync_dir(self.out.parent)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
            self.done = True
        except OSError as e:
            raise SimViewError(f"cannot write {self.what} {self.out}: {e.strerror}") from None
        finally:
            self.abort()
        return self.out

    def abort(self) -> None:
        """Remove the temporary directory (if still there) and release the lock."""
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.lock.release()

    def __enter__(self) -> Path:
        return self.open().tmp

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def staged_dir(
    out: str | os.PathLike[str],
    *,
    overwrite: bool = False,
    marker: str,
    owned: Sequence[str] = (),
    what: str = "output directory",
) -> StagedDir:
    """Stage an output directory: write into the yielded path (see :class:`StagedDir`)."""
    return StagedDir(out, overwrite=overwrite, marker=marker, owned=owned, what=what)
