"""Helpers for the service tests: a tiny explored home registered with the real encoder."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[2]


def tiny_scene():
    """Floor, a wall and three coloured objects (chair 2, bed 3, plant 4)."""
    from simview.scene.builder import MeshBuilder
    from simview.scene.types import Material

    b = MeshBuilder("tiny-home")
    grey = b.add_material(Material(np.array([128, 128, 128], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 210], np.uint8)))
    green = b.add_material(Material(np.array([40, 180, 60], np.uint8)))
    floor = b.add_instance("floor", region=0)
    b.add_box((0, -0.05, 0), (8, 0.1, 8), floor, grey)
    chair = b.add_instance("chair", region=0)
    b.add_box((-1.0, 0.45, -2.0), (0.5, 0.9, 0.5), chair, red)
    bed = b.add_instance("bed", region=0)
    b.add_box((0.6, 0.3, -2.2), (1.0, 0.6, 0.8), bed, blue)
    plant = b.add_instance("plant", region=1)
    b.add_cylinder((1.8, 0.5, -1.5), 0.2, 1.0, plant, green)
    wall = b.add_instance("wall", region=0)
    b.add_box((0, 1.5, -3.5), (8, 3.0, 0.1), wall, grey)
    return b.build()


def explore_tiny(root: Path, *, max_points: int = 8, seed_name: str = "obs") -> Path:
    """Write the tiny scene under ``root/scene`` and explore it into ``root/<seed_name>``."""
    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig, explore
    from simview.observe.freespace import FreeSpaceConfig
    from simview.scene.hm3d_io import load_scene, write_scene

    scene_dir = root / "scene"
    if not scene_dir.exists():
        write_scene(tiny_scene(), scene_dir)
    scene = load_scene(scene_dir)
    cfg = ExploreConfig(
        spacing=1.0,
        headings=4,
        width=96,
        height=72,
        workers=1,
        max_points=max_points,
        free_space=FreeSpaceConfig(cell=0.1),
        crops=CropConfig(min_area=40, min_side=6),
    )
    return explore(scene, root / seed_name, cfg, scene_dir=scene_dir).out_dir


def one_crop_per_instance(obs: Path) -> list[tuple[int, Path]]:
    first: dict[int, dict] = {}
    for r in pq.read_table(obs / "observations.parquet").to_pylist():
        first.setdefault(r["instance_id"], r)
    return [(iid, obs / r["crop"]) for iid, r in sorted(first.items())]


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


def simview(*argv: object, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a subprocess."""
    cmd = [sys.executable, "-m", "simview", *map(str, argv)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env(), timeout=300)
    if check and r.returncode != 0:
        raise AssertionError(f"{cmd} failed ({r.returncode}): {r.stderr}")
    return r


class Server:
    """``simview serve`` in a subprocess on a free loopback port."""

    def __init__(self, *argv: object, log: Path, timeout: float = 120.0) -> None:
        cmd = [sys.executable, "-m", "simview", "serve", *map(str, argv), "--port", "0"]
        self.log = log
        self._out = open(log, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            cmd, stdout=self._out, stderr=subprocess.STDOUT, env=env(), text=True
        )
        deadline = time.monotonic() + timeout
        self.url = ""
        while time.monotonic() < deadline:
            text = log.read_text()
            m = re.search(r"(http://127\.0\.0\.1:\d+)/", text)
            if m:
                self.url = m.group(1)
                break
            if self.proc.poll() is not None:
                raise AssertionError(f"simview serve exited: {text}")
            time.sleep(0.1)
        else:
            self.stop()
            raise AssertionError(f"simview serve did not start: {log.read_text()}")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._out.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
