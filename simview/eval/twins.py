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

from simview.eval.metrics import sample_queries, score_rankings
from simview.scene.types import Scene

__all__ = ["MODEL_PREFIX", "identical_sets", "instance_models", "twin_scores"]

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


def twin_scores(
    ranked: np.ndarray,
    pool_ids: np.ndarray,
    cats: dict[int, str],
    twins: dict[int, int],
    trials: int,
    per_trial: int,
    seed: int,
) -> dict[str, float]:
    """Table II shares of given rankings, the mean over ``trials`` draws of K queries.

    Args:
        ranked: (Q, instances) ids, best first, one row per pool query.
        pool_ids: (Q,) goal instance of each pool query.
        cats: instance id → category.
        twins: :func:`identical_sets` of the home.
        trials: draws (:func:`simview.eval.metrics.sample_queries`).
        per_trial: queries per instance in a draw (K).
        seed: draw t is seeded ``seed + t``.

    Returns:
        ``{part}.{metric}`` for part in all / twins (goals in an identical set) / others and
        metric in map, top1, same_category, other_category, twin (the top-1 is another member
        of the goal's identical set), queries; rounded to 4 digits.
    """
    out: dict[str, list[float]] = {}
    for t in range(trials):
        rows = sample_queries(pool_ids, per_trial, seed + t)
        in_set = np.asarray([int(i) in twins for i in pool_ids[rows]])
        for part, sel in (("all", rows), ("twins", rows[in_set]), ("others", rows[~in_set])):
            if not len(sel):
                continue
            s = score_rankings(pool_ids[sel], ranked[sel], cats)
            top = ranked[sel, 0]
            twin = np.mean(
                [
                    int(g) in twins and twins.get(int(a)) == twins[int(g)] and a != g
                    for g, a in zip(pool_ids[sel], top, strict=True)
                ]
            )
            for k, v in (
                ("map", s.map),
                ("top1", s.top_k[1]),
                ("same_category", s.errors.same_category),
                ("other_category", s.errors.other_category),
                ("twin", float(twin)),
                ("queries", float(len(sel))),
            ):
                out.setdefault(f"{part}.{k}", []).append(float(v))
    return {k: round(float(np.mean(v)), 4) for k, v in out.items()}
