"""Scenes of the observe tests: a small box room (6 x 4 m, floor top at y = 0, walls, ceiling,
four goal objects) and a two-storey house.

A module of its own (not conftest.py), so tests import it by a name no other test folder uses.
"""

import numpy as np
from scene_parts import add_floor_and_walls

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
    add_floor_and_walls(b, floor, wall, grey)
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


#: Floor heights of :func:`make_two_storey`: the ground floor's top and the upper floor's top.
STOREY_FLOORS = (0.0, 2.7)


def make_two_storey() -> Scene:
    """Two storeys: a 6 x 4 m ground floor (x in [-3, 3]) and a 3 x 4 m upper floor over its
    half x < 0 (floor top at y = 2.7, on a slab over the ground floor's ceiling), no stairs.

    A chair and a couch stand on the ground floor, a chair and a bed upstairs.
    """
    b = MeshBuilder("two-storey")
    grey = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 200], np.uint8)))

    def storey(y0: float, x0: float, x1: float, region: int) -> None:
        cx, w = (x0 + x1) / 2, x1 - x0
        floor = b.add_instance("floor", region)
        b.add_box((cx, y0 - 0.05, 0), (w + 0.2, 0.1, 4.2), floor, grey)
        wall = b.add_instance("wall", region)
        for c, s in (
            ((cx, y0 + 1.25, -2.05), (w + 0.2, 2.5, 0.1)),
            ((cx, y0 + 1.25, 2.05), (w + 0.2, 2.5, 0.1)),
            ((x1 + 0.05, y0 + 1.25, 0), (0.1, 2.5, 4.2)),
            ((x0 - 0.05, y0 + 1.25, 0), (0.1, 2.5, 4.2)),
        ):
            b.add_box(c, s, wall, grey)
        ceil = b.add_instance("ceiling", region)
        b.add_box((cx, y0 + 2.55, 0), (w + 0.2, 0.1, 4.2), ceil, grey)

    storey(STOREY_FLOORS[0], -3.0, 3.0, 0)
    storey(STOREY_FLOORS[1], -3.0, 0.0, 1)
    chair = b.add_instance("chair", 0)
    b.add_box((1.5, 0.45, -1.0), (0.5, 0.9, 0.5), chair, red)
    couch = b.add_instance("couch", 0)
    b.add_box((1.8, 0.4, 1.2), (1.8, 0.8, 0.8), couch, blue)
    chair_up = b.add_instance("chair", 1)
    b.add_box((-1.5, 2.7 + 0.45, -1.0), (0.5, 0.9, 0.5), chair_up, red)
    bed = b.add_instance("bed", 1)
    b.add_box((-1.6, 2.7 + 0.3, 1.0), (1.4, 0.6, 1.8), bed, blue)
    return b.build()
