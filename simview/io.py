"""File writes shared by every stage (no torch): atomic writes and output directories.

A file is written to a temporary file in the target's directory, flushed, then renamed over the
target with :func:`os.replace`, so a reader never sees a half-written file and a crash leaves the
old one intact. :func:`prepare_out_dir` is the one place an output directory is created,
checked for writing and, with ``--overwrite``, cleared of a previous run's files.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from PIL import Image

from simview.errors import SimViewError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path | str, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit rename it over ``path``.

    Write the file to the yielded path (any writer: ``torch.save``, ``np.save``, ``savefig``);
    if the block raises, the temporary file is removed and ``path`` is left as it was. The file
    gets the usual permissions (0666 less the umask), not mkstemp's 0600. ``suffix`` is the
    temporary file's extension, for writers that pick a format from it.
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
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
    """Write an image array (uint8 (H, W, 3) RGB, (H, W) grey) as PNG atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(image)).save(
            tmp, format="PNG", compress_level=compress_level
        )
    return path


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
