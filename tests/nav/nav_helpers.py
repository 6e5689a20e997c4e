"""A tiny hand-made home for the navigation tests: floor, a chair, a tv and a wall."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene

CHAIR = ((5.2, 0.45, 2.0), (0.5, 0.9, 0.5))  # centre, size (metres)
TV = ((0.8, 0.5, 2.0), (0.6, 1.0, 0.3))
WALL = ((4.3, 1.0, 2.0), (0.1, 2.0, 1.6))  # hides the chair from x < 4.25 near z = 2


def tiny_home() -> Scene:
    b = MeshBuilder("tiny")
    grey = b.add_material(Material(np.array([120, 120, 120], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 40, 200], np.uint8)))
    b.add_box((3.0, -0.05, 2.0), (6.0, 0.1, 4.0), b.add_instance("floor"), grey)
    b.add_box(*CHAIR, b.add_instance("chair"), red)
    b.add_box(*TV, b.add_instance("tv"), blue)
    b.add_box(*WALL, b.add_instance("wall"), grey)
    return b.build()


def box_dist(x: float, z: float, box) -> float:
    (cx, _, cz), (sx, _, sz) = box
    dx = max(abs(x - cx) - sx / 2, 0.0)
    dz = max(abs(z - cz) - sz / 2, 0.0)
    return float(np.hypot(dx, dz))


def write_home(tmp: Path) -> Path:
    from simview.scene.hm3d_io import write_scene

    d = tmp / "tiny_home"
    write_scene(tiny_home(), d)
    return d


def fake_memory(tmp: Path, scene_name: str, instance_ids, crops: bool = True):
    """A saved memory of ``scene_name`` with 2 random vectors per instance (no encoder)."""
    from PIL import Image

    from simview.memory.store import InstanceRecord, Memory, MemoryHeader, Source

    ids = sorted(instance_ids)
    inst = np.repeat(np.asarray(ids, np.int32), 2)
    n = len(inst)
    v = np.random.default_rng(0).standard_normal((n, 8)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    paths = []
    for r in range(n):
        p = tmp / f"c{r}.png"
        Image.fromarray(np.full((8, 8, 3), 9, np.uint8)).save(p)
        paths.append(str(p) if crops else "")
    h = MemoryHeader("fake", "fake", None, "0" * 64, {}, 8, "float32", n, len(ids),
                     (Source(str(tmp), scene_name, None, None, n, 0),))  # fmt: skip
    recs = {i: InstanceRecord(i, "chair", -1, None, None, None, 2) for i in ids}
    m = Memory(h, v, np.arange(n), inst, np.asarray(paths, object), np.zeros(n, np.int32),
               np.arange(n), recs)  # fmt: skip
    m.save(tmp / "mem")
    return tmp / "mem"


#: Floor heights of :func:`two_storey_home` (ground floor top, upper floor top).
STOREYS = (0.0, 2.7)


def two_storey_home() -> Scene:
    """Two storeys, no stairs: an 8 x 4 m ground floor (x in [0, 8]) holding a chair (id 2), and
    over its half x < 4 an upper floor (top at y = 2.7) holding a tv (id 4) and a chair (id 5)."""
    b = MeshBuilder("two-storey")
    grey = b.add_material(Material(np.array([120, 120, 120], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 40, 200], np.uint8)))
    b.add_box((4.0, -0.05, 2.0), (8.0, 0.1, 4.0), b.add_instance("floor", 0), grey)
    b.add_box((6.5, 0.45, 2.0), (0.5, 0.9, 0.5), b.add_instance("chair", 0), red)
    b.add_box((2.0, 2.65, 2.0), (4.0, 0.1, 4.0), b.add_instance("floor", 1), grey)
    b.add_box((0.5, 3.2, 2.0), (0.3, 1.0, 0.6), b.add_instance("tv", 1), blue)
    b.add_box((3.0, 3.15, 1.0), (0.5, 0.9, 0.5), b.add_instance("chair", 1), red)
    return b.build()
