"""Matching a built map to the ground truth: IoU, over- and under-segmentation by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
from rooms import room

from simview.mapping.match import MapMatch, match_map
from simview.scene.types import Instance, Scene

BOXES = [
    ((-1.0, 0.25, -1.0), (0.5, 0.5, 0.5), (200, 30, 30)),
    ((1.0, 0.25, 1.0), (0.5, 0.5, 0.5), (30, 200, 30)),
]


def _relabel(gt: Scene, face_instance: np.ndarray) -> Scene:
    ids = sorted(set(face_instance.tolist()) - {0})
    inst = {i: Instance(i, "object", -1, f"{i:06X}", (0, 0, 0), (0, 0, 0), (0, 0, 0)) for i in ids}
    return dataclasses.replace(gt, face_instance=face_instance.astype(np.int32), instances=inst)


def test_identical_map_matches_everything_with_iou_one() -> None:
    gt = room(BOXES)
    m = match_map(_relabel(gt, gt.face_instance + 100), gt)
    assert all(m.built_to_gt[i + 100] == i for i in gt.instances)
    assert [g.best_iou for g in m.goals] == [1.0, 1.0]
    assert m.summary()["over_segmented"] == m.summary()["under_segmented"] == 0
    assert MapMatch.from_json(m.to_json()) == m


def test_split_and_merged_instances_are_counted() -> None:
    gt = room(BOXES)
    a, b = gt.ids_of(["chair"])
    fi = gt.face_instance.copy()
    fa = np.flatnonzero(fi == a)
    fi[fa[: len(fa) // 2]] = 900  # box a split in two (its faces are equal squares)
    fi[fi == b] = 0
    fi[np.flatnonzero(gt.face_instance == 1)] = 901  # the floor ...
    fi[gt.face_instance == b] = 901  # ... merged with box b
    m = match_map(_relabel(gt, fi), gt)
    ga, gb = m.goals
    assert ga.pieces == 2 and ga.best_iou == 0.5 and not ga.under
    assert gb.pieces == 0 and gb.under and gb.best_iou < 0.1
    s = m.summary()
    assert (s["over_segmented"], s["under_segmented"], s["missed"]) == (1, 1, 1)
