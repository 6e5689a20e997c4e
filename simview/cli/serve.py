"""CLI for the service: ``simview serve``."""

from __future__ import annotations

import argparse
import socket
import sys
from pathlib import Path

from simview.errors import SimViewError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "serve",
        help="serve memories over HTTP: a JSON API for robots and a web page",
        description="Serve one or more memories (each a home, named by its directory or by "
        "NAME=DIR) with a JSON API under /v1 (OpenAPI docs at /docs) and a web page at /. "
        "Writing observations needs the bearer token in the token file. See docs/serve.md.",
    )
    p.add_argument("mem_dirs", nargs="+", metavar="MEM_DIR", help="memory directory (or NAME=DIR)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 = any free)")
    p.add_argument(
        "--scene",
        action="append",
        default=[],
        metavar="[NAME=]DIR",
        help="scene for navigation goals instead of the recorded one (NAME= picks the home)",
    )
    p.add_argument("--workers", type=int, default=4, help="requests computed at once (4)")
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        help="bearer token file (default ~/.cache/simview/serve-token, made on first start)",
    )
    p.add_argument("--max-upload-mb", type=float, default=20.0, help="request size limit (20)")
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    # The service's libraries (FastAPI, uvicorn, torch through the encoder) load on use only.
    import anyio.to_thread
    import uvicorn

    from simview.serve import Limits, create_app, load_homes, load_or_create_token

    if not 0 <= args.port <= 65535:
        raise SimViewError(f"--port must be 0..65535, got {args.port}")
    if args.workers < 1:
        raise SimViewError(f"--workers must be >= 1, got {args.workers}")
    if not 0 < args.max_upload_mb <= 4096:
        raise SimViewError(f"--max-upload-mb must be in (0, 4096], got {args.max_upload_mb}")
    scenes: dict[str, Path] = {}
    for s in args.scene:
        name, sep, d = s.partition("=")
        key, path = (name, d) if sep and "/" not in name else ("*", s)
        if not Path(path).expanduser().exists():
            raise SimViewError(f"--scene {path} does not exist")
        scenes[key] = Path(path).expanduser().resolve()
    token, token_file = load_or_create_token(args.token_file)
    homes = load_homes(args.mem_dirs, scenes=scenes)
    app = create_app(
        homes, token=token, limits=Limits(max_upload_bytes=int(args.max_upload_mb * 1024 * 1024))
    )
    sock = _bind(args.host, args.port)
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    for h in homes.values():
        if h.goal_note:
            print(f"simview serve: note: {h.name}: {h.goal_note}", file=sys.stderr)
    print(f"simview serve: http://{shown}:{port}/ homes: {', '.join(homes)}", flush=True)
    print(f"simview serve: token file {token_file}", flush=True)

    workers = args.workers

    async def limit_threads() -> None:
        anyio.to_thread.current_default_thread_limiter().total_tokens = workers

    config = uvicorn.Config(app, log_level="warning", access_log=False)
    server = uvicorn.Server(config)
    app.router.on_startup.append(limit_threads)
    server.run(sockets=[sock])
    return 0


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise SimViewError(f"cannot listen on {host}:{port}: {e.strerror}") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock
