"""Segmentation of fused rooms: structure apart, separated and touching objects recovered."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rooms import record, room

from simview.mapping.build import MapConfig, build_map
from simview.mapping.fusion import FusionConfig
from simview.mapping.match import match_map
from simview.mapping.segment import felzenszwalb
from simview.scene.hm3d_io import load_scene
from simview.scene.types import Scene

CFG = MapConfig(fusion=FusionConfig(voxel=0.04, keyframe_distance=0))
SEPARATED = [
    ((-1.0, 0.25, -1.0), (0.5, 0.5, 0.5), (200, 30, 30)),
    ((1.0, 0.4, -0.8), (0.6, 0.8, 0.4), (30, 160, 40)),
    ((0.0, 0.3, 1.1), (0.8, 0.6, 0.5), (40, 60, 200)),
]
#: a dark "TV" standing on a dark "cabinet" of the same colour: split by the support rule only
STACKED = [
    ((0.0, 0.3, 0.0), (1.0, 0.6, 0.5), (40, 40, 45)),
    ((0.0, 0.85, 0.0), (0.6, 0.5, 0.1), (40, 40, 45)),
]
TOUCHING = [
    ((-0.3, 0.25, 0.0), (0.6, 0.5, 0.6), (200, 30, 30)),
    ((0.3, 0.4, 0.0), (0.6, 0.8, 0.6), (40, 60, 200)),
]


def _built(boxes: list, tmp: Path) -> tuple[Scene, Scene]:
    gt = room(boxes)
    frames = record(gt, tmp / "frames", spacing=1.5, headings=6)
    build_map(frames, tmp / "map", CFG)
    return load_scene(tmp / "map"), gt


@pytest.mark.slow
@pytest.mark.parametrize(
    "boxes", [SEPARATED, TOUCHING, STACKED], ids=["separated", "touching", "stacked"]
)
def test_each_object_is_recovered(boxes: list, tmp_path: Path) -> None:
    built, gt = _built(boxes, tmp_path)
    m = match_map(built, gt)
    assert len(m.goals) == len(boxes)
    best = [g.best_built for g in m.goals]
    assert len(set(best)) == len(boxes), best  # one built instance per box, none shared
    for g in m.goals:
        assert g.best_iou >= 0.6, g
        assert built.category_of(g.best_built) == "object"
        assert not g.under, g
    cats = {ins.category for ins in built.instances.values()}
    assert {"floor", "wall", "ceiling", "object"} <= cats
    # structure is matched to structure
    for iid, ins in built.instances.items():
        if ins.category in ("floor", "wall", "ceiling") and m.coverage.get(iid, 0) > 0.5:
            assert gt.category_of(m.built_to_gt[iid]) == ins.category


def test_felzenszwalb_cuts_the_heavy_edge_of_a_chain() -> None:
    # two tight clusters joined by one heavy edge: two segments
    pairs = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])
    w = np.array([0.0, 0.001, 5.0, 0.0, 0.002])
    lab = felzenszwalb(6, pairs, w, k=0.5, min_size=1)
    assert lab.tolist() == [0, 0, 0, 1, 1, 1]
    # a huge k merges everything; min_size merges small components into neighbours
    assert felzenszwalb(6, pairs, w, k=100.0, min_size=1).tolist() == [0] * 6
    assert felzenszwalb(6, pairs, w, k=0.5, min_size=4).tolist() == [0] * 6
