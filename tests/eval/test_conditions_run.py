"""Two tiny homes end to end: the four query conditions and the open set in the report."""

import json
import shutil

import numpy as np
import pytest
from eval_helpers import TINY

from simview.eval.config import EvalConfig
from simview.eval.run import evaluate


@pytest.mark.slow
def test_two_homes_report_conditions_and_open_set(tmp_path, monkeypatch, tiny_scene_dir):
    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))
    # the same room under two names: the code path of the open set, not its numbers
    a = shutil.copytree(tiny_scene_dir, tmp_path / "homes" / "home-a")
    b = shutil.copytree(tiny_scene_dir, tmp_path / "homes" / "home-b")
    tiny = {
        **TINY,
        "encoders": ("effnet-lite0",),
        "ari": dict(n_init=2, presets=(), pretrained=False),
    }
    cfg = EvalConfig().replace(**tiny, conditions=dict(per_instance=2, other_per_home=3))
    out = tmp_path / "report"
    res = evaluate([a, b], out, cfg).results
    qc = res["query_conditions"]
    assert [m["method"] for m in qc["methods"]] == [
        m["method"] for m in res["methods"] if m["status"] == "ok"
    ]
    for m in qc["methods"]:
        assert set(m["homes"]) == {"home-a", "home-b"}
        for cond in qc["conditions"]:
            assert 0.0 <= m["average"][cond]["map"] <= 1.0
        for cond in ("rendered-crop", "phone-whole"):
            s = m["open_set"][cond]
            assert 0.0 <= s["auroc"]["mean"] <= 1.0 and s["negatives"] > 0
    # the phone pool photographs the scored rows of the rendered one: JPEG images
    work = out / "work" / "home-a"
    photos = sorted((work / "queries-phone" / "images").iterdir())
    n = qc["methods"][0]["homes"]["home-a"]["conditions"]["phone-crop"]["queries"]
    assert len(photos) == n and all(p.suffix == ".jpg" for p in photos)
    assert {p.stem for p in photos} <= {p.stem for p in (work / "queries" / "images").iterdir()}
    md = (out / "tables.md").read_text()
    assert "Query conditions — mAP, average over homes" in md and "Not in this home" in md
    back = json.loads((out / "results.json").read_text())["query_conditions"]
    assert json.dumps(back, sort_keys=True) == json.dumps(qc, sort_keys=True)
    assert np.isfinite(qc["methods"][0]["average"]["phone-whole"]["map"])
