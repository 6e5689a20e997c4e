"""Atomic file writes shared by every stage (no torch).

A file is written to a temporary file in the target's directory, flushed, then renamed over the
target with :func:`os.replace`, so a reader never sees a half-written file and a crash leaves the
old one intact.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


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
