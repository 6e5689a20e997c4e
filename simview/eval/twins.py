"""Identical objects of a home: instances of one category built from the same model.

A Sweet Home 3D home (docs/assets.md) names each library model's materials
``sh3d:<catalog id>|<material>``, so the catalog ids of an instance's triangles say which model
it is. Instances of one category with the same set of catalog ids are an *identical set* (the
four to six chairs of a dining set, a pair of nightstands): a tight crop of one is the same
picture as a crop of another, only their surroundings tell them apart (docs/context.md). No
torch.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from simview.scene.types import Scene

__all__ = ["MODEL_PREFIX", "identical_sets", "instance_models"]

#: Prefix of a library model's material names (:mod:`simview.scene.assets.pieces`).
MODEL_PREFIX = "sh3d:"


def instance_models(scene: Scene) -> dict[int, frozenset[str]]:
    """Instance id → the catalog ids of the library models its triangles use (may be empty)."""
    names = [m.name for m in scene.materials]
    model_of = np.array(
        [
            n.split("|", 1)[0][len(MODEL_PREFIX) :] if n.startswith(MODEL_PREFIX) else ""
            for n in names
        ],
        dtype=object,
    )
    out: dict[int, set[str]] = defaultdict(set)
    pairs = np.unique(np.stack([scene.face_instance, scene.face_material], axis=1), axis=0)
    for iid, mat in pairs.tolist():
        if iid > 0 and model_of[mat]:
            out[int(iid)].add(str(model_of[mat]))
    return {i: frozenset(out.get(i, set())) for i in scene.instances}


def identical_sets(scene: Scene) -> dict[int, int]:
    """Instance id → set number, for instances that share category and model with another.

    Instances made of no library model (procedural pieces) are never identical here.
    Sets are numbered 0, 1, … in order of their smallest instance id.
    """
    groups: dict[tuple[str, frozenset[str]], list[int]] = defaultdict(list)
    for iid, models in instance_models(scene).items():
        if models:
            groups[(scene.instances[iid].category, models)].append(iid)
    sets = sorted(sorted(g) for g in groups.values() if len(g) > 1)
    return {iid: k for k, g in enumerate(sets) for iid in g}
