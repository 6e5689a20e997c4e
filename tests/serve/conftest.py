"""Fixtures for the service tests: a tiny home's memory (real effnet-lite0) and a live server."""

from __future__ import annotations

import shutil

import pytest
from serve_helpers import Server, explore_tiny, simview


@pytest.fixture(scope="session")
def tiny_home(tmp_path_factory):
    """(root, observation dir, memory dir) of the tiny home, registered with effnet-lite0."""
    pytest.importorskip("torch")
    root = tmp_path_factory.mktemp("serve")
    obs = explore_tiny(root)
    simview("register", obs, "--out", root / "home-a", "--precision", "fp32")
    return root, obs, root / "home-a"


@pytest.fixture(scope="session")
def server(tiny_home, tmp_path_factory):
    """``simview serve`` over a copy of the tiny memory (tests may append to it)."""
    root, _, mem = tiny_home
    live = tmp_path_factory.mktemp("live")
    shutil.copytree(mem, live / "home-a")
    srv = Server(live / "home-a", "--token-file", live / "token", log=live / "server.log")
    srv.mem_dir = live / "home-a"
    srv.token = (live / "token").read_text().strip()
    yield srv
    srv.stop()
