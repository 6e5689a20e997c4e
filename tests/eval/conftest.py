"""A tiny furnished room for the end-to-end evaluation test (two chairs: same-category errors)."""

import numpy as np
import pytest
from scene_parts import add_floor_and_walls

from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene


def make_tiny_home() -> Scene:
    b = MeshBuilder("tinyhome")
    grey = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    red, green, blue, yellow, brown = (
        b.add_material(Material(np.array(c, np.uint8)))
        for c in ([200, 40, 40], [40, 160, 60], [40, 60, 200], [200, 200, 40], [150, 90, 40])
    )
    floor, wall = b.add_instance("floor", 0), b.add_instance("wall", 0)
    add_floor_and_walls(b, floor, wall, grey)
    b.add_box((0, 2.55, 0), (6.2, 0.1, 4.2), b.add_instance("ceiling", 0), grey)
    b.add_box((1.5, 0.45, -1.0), (0.5, 0.9, 0.5), b.add_instance("chair", 0), red)
    b.add_box((-1.5, 0.45, -1.2), (0.6, 0.9, 0.5), b.add_instance("chair", 0), yellow)
    b.add_box((-1.8, 0.4, 1.2), (1.8, 0.8, 0.8), b.add_instance("couch", 0), blue)
    b.add_cylinder((2.2, 0.5, 1.3), 0.25, 1.0, b.add_instance("plant", 0), green)
    b.add_box((-0.5, 1.3, -1.95), (1.0, 0.6, 0.08), b.add_instance("tv", 0), blue)
    b.add_box((0.5, 0.37, 0.8), (1.0, 0.05, 0.6), b.add_instance("table", 0), brown)
    return b.build()


@pytest.fixture(scope="session")
def tiny_scene_dir(tmp_path_factory):
    from simview.scene.hm3d_io import write_scene

    return write_scene(make_tiny_home(), tmp_path_factory.mktemp("homes") / "tinyhome")
