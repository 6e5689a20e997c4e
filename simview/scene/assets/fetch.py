"""Getting the Sweet Home 3D furniture libraries onto this machine.

:func:`fetch_library` downloads Debian's ``sweethome3d-furniture`` package with ``apt-get
download`` (no root needed where the package lists exist), reads the ``.deb`` itself (an ``ar``
archive holding ``data.tar.*``; no ``dpkg``) and copies its ``.sh3f`` files into
:func:`library_dir`; or copies ``.sh3f`` files a user downloaded from the Sweet Home 3D site.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import tarfile
import tempfile
from pathlib import Path

from simview.errors import SimViewError
from simview.io import atomic_path

#: The Debian package holding the libraries.
PACKAGE = "sweethome3d-furniture"
#: Environment variable naming the assets root (default ``~/.cache/simview/assets``).
ENV_ROOT = "SIMVIEW_ASSETS"
#: Largest member of a .deb read into memory (bytes).
MAX_MEMBER = 512 * 1024 * 1024
HOW_TO_FETCH = (
    "run `simview assets fetch` (it needs `apt-get` with package lists: `apt-get update` as "
    "root), or download the .sh3f files from sweethome3d.com/freeModels.jsp and run "
    "`simview assets fetch --from DIR`"
)


def assets_root() -> Path:
    """The assets root: ``$SIMVIEW_ASSETS`` or ``~/.cache/simview/assets``."""
    env = os.environ.get(ENV_ROOT)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "simview" / "assets"


def library_dir(root: Path | None = None) -> Path:
    """Where the ``.sh3f`` files live: ``<root>/sweethome3d``."""
    return (root or assets_root()) / "sweethome3d"


def cache_dir(root: Path | None = None) -> Path:
    """Where converted models are kept: ``<root>/sweethome3d-cache``."""
    return (root or assets_root()) / "sweethome3d-cache"


def library_present(root: Path | None = None) -> bool:
    """Whether at least one ``.sh3f`` file is in :func:`library_dir`."""
    d = library_dir(root)
    return d.is_dir() and any(d.glob("*.sh3f"))


def ar_members(data: bytes) -> dict[str, bytes]:
    """The members of a Unix ``ar`` archive (a ``.deb``): name -> bytes.

    Raises:
        SimViewError: not an ar archive, or a truncated one.
    """
    if not data.startswith(b"!<arch>\n"):
        raise SimViewError("not a .deb (ar) archive")
    out: dict[str, bytes] = {}
    pos = 8
    while pos + 60 <= len(data):
        head = data[pos : pos + 60]
        if head[58:60] != b"`\n":
            raise SimViewError(f"corrupt ar header at byte {pos}")
        name = head[0:16].decode("ascii", "replace").strip().rstrip("/")
        try:
            size = int(head[48:58].decode("ascii").strip())
        except ValueError:
            raise SimViewError(f"corrupt ar member size at byte {pos}") from None
        start = pos + 60
        if start + size > len(data):
            raise SimViewError(f"ar member {name} is truncated")
        out[name] = data[start : start + size]
        pos = start + size + (size & 1)
    return out


def sh3f_from_deb(deb: Path, dest: Path) -> list[Path]:
    """Copy the ``.sh3f`` files of a ``.deb`` into ``dest``; returns them (sorted).

    Raises:
        SimViewError: the file is not a .deb, has no data archive or no .sh3f file.
    """
    members = ar_members(deb.read_bytes())
    data = next((v for k, v in members.items() if k.startswith("data.tar")), None)
    if data is None:
        raise SimViewError(f"{deb} has no data.tar member")
    _make(dest)
    written = []
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode="r:*") as tar:
            for m in tar:
                if not (m.isfile() and m.name.endswith(".sh3f")) or m.size > MAX_MEMBER:
                    continue
                src = tar.extractfile(m)
                if src is None:
                    continue
                target = dest / Path(m.name).name  # the file name only: no path from the archive
                with atomic_path(target) as tmp, open(tmp, "wb") as f:
                    shutil.copyfileobj(src, f)
                written.append(target)
    except (tarfile.TarError, EOFError, OSError) as e:
        raise SimViewError(f"cannot read the data archive of {deb}: {e}") from None
    if not written:
        raise SimViewError(f"{deb} holds no .sh3f furniture library")
    return sorted(written)


def _apt_download(workdir: Path) -> Path:
    apt = shutil.which("apt-get")
    if apt is None:
        raise SimViewError(f"apt-get is not available to download {PACKAGE}; {HOW_TO_FETCH}")
    try:
        r = subprocess.run(
            [apt, "download", PACKAGE],
            cwd=workdir,
            capture_output=True,
            text=True,
            timeout=1800,
        )
    except (OSError, subprocess.TimeoutExpired) as e:
        raise SimViewError(f"apt-get download {PACKAGE} failed: {e}; {HOW_TO_FETCH}") from None
    debs = sorted(workdir.glob(f"{PACKAGE}_*.deb"))
    if r.returncode != 0 or not debs:
        last = (r.stderr.strip().splitlines() or ["no .deb was written"])[-1]
        raise SimViewError(f"apt-get download {PACKAGE} failed ({last}); {HOW_TO_FETCH}")
    return debs[-1]


def fetch_library(from_dir: Path | None = None, root: Path | None = None) -> list[Path]:
    """Put the libraries into :func:`library_dir`; returns the ``.sh3f`` files copied.

    Args:
        from_dir: a directory of ``.sh3f`` files (or ``.deb`` files of the package) to copy
            instead of downloading.
        root: the assets root (default :func:`assets_root`).

    Raises:
        SimViewError: apt-get is missing or cannot download the package (the message says what
            to run), or ``from_dir`` holds no library.
    """
    dest = library_dir(root)
    if from_dir is not None:
        src = Path(from_dir)
        if not src.is_dir():
            raise SimViewError(f"--from {src} is not a directory of .sh3f files")
        files = sorted(src.glob("*.sh3f"))
        debs = sorted(src.glob("*.deb"))
        if not files and not debs:
            raise SimViewError(f"--from {src} holds no .sh3f (or .deb) file")
        _make(dest)
        written = []
        for f in files:
            with atomic_path(dest / f.name) as tmp:
                shutil.copyfile(f, tmp)
            written.append(dest / f.name)
        for d in debs:
            written += sh3f_from_deb(d, dest)
        return sorted(written)
    with tempfile.TemporaryDirectory(prefix="simview-assets-") as tmp:
        deb = _apt_download(Path(tmp))
        _make(dest)
        return sh3f_from_deb(deb, dest)


def _make(dest: Path) -> None:
    try:
        dest.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SimViewError(f"cannot create {dest}: {e}") from None
