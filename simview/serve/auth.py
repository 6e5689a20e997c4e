"""The bearer token that guards the service's write endpoints.

The token lives in a file readable only by its owner (mode 0600): generated on first start
(``~/.cache/simview/serve-token`` unless ``--token-file`` names another), read on later starts.
A token file that others can read is refused.
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

from simview.errors import SimViewError

#: Where ``simview serve`` keeps its token unless told otherwise.
DEFAULT_TOKEN_FILE = Path.home() / ".cache" / "simview" / "serve-token"

#: Shortest token accepted from a file.
MIN_TOKEN_CHARS = 16


def load_or_create_token(path: Path | str | None = None) -> tuple[str, Path]:
    """Read the token file, or create it with a new random token (mode 0600).

    Args:
        path: the token file (default :data:`DEFAULT_TOKEN_FILE`).

    Returns:
        (token, the file's absolute path).

    Raises:
        SimViewError: the file is not a regular file, others may read it, or it holds no
            usable token.
    """
    p = Path(path).expanduser().absolute() if path is not None else DEFAULT_TOKEN_FILE
    if not p.exists():
        p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        token = secrets.token_urlsafe(32)
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:
            return load_or_create_token(p)  # another start made it first: read theirs
        except OSError as e:
            raise SimViewError(f"cannot create the token file {p}: {e.strerror}") from None
        with os.fdopen(fd, "w") as f:
            f.write(token + "\n")
        return token, p
    st = p.stat()
    if not stat.S_ISREG(st.st_mode):
        raise SimViewError(f"token file {p} is not a regular file")
    if st.st_mode & 0o077:
        raise SimViewError(
            f"token file {p} can be read by others (mode {stat.S_IMODE(st.st_mode):o}); "
            f"run: chmod 600 {p}"
        )
    token = p.read_text(errors="replace").strip()
    if len(token) < MIN_TOKEN_CHARS or any(c.isspace() for c in token):
        raise SimViewError(
            f"token file {p} holds no usable token (one line of at least {MIN_TOKEN_CHARS} "
            "characters without spaces); remove it to have a new one generated"
        )
    return token, p


def bearer_problem(authorization: str | None, token: str) -> tuple[int, str] | None:
    """Why an ``Authorization`` header does not carry ``token``: (status, message), or None."""
    if not authorization:
        return 401, "this endpoint needs the service's token: send 'Authorization: Bearer TOKEN'"
    scheme, _, given = authorization.partition(" ")
    if scheme.lower() != "bearer" or not given.strip():
        return 401, "the Authorization header must be 'Bearer TOKEN'"
    if not hmac.compare_digest(given.strip().encode(), token.encode()):
        return 403, "wrong token"
    return None
