"""What the JSON API returns: query answers and instance records, built from library records.

The fields of a query answer from ``instance_id`` to ``ranking`` are
:meth:`simview.nav.locate.Found.to_json` (what ``simview query --json`` prints) without the
query's file name; the service adds URLs of the stored crops and the map, the margin and the
``unsure`` flag.
"""

from __future__ import annotations

import os
import tempfile
from typing import TYPE_CHECKING, Any

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.memory.files import InstanceRecord
from simview.nav.locate import Found, locate
from simview.serve.homes import Home, NotFound, Snapshot
from simview.serve.limits import Limits

if TYPE_CHECKING:
    from simview.verify.keypoints import Matcher
    from simview.verify.rerank import VerifyConfig


def crop_url(home: str, obs_id: int) -> str:
    """URL path of a stored crop."""
    return f"/v1/homes/{home}/crops/{obs_id}.png"


def map_url(home: str, instance_id: int | None = None) -> str:
    """URL path of a home's map, with an instance highlighted."""
    base = f"/v1/homes/{home}/map.png"
    return base if instance_id is None else f"{base}?highlight={instance_id}"


def query_home(
    home: Home,
    image: bytes,
    *,
    top_k: int,
    limits: Limits,
    verify: VerifyConfig | None = None,
    matcher: Matcher | None = None,
    crop: str = "auto",
    box: tuple[int, int, int, int] | None = None,
) -> dict[str, Any]:
    """Answer one uploaded image from a home's current memory.

    ``crop`` and ``box`` as ``simview query --crop/--box`` (default auto: the whole photo and
    its candidate regions). The answer carries ``found``, ``confidence``, ``calibrated`` and
    ``region`` (:class:`simview.nav.locate.Found`).

    The bytes are checked by :func:`simview.images.open_rgb` (formats, pixel limit) before
    anything else; the answer is computed by :func:`simview.nav.locate.locate`, as
    ``simview query`` does, from a private temporary copy of the bytes.

    Raises:
        SimViewError: a bad ``top_k``, an empty, truncated, non-image or too large upload.
    """
    if not 1 <= top_k <= limits.max_top_k:
        raise SimViewError(f"top_k must be between 1 and {limits.max_top_k}, got {top_k}")
    if not image:
        raise SimViewError("the uploaded image is empty (0 bytes)")
    open_rgb(image, what="query image", max_pixels=limits.max_image_pixels)
    snap = home.snapshot
    with tempfile.TemporaryDirectory(prefix="simview-query-") as tmp:
        path = os.path.join(tmp, "query")
        with open(path, "wb") as f:
            f.write(image)
        found = locate(
            snap.memory,
            [path],
            goals=home.goals,
            top_k=top_k,
            encoder=home.encoder,
            verify=verify,
            matcher=matcher,
            crop=crop,
            boxes=None if box is None else [box],
        )[0]
    return answer_json(home.name, found)


def answer_json(home: str, found: Found) -> dict[str, Any]:
    """The service's answer: ``Found.to_json`` without ``image``, plus URLs and the margin."""
    obj = found.to_json()
    del obj["image"]
    for entry, r in zip(obj["ranking"], found.ranking, strict=True):
        del entry["crop"]  # a server path; the crop is served at crop_url
        entry["crop_url"] = crop_url(home, r.obs_id)
        entry["position"] = None if r.position is None else list(r.position)
    return {
        "home": home,
        **obj,
        "margin": None if found.margin is None else round(found.margin, 6),
        "unsure": found.unsure,
        "map_url": map_url(home, found.best.instance_id),
    }


def instance_json(rec: InstanceRecord) -> dict[str, Any]:
    """One instance of the map."""

    def v(x: tuple[float, float, float] | None) -> list[float] | None:
        return None if x is None else list(x)

    return {
        "instance_id": rec.instance_id,
        "category": rec.category,
        "position": v(rec.centroid),
        "bounds_min": v(rec.bounds_min),
        "bounds_max": v(rec.bounds_max),
        "n_obs": rec.n_obs,
    }


def instances_json(snap: Snapshot) -> dict[str, Any]:
    """Every instance of a home's map."""
    m = snap.memory
    return {"instances": [instance_json(m.instances[i]) for i in sorted(m.instances)]}


def instance_detail_json(home: str, snap: Snapshot, instance_id: int) -> dict[str, Any]:
    """One instance with its stored crops.

    Raises:
        NotFound: the map has no such instance.
    """
    rec = snap.memory.instances.get(instance_id)
    if rec is None:
        raise NotFound(f"home {home!r} has no instance {instance_id}")
    obs = snap.memory.obs_id[snap.rows_of(instance_id)].tolist()
    crops = [{"obs_id": int(o), "url": crop_url(home, int(o))} for o in obs]
    return {**instance_json(rec), "crops": crops}


def home_json(home: Home) -> dict[str, Any]:
    """A home's summary for ``GET /v1/homes``."""
    m = home.snapshot.memory
    floors = 1 if home.free_space is not None else 0
    return {
        "name": home.name,
        "encoder": m.header.encoder,
        "instances": m.header.n_instances,
        "vectors": len(m),
        "floors": floors,
    }
