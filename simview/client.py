"""A small Python client for the SimView service (``simview serve``), for robots and scripts.

>>> c = Client("http://127.0.0.1:8000", token=open(token_file).read().strip())
>>> a = c.query("photo.jpg", home="home-0")
>>> a.instance_id, a.goal
>>> c.push("home-0", "new_observations/")

Errors the service reports (4xx ``{"error": ...}``) and connection failures raise
:class:`~simview.errors.SimViewError` with the service's message. Imports only httpx and
:mod:`simview.errors`.
"""

from __future__ import annotations

import io
import os
import tarfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

from simview.errors import SimViewError

Vec3 = tuple[float, float, float]


def _vec(v: Any) -> Vec3 | None:
    return None if v is None else (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class Ranked:
    """One ranked instance of an answer.

    Attributes:
        instance_id: instance id.
        category: its category.
        score: its score (max cosine; score' when verified).
        obs_id: obs_id of its best-matching stored crop.
        crop_url: URL path of that crop on the service.
        position: (x, y, z) centroid in metres, None when unknown.
    """

    instance_id: int
    category: str
    score: float
    obs_id: int
    crop_url: str
    position: Vec3 | None


@dataclass(frozen=True)
class Answer:
    """The service's answer to a query image (docs/serve.md).

    Attributes:
        home: the home asked.
        instance_id: the retrieved instance.
        category: its category.
        score: its score.
        position: its centroid (x, y, z) in metres, None when unknown.
        goal: where to stand to see it (x, y, z), None when no goal was placed.
        seconds: the service's retrieval time for this query.
        ranking: ranked instances, best first.
        margin: best score minus the runner-up's (None with one instance).
        unsure: the runner-up scored about as high.
        map_url: URL path of the map with this instance highlighted.
        found: whether the object is in this home as far as the memory knows (calibrated;
            True from an uncalibrated memory or an older service).
        confidence: the calibrated confidence that it is (None: uncalibrated).
        region: (x0, y0, x1, y1) of the photo that matched best (None: as given).
    """

    home: str
    instance_id: int
    category: str
    score: float
    position: Vec3 | None
    goal: Vec3 | None
    seconds: float
    ranking: tuple[Ranked, ...]
    margin: float | None
    unsure: bool
    map_url: str
    found: bool = True
    confidence: float | None = None
    region: tuple[int, int, int, int] | None = None

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Answer:
        """Parse the service's JSON answer."""
        try:
            ranking = tuple(
                Ranked(
                    int(r["instance_id"]),
                    str(r["category"]),
                    float(r["score"]),
                    int(r["obs_id"]),
                    str(r["crop_url"]),
                    _vec(r.get("position")),
                )
                for r in d["ranking"]
            )
            return cls(
                str(d["home"]),
                int(d["instance_id"]),
                str(d["category"]),
                float(d["score"]),
                _vec(d.get("position")),
                _vec(d.get("goal")),
                float(d["seconds"]),
                ranking,
                None if d.get("margin") is None else float(d["margin"]),
                bool(d.get("unsure", False)),
                str(d.get("map_url", "")),
                bool(d.get("found", True)),
                None if d.get("confidence") is None else float(d["confidence"]),
                None if d.get("region") is None else tuple(int(v) for v in d["region"][:4]),  # type: ignore[arg-type]
            )
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise SimViewError(f"the service's answer is malformed ({e!r})") from None


class Client:
    """Calls a SimView service.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000``.
        token: the bearer token (the service's token file), needed by :meth:`push`.
        timeout: seconds per request.
    """

    def __init__(self, base_url: str, token: str | None = None, *, timeout: float = 60.0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout)

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _call(self, method: str, path: str, **kw: Any) -> httpx.Response:
        try:
            r = self._http.request(method, path, **kw)
        except httpx.HTTPError as e:
            raise SimViewError(
                f"cannot reach the SimView service at {self.base_url}: {e}"
            ) from None
        if r.status_code >= 400:
            try:
                msg = str(r.json()["error"])
            except (ValueError, KeyError, TypeError):
                msg = r.text[:200] or r.reason_phrase
            raise SimViewError(f"service: {msg} (HTTP {r.status_code})")
        return r

    def _json(self, method: str, path: str, **kw: Any) -> dict[str, Any]:
        r = self._call(method, path, **kw)
        try:
            out = r.json()
        except ValueError:
            raise SimViewError(f"the service sent no JSON for {path}") from None
        if not isinstance(out, dict):
            raise SimViewError(f"the service sent unexpected JSON for {path}")
        return out

    def health(self) -> dict[str, Any]:
        """``{"status", "version", "homes"}``."""
        return self._json("GET", "/v1/health")

    def homes(self) -> list[dict[str, Any]]:
        """Each home's ``name``, ``encoder``, ``instances``, ``vectors``, ``floors``."""
        return list(self._json("GET", "/v1/homes")["homes"])

    def query(
        self,
        image: str | os.PathLike[str] | bytes,
        *,
        home: str,
        top_k: int = 5,
        verify: bool = False,
    ) -> Answer:
        """Which instance the image shows, where it is and where to stand.

        Args:
            image: an image file's path, or its bytes.
            home: the home to ask.
            top_k: ranked instances to return.
            verify: re-rank by keypoint verification (needs the service's ``verify`` extra).
        """
        data = image if isinstance(image, bytes) else Path(image).read_bytes()
        params = {"top_k": str(top_k), "verify": "true" if verify else "false"}
        files = {"image": ("image", data, "application/octet-stream")}
        return Answer.from_json(
            self._json("POST", f"/v1/homes/{home}/query", params=params, files=files)
        )

    def instances(self, home: str) -> list[dict[str, Any]]:
        """Every instance of the home's map: id, category, position, bounds, n_obs."""
        return list(self._json("GET", f"/v1/homes/{home}/instances")["instances"])

    def instance(self, home: str, instance_id: int) -> dict[str, Any]:
        """One instance with the URLs of its stored crops."""
        return self._json("GET", f"/v1/homes/{home}/instances/{int(instance_id)}")

    def map_png(self, home: str, highlight: int | None = None) -> bytes:
        """The home's map as PNG bytes, an instance highlighted."""
        params = {} if highlight is None else {"highlight": str(int(highlight))}
        return self._call("GET", f"/v1/homes/{home}/map.png", params=params).content

    def push(self, home: str, obs_dir: str | os.PathLike[str]) -> dict[str, Any]:
        """Append an observation directory to the home's memory (needs the token).

        Sends ``observations.parquet``, ``crops/`` and ``instances.json`` as a gzipped tar;
        returns ``{"added", "vectors"}``.
        """
        d = Path(obs_dir)
        if not (d / "observations.parquet").is_file():
            raise SimViewError(f"{d} is not an observation directory (no observations.parquet)")
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            for name in ("observations.parquet", "instances.json"):
                if (d / name).is_file():
                    tar.add(d / name, arcname=name)
            if (d / "crops").is_dir():
                for f in sorted((d / "crops").iterdir()):
                    if f.is_file():
                        tar.add(f, arcname=f"crops/{f.name}")
        headers = {"Content-Type": "application/gzip"}
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        return self._json(
            "POST", f"/v1/homes/{home}/observations", content=buf.getvalue(), headers=headers
        )
