"""The service's parts without a server: token file, home names, archive unpacking, limits."""

from __future__ import annotations

import io
import os
import stat
import tarfile
import zipfile

import pytest

from simview.errors import SimViewError
from simview.serve.auth import bearer_problem, load_or_create_token
from simview.serve.homes import name_homes
from simview.serve.limits import Limits
from simview.serve.uploads import _unpack


def test_token_file_made_0600_and_read_back(tmp_path):
    path = tmp_path / "sub" / "token"
    token, where = load_or_create_token(path)
    assert where == path and len(token) >= 32
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert load_or_create_token(path) == (token, path)
    os.chmod(path, 0o644)
    with pytest.raises(SimViewError, match="chmod 600"):
        load_or_create_token(path)
    os.chmod(path, 0o600)
    path.write_text("short\n")
    with pytest.raises(SimViewError, match="no usable token"):
        load_or_create_token(path)


def test_bearer_problem():
    assert bearer_problem("Bearer secret-token", "secret-token") is None
    assert bearer_problem(None, "t")[0] == 401
    assert bearer_problem("Basic abc", "t")[0] == 401
    assert bearer_problem("Bearer nope", "t") == (403, "wrong token")


def test_home_names_unique_from_parents(tmp_path):
    a, b = tmp_path / "x" / "effnet" / "home-0", tmp_path / "y" / "dino" / "home-0"
    assert [n for n, _ in name_homes([str(a), str(b)])] == ["home-0-effnet", "home-0-dino"]
    assert [n for n, _ in name_homes([f"kitchen={a}"])] == ["kitchen"]
    with pytest.raises(SimViewError, match="twice"):
        name_homes([str(a), str(a)])
    with pytest.raises(SimViewError, match="may hold only"):
        name_homes([f"bad name={a}"])


def _zip(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    return buf.getvalue()


def test_unpack_keeps_observation_files_only(tmp_path):
    data = _zip(
        {
            "run/observations.parquet": b"t",
            "run/crops/0_2.png": b"p",
            "run/summary.json": b"{}",
            "run/other/x.txt": b"x",
        }
    )
    _unpack(data, tmp_path / "out", Limits())
    got = sorted(str(p.relative_to(tmp_path / "out")) for p in (tmp_path / "out").rglob("*"))
    assert got == ["crops", "crops/0_2.png", "observations.parquet"]


@pytest.mark.parametrize(
    "name", ["../x", "/etc/passwd", "a/../../x", "crops/../../x", "C:/x", "a\\..\\..\\x"]
)
def test_unpack_refuses_escaping_names(tmp_path, name):
    with pytest.raises(SimViewError, match="leaves the directory"):
        _unpack(_zip({"observations.parquet": b"t", name: b"x"}), tmp_path / "out", Limits())
    assert not (tmp_path / "x").exists()


def test_unpack_refuses_links_bombs_and_garbage(tmp_path):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as t:
        info = tarfile.TarInfo("crops/link.png")
        info.type = tarfile.SYMTYPE
        info.linkname = "/etc/passwd"
        t.addfile(info)
    with pytest.raises(SimViewError, match="link"):
        _unpack(buf.getvalue(), tmp_path / "a", Limits())
    big = _zip({"observations.parquet": b"\0" * 5000})
    with pytest.raises(SimViewError, match="unpacks to over 1000 bytes"):
        _unpack(big, tmp_path / "b", Limits(max_extract_bytes=1000))
    with pytest.raises(SimViewError, match="not a zip or tar"):
        _unpack(b"%PDF-1.4 hello", tmp_path / "c", Limits())
    with pytest.raises(SimViewError, match="no observations.parquet"):
        _unpack(_zip({"crops/a.png": b"x"}), tmp_path / "d", Limits())


def test_api_docs_are_served_offline():
    """/docs loads Swagger UI from the app itself, never from a CDN."""
    import re

    from fastapi.testclient import TestClient

    from simview.serve.app import create_app
    from simview.serve.homes import Homes

    client = TestClient(create_app(Homes([]), token="t"))
    page = client.get("/docs")
    assert page.status_code == 200
    urls = re.findall(r"""(?:src|href|url)\s*[:=]\s*['"]([^'"]+)['"]""", page.text)
    assert urls and all(not u.startswith(("http://", "https://", "//")) for u in urls), urls
    for u in urls:
        if u.startswith("/") and not u.endswith("openapi.json"):
            assert client.get(u).status_code == 200, u
    assert client.get("/openapi.json").json()["info"]["title"] == "SimView"
