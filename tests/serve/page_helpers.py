"""Helpers for the browser test of the web page: a tiny home, the real server, headless Chromium.

The home is a small room with five objects, explored at a small frame size and registered with
the default encoder (the real one: the server runs in a subprocess, so nothing can be faked in
it). One instance, the "twin", is given an exact copy of one stored view of another instance, so
a photo of that view is ambiguous by construction: both instances score 1.0 and the answer must
be "not sure".
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from simview.cli.main import main as simview_main
from simview.observe.crops import CropConfig
from simview.observe.explore import ExploreConfig, explore
from simview.observe.freespace import FreeSpaceConfig
from simview.scene.builder import MeshBuilder
from simview.scene.hm3d_io import load_scene, write_scene
from simview.scene.types import Material, Scene

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
REPO = Path(__file__).resolve().parents[2]
os.environ.setdefault("SE_OFFLINE", "true")  # Selenium Manager must never download a driver


@dataclass(frozen=True)
class TinyHome:
    """A registered tiny home on disk.

    Attributes:
        mem_dir: the memory directory (its name is the home's name on the server).
        scene_dir: the scene directory (for navigation goals).
        obs_dir: the observation directory the memory was built from.
        crops: instance id -> (category, path of one stored crop of it).
        ambiguous: path of the view shared by two instances.
        twins: the two instance ids that share it.
    """

    mem_dir: Path
    scene_dir: Path
    obs_dir: Path
    crops: dict[int, tuple[str, Path]]
    ambiguous: Path
    twins: tuple[int, int]


def room() -> Scene:
    """A 6 m × 6 m room: floor, back wall and five coloured objects."""
    b = MeshBuilder("page-room")

    def paint(rgb: tuple[int, int, int]) -> int:
        return b.add_material(Material(np.array(rgb, np.uint8)))

    grey, wall = paint((150, 150, 150)), paint((205, 200, 190))
    floor = b.add_instance("floor", region=0)
    b.add_box((0, -0.05, 0), (6, 0.1, 6), floor, grey)
    back = b.add_instance("wall", region=0)
    b.add_box((0, 1.5, -3.0), (6, 3.0, 0.1), back, wall)
    chair = b.add_instance("chair", region=0)
    b.add_box((-1.6, 0.45, -1.8), (0.5, 0.9, 0.5), chair, paint((200, 40, 40)))
    bed = b.add_instance("bed", region=0)
    b.add_box((0.9, 0.3, -2.0), (1.4, 0.6, 1.0), bed, paint((40, 60, 210)))
    plant = b.add_instance("plant", region=1)
    b.add_cylinder((2.2, 0.5, 1.6), 0.25, 1.0, plant, paint((40, 170, 60)))
    table = b.add_instance("table", region=1)
    b.add_box((-1.4, 0.38, 1.2), (1.2, 0.76, 0.8), table, paint((140, 90, 40)))
    lamp = b.add_instance("lamp", region=1)
    b.add_cylinder((0.2, 0.8, 0.9), 0.15, 1.6, lamp, paint((230, 200, 40)))
    return b.build()


def build_home(root: Path, name: str = "page-home") -> TinyHome:
    """Write, explore and register the room under ``root``; the memory is ``root/name``."""
    scene_dir = write_scene(room(), root / "scene")
    cfg = ExploreConfig(
        spacing=1.0,
        headings=4,
        width=160,
        height=120,
        workers=1,
        max_points=10,
        free_space=FreeSpaceConfig(cell=0.1),
        crops=CropConfig(min_area=150, min_side=10),
    )
    obs_dir = explore(load_scene(scene_dir), root / "obs", cfg, scene_dir=scene_dir).out_dir

    table = pq.read_table(obs_dir / "observations.parquet")
    rows = table.to_pylist()
    best: dict[int, dict] = {}  # the largest view of each instance
    for r in rows:
        if r["instance_id"] not in best or r["mask_area"] > best[r["instance_id"]]["mask_area"]:
            best[r["instance_id"]] = r
    by_category = {r["category"]: iid for iid, r in best.items()}
    assert {"chair", "bed", "table"} <= set(by_category), f"the room shows only {set(by_category)}"
    # The twin: the bed gets a copy of the chair's best view (a new obs_id, the same crop file).
    a, b = by_category["chair"], by_category["bed"]
    twin = dict(best[a], obs_id=max(r["obs_id"] for r in rows) + 1, instance_id=b, category="bed")
    twin_rows = pa.Table.from_pylist([*rows, twin], schema=table.schema)
    pq.write_table(twin_rows, obs_dir / "observations.parquet")

    mem_dir = root / name
    assert simview_main(["register", str(obs_dir), "--out", str(mem_dir)]) == 0
    return TinyHome(
        mem_dir=mem_dir,
        scene_dir=scene_dir,
        obs_dir=obs_dir,
        crops={iid: (r["category"], obs_dir / r["crop"]) for iid, r in best.items()},
        ambiguous=obs_dir / best[a]["crop"],
        twins=(a, b),
    )


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def serve(homes: list[str], scene_dir: Path, tmp: Path, timeout: float = 120.0) -> Iterator[str]:
    """Run ``python -m simview serve HOMES...`` on a free loopback port; yields its base URL.

    ``homes`` are the server's memory arguments (``DIR`` or ``NAME=DIR``).
    """
    port = free_port()
    log = tmp / "server.log"
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    cmd = [sys.executable, "-m", "simview", "serve", *homes]
    cmd += ["--host", "127.0.0.1", "--port", str(port), "--scene", str(scene_dir)]
    cmd += ["--token-file", str(tmp / "token")]
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout
        while True:
            if proc.poll() is not None:
                raise AssertionError(f"the server exited ({proc.returncode}):\n{log.read_text()}")
            try:
                if httpx.get(f"{url}/v1/health", timeout=2.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise AssertionError(f"the server did not start in {timeout} s:\n{log.read_text()}")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def chromium_or_skip() -> None:
    """Skip when Chromium or its driver is missing, except under CI (there they must be)."""
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if not missing:
        return
    why = (
        f"{' and '.join(missing)} missing: install the Debian packages chromium and "
        "chromium-driver (apt-get install -y chromium chromium-driver)"
    )
    if os.environ.get("CI"):
        pytest.fail(f"CI must run the browser test: {why}")
    pytest.skip(why)


def browser(width: int, height: int) -> webdriver.Chrome:
    """Headless system Chromium through the system chromedriver (no Selenium Manager)."""
    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for arg in (
        "--headless=new",
        "--no-sandbox",  # root in a container has no user namespace for the sandbox
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--hide-scrollbars",
        f"--window-size={width},{height}",
        "--force-device-scale-factor=1",
    ):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(str(CHROMEDRIVER)), options=opts)


def screenshot(url: str, photo: Path, out: Path, width: int = 1280) -> Path:
    """Ask the page at ``url`` about ``photo`` and save the whole page as a PNG at ``out``."""
    d = browser(width, 900)
    try:
        d.get(url.rstrip("/") + "/")
        WebDriverWait(d, 30).until(
            lambda d: (
                d.execute_script("return document.getElementById('home').options.length")
                and d.execute_script("return document.getElementById('home').value") != ""
            )
        )
        d.find_element(By.ID, "photo").send_keys(str(photo))
        WebDriverWait(d, 60).until(
            lambda d: d.execute_script("return Number(document.body.dataset.queries || 0)") > 0
        )
        WebDriverWait(d, 30).until(
            lambda d: d.execute_script(
                "return [...document.images].every(i => i.hidden || (i.complete && i.naturalWidth))"
            )
        )
        d.execute_script("document.activeElement.blur()")
        height = d.execute_script("return document.documentElement.scrollHeight")
        chrome = 900 - d.execute_script("return window.innerHeight")
        d.set_window_size(width, height + chrome)
        time.sleep(0.3)  # let the resized page paint
        d.save_screenshot(str(out))
        return out
    finally:
        d.quit()


if __name__ == "__main__":
    # Regenerate the README screenshot against a running server:
    #   python tests/serve/page_helpers.py http://127.0.0.1:8000 PHOTO docs/img/serve-page.png
    print(screenshot(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])))
