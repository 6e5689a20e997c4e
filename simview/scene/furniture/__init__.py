"""Parametrised furniture for the procedural homes: a palette, geometry primitives, builders.

Every object is built in its own local frame: metres, y up, origin on the floor at the centre of
its footprint, width along x, depth along z, **front facing +z** (the back goes against a wall).
A ``sample_*`` function draws a frozen parameter record from a generator; a ``build_*`` function
turns the record into :class:`Parts` deterministically, so two objects can share a shape and
differ only in fabric (``dataclasses.replace`` one material) or share a fabric and differ in shape.

Modules: :mod:`.palette` (materials), :mod:`.primitives` (rotations, :class:`Parts`),
:mod:`.sampling` (shared random draws) and the builders :mod:`.seating` (chairs, couches),
:mod:`.goal_objects` (beds, TVs, toilets, plants) and :mod:`.distractors` (everything else).
"""

from simview.scene.furniture.distractors import (
    CabinetParams,
    LampParams,
    ShelfParams,
    TableParams,
    build_bathtub,
    build_cabinet,
    build_fridge,
    build_lamp,
    build_picture,
    build_rug,
    build_shelf,
    build_sink,
    build_table,
    sample_cabinet,
    sample_lamp,
    sample_shelf,
    sample_table,
)
from simview.scene.furniture.goal_objects import (
    BedParams,
    PlantParams,
    ToiletParams,
    TvParams,
    build_bed,
    build_plant,
    build_toilet,
    build_tv,
    plant_radius,
    sample_bed,
    sample_plant,
    sample_toilet,
    sample_tv,
)
from simview.scene.furniture.palette import (
    MatSpec,
    Palette,
)
from simview.scene.furniture.primitives import (
    Parts,
    affine,
    rot_x,
    rot_y,
    rot_z,
)
from simview.scene.furniture.seating import (
    ChairParams,
    CouchParams,
    build_chair,
    build_couch,
    sample_chair,
    sample_couch,
)

__all__ = [
    "BedParams",
    "CabinetParams",
    "ChairParams",
    "CouchParams",
    "LampParams",
    "MatSpec",
    "Palette",
    "Parts",
    "PlantParams",
    "ShelfParams",
    "TableParams",
    "ToiletParams",
    "TvParams",
    "affine",
    "build_bathtub",
    "build_bed",
    "build_cabinet",
    "build_chair",
    "build_couch",
    "build_fridge",
    "build_lamp",
    "build_picture",
    "build_plant",
    "build_rug",
    "build_shelf",
    "build_sink",
    "build_table",
    "build_toilet",
    "build_tv",
    "plant_radius",
    "rot_x",
    "rot_y",
    "rot_z",
    "sample_bed",
    "sample_cabinet",
    "sample_chair",
    "sample_couch",
    "sample_lamp",
    "sample_plant",
    "sample_shelf",
    "sample_table",
    "sample_toilet",
    "sample_tv",
]
