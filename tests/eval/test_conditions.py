"""The query-condition and open-set scoring on hand-made score matrices (no encoder)."""

import numpy as np
import pytest
from eval_helpers import array_memory

from simview.eval.conditions import _best_region, _open_trial, _ranked
from simview.eval.report_conditions import condition_tables


def _memory():
    """Four instances, three views each, on four orthogonal axes (with a little spread)."""
    rng = np.random.default_rng(0)
    v = np.repeat(np.eye(8, dtype=np.float32)[:4], 3, axis=0) + 0.05 * rng.random((12, 8))
    return array_memory(v, np.repeat([1, 2, 3, 4], 3), {i: "chair" for i in (1, 2, 3, 4)})


def test_ranking_ties_go_to_the_lower_id_as_retrieval():
    ids = np.array([3, 5, 9])
    mat = np.array([[0.5, 0.9, 0.9], [0.7, 0.1, 0.7]])
    np.testing.assert_array_equal(_ranked(mat, ids, 2), [[5, 9], [3, 9]])


def test_best_region_is_the_max_over_each_querys_regions():
    m = _memory()
    q = np.asarray(m.vectors[[0, 4, 8, 11]], np.float32)
    got = _best_region(m, q, np.array([2, 1, 1]))
    assert got.shape == (3, 4)
    assert got[0].argmax() == 0 and got[0, 1] == pytest.approx(1.0, abs=1e-5)  # best of 2 regions
    assert got[1].argmax() == 2 and got[2].argmax() == 3


def test_open_trial_separates_in_home_from_removed_and_other_homes():
    m = _memory()
    own = np.asarray(m.vectors[[1, 4, 7, 10]], np.float32)  # one view of each instance
    true = np.array([1, 2, 3, 4])
    other = np.zeros((3, 8), np.float32)
    other[:, 6] = 1.0  # another home's objects: nothing like this home's
    mats = {"in:c": _best_region(m, own, np.ones(4, np.int64)),
            "out:c": _best_region(m, other, np.ones(3, np.int64))}  # fmt: skip
    r = _open_trial(m, mats, true, "c", np.array([3]))
    assert r["positives"] == 3 and r["negatives"] == 1 + 3
    assert r["auroc"] == 1.0 and r["precision"] == 1.0 and r["recall"] == 1.0
    assert r["found_right"] == 1.0
    # removing an instance removes its column: its own query now falls below the threshold
    assert mats["in:c"][2, [0, 1, 3]].max() < r["threshold"] < 1.0


def test_condition_tables_render_the_results_section():
    sec = {
        "conditions": ["rendered-crop", "phone-whole"],
        "settings": {
            "per_instance": 3,
            "seed": 0,
            "phone": {"seed": 0},
            "trials": 2,
            "removed_share": 0.25,
            "other_per_home": 20,
        },  # fmt: skip
        "methods": [
            {
                "method": "SimView",
                "homes": {
                    "h": {
                        "conditions": {"rendered-crop": {"map": 0.9}, "phone-whole": {"map": 0.5}}
                    }
                },
                "average": {"rendered-crop": {"map": 0.9}, "phone-whole": {"map": 0.5}},
                "open_set": {
                    "phone-whole": {
                        k: {"mean": 0.8, "std": 0.1}
                        for k in ("auroc", "precision", "recall", "found_right", "threshold")
                    }
                },
            }
        ],
    }
    tabs = condition_tables({"query_conditions": sec})
    assert [t[0] for t in tabs] == ["conditions", "conditions_homes", "open_set"]
    assert tabs[0][2] == ("Method", "rendered crop (paper)", "phone whole photo")
    assert tabs[0][3] == (("SimView", "0.900", "0.500"),)
    assert tabs[2][3][0][:3] == ("SimView", "phone whole photo", "0.800 ± 0.100")
    assert condition_tables({}) == []
