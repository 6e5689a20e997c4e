"""simview.client.Client against a live service."""

from __future__ import annotations

import pytest
from serve_helpers import explore_tiny, one_crop_per_instance

from simview.client import Answer, Client
from simview.errors import SimViewError

pytestmark = pytest.mark.slow


def test_client_calls_every_endpoint(server, tiny_home, tmp_path):
    _, obs, _ = tiny_home
    iid, crop = one_crop_per_instance(obs)[0]
    with Client(server.url, token=server.token) as c:
        assert c.health()["status"] == "ok"
        assert [h["name"] for h in c.homes()] == ["home-a"]
        a = c.query(crop, home="home-a", top_k=2)
        assert isinstance(a, Answer) and a.instance_id == iid and len(a.ranking) == 2
        assert a.goal is not None and a.position is not None and not a.unsure
        assert a.found and a.confidence is not None and 0.5 <= a.confidence <= 1
        assert a.region is not None and len(a.region) == 4
        assert c.query(crop.read_bytes(), home="home-a").instance_id == iid
        assert any(i["instance_id"] == iid for i in c.instances("home-a"))
        assert c.instance("home-a", iid)["crops"]
        assert c.map_png("home-a", highlight=iid)[:8] == b"\x89PNG\r\n\x1a\n"
        before = c.homes()[0]["vectors"]
        more = explore_tiny(tmp_path, max_points=1, seed_name="push")
        r = c.push("home-a", more)
        assert r["added"] > 0 and r["vectors"] == before + r["added"]
        with pytest.raises(SimViewError, match="no home named 'nope'"):
            c.query(crop, home="nope")
        with pytest.raises(SimViewError, match="already in the memory"):
            c.push("home-a", more)
    with Client(server.url) as anon, pytest.raises(SimViewError, match="token"):
        anon.push("home-a", more)


def test_client_unreachable_service_is_one_error():
    with (
        Client("http://127.0.0.1:9", timeout=2) as c,
        pytest.raises(SimViewError, match="cannot reach"),
    ):
        c.health()
