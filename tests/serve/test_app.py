"""The service over real HTTP: ``simview serve`` in a subprocess, called with httpx."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import struct
import tarfile
import threading
import zipfile
import zlib
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image
from serve_helpers import explore_tiny, one_crop_per_instance, simview

pytestmark = pytest.mark.slow


def files_digest(d: Path) -> dict[str, str]:
    return {
        str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(d.rglob("*"))
        if p.is_file()
    }


def auth(server) -> dict[str, str]:
    return {"Authorization": f"Bearer {server.token}"}


def huge_png(w: int = 30000, h: int = 30000) -> bytes:
    """A PNG whose header claims w x h pixels (a decompression bomb's header)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def tar_of(d: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as t:
        for p in sorted(d.rglob("*")):
            if p.is_file():
                t.add(p, arcname=str(p.relative_to(d)))
    return buf.getvalue()


def test_health_homes_instances_crops_map(server, tiny_home):
    _, obs, _ = tiny_home
    with httpx.Client(base_url=server.url) as c:
        h = c.get("/v1/health").json()
        assert h["status"] == "ok" and h["homes"] == ["home-a"] and h["version"]
        [home] = c.get("/v1/homes").json()["homes"]
        assert home["name"] == "home-a" and home["encoder"] == "effnet-lite0"
        assert home["instances"] == 3 and home["vectors"] >= 1 and home["floors"] == 1
        inst = c.get("/v1/homes/home-a/instances").json()["instances"]
        by_id = {i["instance_id"]: i for i in inst}
        assert by_id[2]["category"] == "chair" and by_id[2]["n_obs"] > 0
        assert len(by_id[2]["position"]) == 3 and len(by_id[2]["bounds_min"]) == 3
        one = c.get("/v1/homes/home-a/instances/2").json()
        assert one["instance_id"] == 2 and len(one["crops"]) == one["n_obs"]
        r = c.get(one["crops"][0]["url"])
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert Image.open(io.BytesIO(r.content)).mode == "RGB"
        plain = c.get("/v1/homes/home-a/map.png")
        marked = c.get("/v1/homes/home-a/map.png?highlight=2")
        assert plain.headers["content-type"] == marked.headers["content-type"] == "image/png"
        a = np.asarray(Image.open(io.BytesIO(marked.content)))
        b = np.asarray(Image.open(io.BytesIO(plain.content)))
        assert a.shape == b.shape
        red = (a[..., 0] > 200) & (a[..., 1] < 60) & (a[..., 2] < 60)
        green = (a[..., 1] > 140) & (a[..., 0] < 60) & (a[..., 2] < 90)
        assert red.any() and green.any()  # the highlighted instance and its goal
        assert not ((b[..., 0] > 200) & (b[..., 1] < 60)).any()
        assert c.get("/docs").status_code == 200
        assert c.get("/openapi.json").json()["info"]["title"] == "SimView"
        assert c.get("/").status_code == 200


def test_query_equals_simview_query_json(server, tiny_home):
    _, obs, mem = tiny_home
    crops = one_crop_per_instance(obs)
    out = simview("query", mem, *[p for _, p in crops], "--json", "--top-k", "3").stdout
    cli = [json.loads(line) for line in out.strip().splitlines()]
    with httpx.Client(base_url=server.url, timeout=60) as c:
        for (iid, path), want in zip(crops, cli, strict=True):
            r = c.post("/v1/homes/home-a/query?top_k=3", files={"image": path.read_bytes()})
            assert r.status_code == 200, r.text
            got = r.json()
            # the same record; scores equal up to float rounding between two processes (the
            # CPU kernels may sum in another order with another thread count)
            for key in ("instance_id", "category", "position", "goal"):
                assert got[key] == want[key], key
            assert got["score"] == pytest.approx(want["score"], abs=1e-5)
            assert got["instance_id"] == iid and got["home"] == "home-a"
            assert [(e["instance_id"], e["category"], e["obs_id"]) for e in got["ranking"]] == [
                (e["instance_id"], e["category"], e["obs_id"]) for e in want["ranking"]
            ]
            assert [e["score"] for e in got["ranking"]] == pytest.approx(
                [e["score"] for e in want["ranking"]], abs=1e-5
            )
            assert (
                got["ranking"][0]["crop_url"]
                == f"/v1/homes/home-a/crops/{want['ranking'][0]['obs_id']}.png"
            )
            assert got["margin"] == pytest.approx(
                got["ranking"][0]["score"] - got["ranking"][1]["score"], abs=2e-6
            )
            assert got["unsure"] is False and got["map_url"].endswith(f"highlight={iid}")
            # the same "is it in this home" answer and winning region as the CLI
            for key in ("found", "calibrated", "region"):
                assert got[key] == want[key], key
            assert got["found"] is True and got["calibrated"] is True
            assert got["confidence"] == pytest.approx(want["confidence"], abs=1e-4)
            j = c.post(
                "/v1/homes/home-a/query",
                json={"image_base64": base64.b64encode(path.read_bytes()).decode(), "top_k": 3},
            ).json()
            assert j["instance_id"] == iid and j["ranking"] == got["ranking"]


BAD_IMAGES = {
    "empty": (b"", "empty"),
    "truncated": (None, "truncated"),
    "pdf named .jpg": (b"%PDF-1.4\n1 0 obj<<>>endobj\ntrailer<<>>\n%%EOF", "not"),
    "30000x30000 png": (huge_png(), "over the limit"),
}


@pytest.mark.parametrize("case", list(BAD_IMAGES))
def test_bad_query_images_are_4xx(server, tiny_home, case):
    _, obs, _ = tiny_home
    data, needle = BAD_IMAGES[case]
    if data is None:
        whole = one_crop_per_instance(obs)[0][1].read_bytes()
        data = whole[: len(whole) // 2]
    before = files_digest(server.mem_dir)
    with httpx.Client(base_url=server.url, timeout=60) as c:
        r = c.post("/v1/homes/home-a/query", files={"image": ("photo.jpg", data, "image/jpeg")})
        assert 400 <= r.status_code < 500, r.text
        msg = r.json()["error"]
        assert needle in msg.lower() and "\n" not in msg
        assert c.get("/v1/health").status_code == 200
    assert server.alive() and files_digest(server.mem_dir) == before


def test_bad_requests_name_the_problem(server, tiny_home):
    _, obs, _ = tiny_home
    crop = one_crop_per_instance(obs)[0][1].read_bytes()
    before = files_digest(server.mem_dir)
    with httpx.Client(base_url=server.url, timeout=60) as c:
        cases = [
            (c.get("/v1/homes/nope/instances"), 404, "no home named 'nope'"),
            (c.post("/v1/homes/nope/query", files={"image": crop}), 404, "no home"),
            (c.get("/v1/homes/home-a/instances/abc"), 400, "whole number"),
            (c.get("/v1/homes/home-a/instances/999"), 404, "no instance 999"),
            (c.get("/v1/homes/home-a/crops/999999.png"), 404, "no observation 999999"),
            (c.get("/v1/homes/home-a/crops/..%2F..%2Fetc%2Fpasswd"), 404, ""),
            (c.get("/v1/homes/home-a/map.png?highlight=999"), 404, "no instance 999"),
            (c.post("/v1/homes/home-a/query?top_k=0", files={"image": crop}), 400, "top_k"),
            (c.post("/v1/homes/home-a/query", content=b"x"), 415, "multipart"),
            (c.post("/v1/homes/home-a/query", json={"image_base64": "@@"}), 400, "base64"),
            (c.post("/v1/homes/home-a/query", json={"top_k": 3}), 400, "image_base64"),
            (c.post("/v1/homes/home-a/query?crop=middle", files={"image": crop}), 400, "crop"),
            (c.post("/v1/homes/home-a/query?box=1,2", files={"image": crop}), 400, "x0,y0,x1,y1"),
            (c.post("/v1/homes/home-a/query?crop=given", files={"image": crop}), 400, "box"),
            (
                c.post("/v1/homes/home-a/query?box=9000,0,9010,10", files={"image": crop}),
                400,
                "outside",
            ),
            (c.post("/v1/homes/home-a/observations", content=b"x"), 401, "token"),
            (
                c.post(
                    "/v1/homes/home-a/observations",
                    content=b"x",
                    headers={"Authorization": "Bearer wrong"},
                ),
                403,
                "wrong token",
            ),
        ]
        for r, status, needle in cases:
            assert r.status_code == status, (r.request.url, r.text)
            assert needle in r.json()["error"], r.text
        big = c.post(
            "/v1/homes/home-a/query",
            content=b"\0" * (21 * 1024 * 1024),
            headers={"Content-Type": "application/json"},
        )
        assert big.status_code == 413 and "limit" in big.json()["error"]
        assert c.get("/v1/health").status_code == 200
    assert files_digest(server.mem_dir) == before


def test_bad_observation_uploads_leave_memory_unchanged(server, tiny_home, tmp_path):
    root, obs, _ = tiny_home
    before = files_digest(server.mem_dir)
    crop = one_crop_per_instance(obs)[0][1].read_bytes()
    good = tar_of(obs)
    evil = io.BytesIO()
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("../escape.txt", b"x")
    unknown = {"crops": [{"image_base64": base64.b64encode(crop).decode(), "instance_id": 99}]}
    bomb = {"crops": [{"image_base64": base64.b64encode(huge_png()).decode(), "instance_id": 2}]}
    h = auth(server)
    with httpx.Client(base_url=server.url, timeout=120) as c:
        cases = [
            (c.post("/v1/homes/home-a/observations", content=b"", headers=h), "empty"),
            (
                c.post("/v1/homes/home-a/observations", content=good[: len(good) // 2], headers=h),
                "truncated",
            ),
            (
                c.post("/v1/homes/home-a/observations", content=b"%PDF-1.4", headers=h),
                "not a zip or tar",
            ),
            (
                c.post("/v1/homes/home-a/observations", content=evil.getvalue(), headers=h),
                "leaves the directory",
            ),
            (c.post("/v1/homes/home-a/observations", json=unknown, headers=h), "instance 99"),
            (c.post("/v1/homes/home-a/observations", json=bomb, headers=h), "over the limit"),
            (
                c.post("/v1/homes/home-a/observations", content=good, headers=h),
                "already in the memory",
            ),
        ]
        for r, needle in cases:
            assert 400 <= r.status_code < 500, r.text
            assert needle in r.json()["error"], r.text
        assert c.get("/v1/health").status_code == 200
    assert files_digest(server.mem_dir) == before
    assert (
        not (root / "escape.txt").exists() and not (server.mem_dir.parent / "escape.txt").exists()
    )
    leftovers = list((server.mem_dir.parent / "home-a-observations").glob("*"))
    assert leftovers == []


def test_concurrent_queries_while_appending(server, tiny_home, tmp_path):
    root, obs, _ = tiny_home
    crops = one_crop_per_instance(obs)
    new = [explore_tiny(tmp_path, max_points=k, seed_name=f"more{k}") for k in (2, 3)]
    with httpx.Client(base_url=server.url) as c:
        start = c.get("/v1/homes").json()["homes"][0]["vectors"]
    errors: list[str] = []
    seen: list[int] = []
    stop = threading.Event()

    def reader(k: int) -> None:
        iid, path = crops[k % len(crops)]
        data = path.read_bytes()
        with httpx.Client(base_url=server.url, timeout=120) as c:
            while not stop.is_set():
                r = c.post("/v1/homes/home-a/query?top_k=2", files={"image": data})
                if r.status_code != 200 or r.json()["instance_id"] != iid:
                    errors.append(r.text)
                d = c.get("/v1/homes/home-a/instances/2").json()
                if len(d["crops"]) != d["n_obs"]:
                    errors.append(f"torn read: {d['n_obs']} obs, {len(d['crops'])} crops")
                seen.append(c.get("/v1/homes").json()["homes"][0]["vectors"])

    threads = [threading.Thread(target=reader, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    added = []
    try:
        with httpx.Client(base_url=server.url, timeout=120) as c:
            for d in new:
                r = c.post("/v1/homes/home-a/observations", content=tar_of(d), headers=auth(server))
                assert r.status_code == 200, r.text
                added.append(r.json())
    finally:
        stop.set()
        for t in threads:
            t.join()
    assert errors == []
    totals = {start, start + added[0]["added"], added[1]["vectors"]}
    assert set(seen) <= totals and seen == sorted(seen)
    with httpx.Client(base_url=server.url) as c:
        assert c.get("/v1/homes").json()["homes"][0]["vectors"] == added[1]["vectors"]
        # the appended crops are served and a query finds one of them
        last = c.get("/v1/homes/home-a/instances/3").json()["crops"][-1]
        assert c.get(last["url"]).status_code == 200
    assert server.alive()
