"""The built-map evaluation's scoring and tables (no fusion here: tests/mapping has that)."""

from __future__ import annotations

import numpy as np
import pytest

from simview.eval.built import to_ground_truth
from simview.eval.report import built_map_table, markdown_tables, segmentation_table
from simview.eval.scoring import PoolRanking
from simview.mapping.match import MapMatch


def test_rankings_become_ground_truth_ids() -> None:
    m = MapMatch({10: 3, 11: 3, 12: 0, 13: 7}, {}, ())
    rk = PoolRanking(np.array([[10, 13, -1], [12, 99, 11]]), np.full((2, 3), "", object))
    out = to_ground_truth(rk, m)
    assert out.ids.tolist() == [[3, 7, -1], [0, 0, 3]]  # unmatched -> 0 (never a query's id)
    assert out.crops is rk.crops


def _stat(v: float) -> dict:
    return {k: {"mean": v, "std": 0.01, "values": [v]} for k in ("map", "top1")}


def test_built_map_tables_sit_beside_the_ground_truth_rows() -> None:
    results = {
        "homes": ["h0"],
        "settings": {"trials": 1},
        "methods": [{"method": "SimView", "status": "ok", "per_home": {"h0": _stat(0.8)},
                     "average": _stat(0.8)}],
        "built_map": {
            "homes": ["h0"],
            "navigation": {"SimView": {"overall": {"episodes": 4, "success": 0.75, "spl": 0.7}}},
            "methods": [{"method": "SimView", "key": "s", "per_home": {"h0": _stat(0.5)},
                         "average": _stat(0.5)}],
            "segmentation": {"h0": {"goal_instances": 4, "mean_best_iou": 0.61,
                                    "over_segmented": 2, "under_segmented": 1, "missed": 0}},
            "maps": {"h0": {"frames": 10, "frames_fused": 8, "instances_per_category":
                            {"object": 30}, "fusion_frames_per_s": 4.0, "segment_seconds": 12.0}},
        },
    }  # fmt: skip
    t = built_map_table(results)
    assert t is not None
    assert t.rows == (
        ("SimView", "ground-truth map", "0.800 ± 0.010", "0.800 ± 0.010", "—", "—"),
        ("SimView", "built map", "0.500 ± 0.010", "0.500 ± 0.010", "0.750", "0.700"),
    )
    s = segmentation_table(results)
    assert s is not None and s.rows[0][:8] == ("h0", "30", "4", "0.610", "2", "1", "0", "8/10")
    md = markdown_tables({k: v for k, v in results.items()} | {"built_map": results["built_map"]})
    assert "built map" in md
    assert built_map_table({"methods": []}) is None and segmentation_table({}) is None


@pytest.mark.slow
def test_tiny_evaluation_on_the_built_map(tmp_path, monkeypatch, tiny_scene_dir):
    pytest.importorskip("open3d")
    from eval_helpers import TINY_VN

    from simview.eval.built import BuiltMapSettings
    from simview.eval.config import EvalConfig
    from simview.eval.run import evaluate

    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))
    cfg = EvalConfig().replace(**TINY_VN, nav=dict(enabled=True, per_instance=1))
    out = tmp_path / "report"
    res = evaluate([tiny_scene_dir], out, cfg, built_map=BuiltMapSettings(voxel=0.05)).results
    bm = res["built_map"]
    assert bm["homes"] == ["tinyhome"]
    assert {r["method"] for r in bm["methods"]} == {
        m["method"] for m in res["methods"] if m["status"] == "ok"
    }
    for r in bm["methods"]:
        v = r["per_home"]["tinyhome"]["map"]["values"]
        assert len(v) == 2 and all(0.0 <= x <= 1.0 for x in v)
    seg = bm["segmentation"]["tinyhome"]
    assert seg["goal_instances"] == 5 and 0.0 <= seg["mean_best_iou"] <= 1.0
    assert set(bm["navigation"]) and all(
        0.0 <= n["overall"]["success"] <= 1.0 for n in bm["navigation"].values()
    )
    md = (out / "tables.md").read_text()
    assert "Built map — retrieval" in md and "Built map — segmentation" in md
    work = out / "work" / "tinyhome"
    for d in ("frames/poses.json", "built-map/map.json", "built-obs/observations.parquet",
              "built-match.json"):  # fmt: skip
        assert (work / d).is_file(), d
