"""A small box room: 6 x 4 m, floor top at y = 0, walls, ceiling and four goal objects."""

import numpy as np
import pytest

from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene


def make_room(*, with_objects: bool = True, ceiling: bool = True) -> Scene:
    b = MeshBuilder("room")
    grey = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    green = b.add_material(Material(np.array([40, 160, 60], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 200], np.uint8)))
    floor = b.add_instance("floor", 0)
    wall = b.add_instance("wall", 0)
    b.add_box((0, -0.05, 0), (6.2, 0.1, 4.2), floor, grey)
    for c, s in (
        ((0, 1.25, -2.05), (6.2, 2.5, 0.1)),
        ((0, 1.25, 2.05), (6.2, 2.5, 0.1)),
        ((3.05, 1.25, 0), (0.1, 2.5, 4.2)),
        ((-3.05, 1.25, 0), (0.1, 2.5, 4.2)),
    ):
        b.add_box(c, s, wall, grey)
    if ceiling:
        ceil = b.add_instance("ceiling", 0)
        b.add_box((0, 2.55, 0), (6.2, 0.1, 4.2), ceil, grey)
    if with_objects:
        chair = b.add_instance("chair", 0)
        b.add_box((1.5, 0.45, -1.0), (0.5, 0.9, 0.5), chair, red)
        couch = b.add_instance("couch", 0)
        b.add_box((-1.8, 0.4, 1.2), (1.8, 0.8, 0.8), couch, blue)
        plant = b.add_instance("plant", 0)
        b.add_cylinder((2.2, 0.5, 1.3), 0.25, 1.0, plant, green)
        tv = b.add_instance("tv", 0)
        b.add_box((-0.5, 1.3, -1.95), (1.0, 0.6, 0.08), tv, blue)
    return b.build()


@pytest.fixture(scope="session")
def room() -> Scene:
    return make_room()
