"""The 3D semantic map: types, HM3D-layout I/O, procedural homes, importers."""

from simview.scene.types import (
    GOAL_CATEGORIES,
    STRUCTURAL,
    Instance,
    Material,
    Scene,
    instance_geometry,
)

__all__ = ["GOAL_CATEGORIES", "STRUCTURAL", "Instance", "Material", "Scene", "instance_geometry"]
