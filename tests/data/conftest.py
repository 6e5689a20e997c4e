"""Small scenes for the importer tests, written in the HM3D layout."""

from pathlib import Path

import numpy as np
import pytest
from scene_parts import add_floor_and_walls

from simview.scene.builder import MeshBuilder
from simview.scene.hm3d_io import write_scene
from simview.scene.types import Material, Scene


def make_room() -> Scene:
    """5x4 m room, red chair (id 3) at x,z = (1, -1), blue couch (id 4) at (-1, 1)."""
    b = MeshBuilder("tinyroom")
    grey = b.add_material(Material(np.array([170, 170, 160], np.uint8)))
    red = b.add_material(Material(np.array([210, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 210], np.uint8)))
    floor = b.add_instance("floor", 0)
    wall = b.add_instance("wall", 0)
    add_floor_and_walls(b, floor, wall, grey, (5.2, 4.2))
    chair = b.add_instance("chair", 0)
    b.add_box((1.0, 0.45, -1.0), (0.5, 0.9, 0.5), chair, red)
    couch = b.add_instance("couch", 1)
    b.add_box((-1.0, 0.4, 1.0), (1.4, 0.8, 0.7), couch, blue)
    return b.build()


@pytest.fixture(scope="session")
def room_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_scene(make_room(), tmp_path_factory.mktemp("room"))


@pytest.fixture(scope="session")
def room(room_dir: Path) -> Scene:
    from simview.scene.hm3d_io import load_scene

    return load_scene(room_dir)
