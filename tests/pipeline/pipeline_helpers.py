"""Helpers for the pipeline tests: a tiny lit room and small pipeline settings."""

from __future__ import annotations

import numpy as np
from scene_parts import add_floor_and_walls

from simview.observe.explore import ExploreConfig
from simview.pipeline import PipelineConfig
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material, Scene
from simview.train.config import FinetuneConfig


def make_room() -> Scene:
    """A 6 x 4 m room (floor top y = 0) with four objects."""
    b = MeshBuilder("room")
    grey = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    green = b.add_material(Material(np.array([40, 160, 60], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 200], np.uint8)))
    floor, wall, ceil = (b.add_instance(c, 0) for c in ("floor", "wall", "ceiling"))
    add_floor_and_walls(b, floor, wall, grey)
    b.add_box((0, 2.55, 0), (6.2, 0.1, 4.2), ceil, grey)
    b.add_box((1.5, 0.45, -1.0), (0.5, 0.9, 0.5), b.add_instance("chair", 0), red)
    b.add_box((-1.8, 0.4, 1.2), (1.8, 0.8, 0.8), b.add_instance("couch", 0), blue)
    b.add_cylinder((2.2, 0.5, 1.3), 0.25, 1.0, b.add_instance("plant", 0), green)
    b.add_box((-0.5, 1.3, -1.95), (1.0, 0.6, 0.08), b.add_instance("tv", 0), blue)
    return b.build()


def small_config(**kw: object) -> PipelineConfig:
    """Small settings: ~40 crops at 160x120, 2 epochs of a 2-view bank."""
    base: dict[str, object] = {
        "explore": ExploreConfig(
            spacing=0.5, headings=4, width=160, height=120, max_points=12, workers=2
        ),
        "finetune": FinetuneConfig(epochs=2, bank_size=2, max_per_instance=8, batch_size=8),
        "prune": None,
        "batch_size": 16,
    }
    return PipelineConfig(**{**base, **kw})  # type: ignore[arg-type]
