"""The FastAPI application: thin routes over the library (docs/serve.md).

Each route parses the request, calls one function of :mod:`.answers`, :mod:`.pictures` or
:mod:`.uploads` (in a worker thread when it computes) and returns its result; a
:class:`~simview.errors.SimViewError` becomes a 4xx ``{"error": "..."}``.
"""

from __future__ import annotations

import base64
import binascii
import json
import re
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException

from simview import __version__
from simview.errors import SimViewError
from simview.serve import answers, pictures, uploads
from simview.serve.auth import bearer_problem
from simview.serve.homes import Homes, NotFound
from simview.serve.limits import BodyLimit, Limits

if TYPE_CHECKING:
    from simview.verify.keypoints import Matcher

#: The web page's files (served at / and /static/...).
STATIC_DIR = Path(__file__).parent / "static"

_PNG = "image/png"
_CROP_NAME = re.compile(r"^(\d{1,18})\.png$")


class ApiError(Exception):
    """A request the service refuses: HTTP ``status`` with ``{"error": message}``."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


def create_app(homes: Homes, *, token: str, limits: Limits | None = None) -> FastAPI:
    """The service over loaded homes.

    Args:
        homes: the served homes (:func:`simview.serve.homes.load_homes`).
        token: the bearer token write endpoints require.
        limits: request limits (default :class:`Limits`).
    """
    lim = limits or Limits()
    # FastAPIOffline serves the /docs page's Swagger UI files itself (no CDN: works offline)
    app = FastAPIOffline(
        title="SimView",
        version=__version__,
        description="Find the exact object instance a photo shows, and where it is.",
    )
    app.add_middleware(BodyLimit, limit=lim.max_upload_bytes)
    _handlers(app)
    verifier = _Verifier()

    def home_of(name: str) -> Any:
        return homes.get_home(name)

    def need_token(request: Request) -> None:
        problem = bearer_problem(request.headers.get("authorization"), token)
        if problem is not None:
            raise ApiError(*problem)

    @app.get("/v1/health")
    def health() -> dict[str, Any]:
        return {"status": "ok", "version": __version__, "homes": list(homes)}

    @app.get("/v1/homes")
    def list_homes() -> dict[str, Any]:
        return {"homes": [answers.home_json(h) for h in homes.values()]}

    @app.post("/v1/homes/{home}/query")
    async def query(home: str, request: Request) -> dict[str, Any]:
        h = home_of(home)
        image, top_k, verify, crop, box = await _query_input(request)
        matcher = verifier.matcher() if verify else None
        config = verifier.config() if verify else None
        return await run_in_threadpool(
            answers.query_home, h, image, top_k=top_k, limits=lim, verify=config,
            matcher=matcher, crop=crop, box=box,
        )  # fmt: skip

    @app.get("/v1/homes/{home}/instances")
    def instances(home: str) -> dict[str, Any]:
        return answers.instances_json(home_of(home).snapshot)

    @app.get("/v1/homes/{home}/instances/{instance_id}")
    def instance(home: str, instance_id: str) -> dict[str, Any]:
        h = home_of(home)
        return answers.instance_detail_json(h.name, h.snapshot, _int_id(instance_id, "instance"))

    @app.get("/v1/homes/{home}/crops/{name}", response_class=Response)
    def crop(home: str, name: str) -> Response:
        h = home_of(home)
        m = _CROP_NAME.match(name)
        if m is None:
            raise ApiError(404, f"no crop {name!r}: crops are named OBS_ID.png")
        return Response(pictures.crop_png(h, int(m.group(1))), media_type=_PNG)

    @app.get("/v1/homes/{home}/map.png", response_class=Response)
    def map_image(home: str, highlight: str | None = None) -> Response:
        h = home_of(home)
        iid = None if highlight in (None, "") else _int_id(highlight, "instance")
        return Response(pictures.map_png(h, iid), media_type=_PNG)

    @app.post("/v1/homes/{home}/observations")
    async def observations(home: str, request: Request) -> dict[str, Any]:
        need_token(request)
        h = home_of(home)
        body = await request.body()
        kind = request.headers.get("content-type", "")
        added, total = await run_in_threadpool(uploads.push, h, body, kind, lim)
        return {"added": added, "vectors": total}

    if STATIC_DIR.is_dir():
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False, response_class=Response)
    def page() -> Response:
        index = STATIC_DIR / "index.html"
        if not index.is_file():
            return JSONResponse({"service": "simview", "api": "/v1", "docs": "/docs"})
        return FileResponse(index, media_type="text/html")

    return app


def _int_id(text: str, what: str) -> int:
    if not re.fullmatch(r"-?\d{1,18}", text):
        raise ApiError(400, f"{what} id must be a whole number, got {text[:40]!r}")
    return int(text)


async def _query_input(
    request: Request,
) -> tuple[bytes, int, bool, str, tuple[int, int, int, int] | None]:
    """(image bytes, top_k, verify, crop, box) of a multipart or JSON query."""
    kind = request.headers.get("content-type", "")
    if kind.startswith("application/json"):
        try:
            body = json.loads(await request.body())
        except (ValueError, UnicodeDecodeError):
            raise ApiError(400, "the request body is not valid JSON") from None
        if not isinstance(body, dict) or not isinstance(body.get("image_base64"), str):
            raise ApiError(400, 'a JSON query needs {"image_base64": "..."}')
        try:
            image = base64.b64decode(body["image_base64"], validate=True)
        except (binascii.Error, ValueError):
            raise ApiError(400, "image_base64 is not valid base64") from None
        crop, box = _crop(body.get("crop"), body.get("box"))
        return image, _top_k(body.get("top_k", 5)), _flag(body.get("verify", False)), crop, box
    if kind.startswith("multipart/form-data"):
        try:
            form = await request.form()
        except Exception as e:  # python-multipart's parse errors have no common base
            raise ApiError(400, f"the multipart body cannot be parsed ({e})") from None
        upload = form.get("image")
        if upload is None or isinstance(upload, str):
            raise ApiError(400, "the multipart body needs a file field named 'image'")
        image = await upload.read()
        q = request.query_params
        crop, box = _crop(q.get("crop"), q.get("box"))
        return image, _top_k(q.get("top_k", 5)), _flag(q.get("verify", False)), crop, box
    raise ApiError(
        415, "send the image as multipart/form-data (field 'image') or as JSON with image_base64"
    )


def _crop(crop: object, box: object) -> tuple[str, tuple[int, int, int, int] | None]:
    """``crop`` (auto | full | given; default auto, given with a box) and ``box`` "x0,y0,x1,y1"."""
    b = None
    if box is not None:
        text = ",".join(str(v) for v in box) if isinstance(box, list) else str(box)
        if not re.fullmatch(r"\s*-?\d{1,6}(\s*,\s*-?\d{1,6}){3}\s*", text):
            raise ApiError(400, f"box must be x0,y0,x1,y1 in pixels, got {text[:40]!r}")
        x0, y0, x1, y1 = (int(v) for v in text.split(","))
        b = (x0, y0, x1, y1)
    mode = str(crop) if crop is not None else ("given" if b is not None else "auto")
    if mode not in ("auto", "full", "given"):
        raise ApiError(400, f"crop must be auto, full or given, got {mode[:40]!r}")
    if (mode == "given") != (b is not None):
        raise ApiError(400, "a box goes with crop=given, and crop=given needs a box")
    return mode, b


def _top_k(value: object) -> int:
    if isinstance(value, bool) or not re.fullmatch(r"\d{1,4}", str(value)):
        raise ApiError(400, f"top_k must be a whole number, got {str(value)[:40]!r}")
    return int(str(value))


def _flag(value: object) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).lower()
    if text in ("1", "true", "yes"):
        return True
    if text in ("0", "false", "no", ""):
        return False
    raise ApiError(400, f"verify must be true or false, got {text[:40]!r}")


class _Verifier:
    """The keypoint matcher for ``verify`` queries, built on first use (an optional extra)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._matcher: Matcher | None = None

    def matcher(self) -> Matcher:
        # Keypoint verification needs the optional extra (torch + LightGlue): imported on use.
        from simview.verify.keypoints import KeypointConfig, KeypointMatcher

        with self._lock:
            if self._matcher is None:
                self._matcher = KeypointMatcher(KeypointConfig())
            return self._matcher

    def config(self) -> Any:
        from simview.verify.rerank import VerifyConfig

        return VerifyConfig()


def _handlers(app: FastAPI) -> None:
    def error(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status)

    @app.exception_handler(ApiError)
    async def api_error(request: Request, exc: ApiError) -> JSONResponse:
        return error(exc.status, exc.message)

    @app.exception_handler(NotFound)
    async def not_found(request: Request, exc: NotFound) -> JSONResponse:
        return error(404, str(exc))

    @app.exception_handler(uploads.Conflict)
    async def conflict(request: Request, exc: uploads.Conflict) -> JSONResponse:
        return error(409, str(exc))

    @app.exception_handler(SimViewError)
    async def bad_input(request: Request, exc: SimViewError) -> JSONResponse:
        return error(400, str(exc))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return error(exc.status_code, str(exc.detail))

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        first = exc.errors()[0] if exc.errors() else {}
        where = ".".join(str(x) for x in first.get("loc", ()))
        return error(422, f"{where}: {first.get('msg', 'invalid request')}")
