"""Pieces of the box scenes the tests build (importable from every test folder: pyproject's
``pythonpath = ["tests"]``)."""

from simview.scene.builder import MeshBuilder


def add_floor_and_walls(
    b: MeshBuilder, floor: int, wall: int, material: int, size: tuple[float, float] = (6.2, 4.2)
) -> None:
    """A floor slab (top at y = 0) and four 2.5 m walls, 0.1 m thick, inside a ``size`` (x, z) box.

    ``floor`` and ``wall`` are the instances the boxes belong to (made by the caller, so each
    scene keeps its own instance ids).
    """
    w, d = size
    b.add_box((0, -0.05, 0), (w, 0.1, d), floor, material)
    for c, s in (
        ((0, 1.25, -(d / 2 - 0.05)), (w, 2.5, 0.1)),
        ((0, 1.25, d / 2 - 0.05), (w, 2.5, 0.1)),
        ((w / 2 - 0.05, 1.25, 0), (0.1, 2.5, d)),
        ((-(w / 2 - 0.05), 1.25, 0), (0.1, 2.5, d)),
    ):
        b.add_box(c, s, wall, material)
