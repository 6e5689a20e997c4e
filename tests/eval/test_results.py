import math
from pathlib import Path

import numpy as np
import pytest

from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.config import EvalConfig, settings_record
from simview.eval.homes import HomeSource
from simview.eval.metrics import score_rankings
from simview.eval.plan import MethodPlan
from simview.eval.report import read_results, write_report
from simview.eval.results import build_results
from simview.eval.scoring import AriScore, HomeScores, MethodScores

CATS = {1: "chair", 2: "chair", 3: "tv"}
HOMES = ["h0", "h1"]
TOP = ["format", "created", "simview_version", "machine", "settings", "protocol",
       "differences_from_paper", "homes", "home_sources", "instances_short_of_queries",
       "methods", "ari", "figures", "timings"]  # fmt: skip


def _scores(seed):
    rng = np.random.default_rng(seed)
    true = np.repeat([1, 2, 3], 4)
    return score_rankings(true, np.array([rng.permutation([1, 2, 3]) for _ in true]), CATS)


def _home(k, ari):
    trials = (_scores(2 * k), _scores(2 * k + 1))
    return HomeScores(
        home=HOMES[k],
        short={3: 1} if k == 1 else {},
        methods={"m": MethodScores(trials, 0.01 * (k + 1))},
        ari=ari,
    )


def test_results_document_has_the_format_keys_and_the_scores(tmp_path):
    ok = MethodPlan("m", "model (pretrained)", "Arch", "model", "pretrained", "ok")
    missing = MethodPlan("x", "big (pretrained)", "", "big", "pretrained", "missing", "weights")
    scores = [
        _home(0, {"model (pretrained)": AriScore(0.5, 0.4), "model, preset b": AriScore(1, 1)}),
        _home(1, {"model (pretrained)": AriScore(0.7, float("nan"))}),
    ]
    sources = [HomeSource(h, Path(f"/homes/{h}"), None, None, None) for h in HOMES]
    cfg = EvalConfig(trials=2)
    res = build_results(cfg, sources, [ok, missing], [], [], scores, {}, {"score": 1.0},
                        {"demo_seeds": [0, 1]})  # fmt: skip
    doc = res.to_json()
    assert list(doc) == TOP  # no verification / navigation without their rows
    assert doc["settings"] == {**settings_record(cfg), "demo_seeds": [0, 1]}
    assert doc["homes"] == HOMES and doc["home_sources"]["h1"] == "/homes/h1"
    assert doc["instances_short_of_queries"] == {"h1": {"3": 1}}
    row, miss = doc["methods"]
    assert list(row) == ["method", "arch", "encoder", "kind", "status", "note", "per_home",
                         "average", "ap_trial0", "latency_ms"]  # fmt: skip
    per = {h: list(s.methods["m"].trials) for h, s in zip(HOMES, scores, strict=True)}
    assert row["per_home"]["h1"] == trial_stat(per["h1"]) and row["average"] == average_stat(per)
    assert row["ap_trial0"]["h0"] == {str(k): v for k, v in per["h0"][0].ap.items()}
    assert row["latency_ms"] == {"per_home": {"h0": 10.0, "h1": 20.0}, "mean": 15.0}
    assert miss == {"method": "big (pretrained)", "arch": "", "encoder": "big",
                    "kind": "pretrained", "status": "missing", "note": "weights",
                    "per_home": {}, "average": None}  # fmt: skip
    # ARI: rows in first-seen order; a row missing a home is partial, NaN ignored in the mean
    pre, fin = doc["ari"]["rows"]
    assert pre["status"] == "ok" and pre["average"]["train"] == pytest.approx(0.6)
    assert pre["average"]["test"] == pytest.approx(0.4)
    assert fin["status"] == "partial" and math.isnan(fin["average"]["train"])
    assert doc["ari"]["split_seed"] == 0
    write_report(doc, tmp_path)
    assert read_results(tmp_path)["methods"][0]["average"] == row["average"]
    # no ARI rows: ari is None
    no_ari = [_home(0, {}), _home(1, {})]
    assert build_results(cfg, sources, [ok], [], [], no_ari, {}, {}).to_json()["ari"] is None


def test_identical_sets_go_into_results_and_the_report(tmp_path):
    from simview.eval.report import fmt_mean_std, markdown_tables
    from simview.eval.scoring import IdenticalSetScores

    ok = MethodPlan("m", "model (pretrained)", "Arch", "model", "pretrained", "ok")
    ctx = MethodPlan("c", "SimView (model, preset b)", "Arch", "sv", "simview", "ok")

    def home(k, with_sets):
        trials = (_scores(2 * k), _scores(2 * k + 1))
        same = IdenticalSetScores(2, (_scores(7), _scores(8)), (_scores(9), _scores(10)))
        with_ctx = IdenticalSetScores(
            2, (_scores(1), _scores(2)), (_scores(3), _scores(4)),
            (_scores(5), _scores(6)), (_scores(7), _scores(8)),
        )  # fmt: skip
        return HomeScores(
            home=HOMES[k],
            short={},
            methods={
                "m": MethodScores(trials, 0.01, same if with_sets else None),
                "c": MethodScores(trials, 0.01, with_ctx if with_sets else None),
            },
            ari={},
        )

    sources = [HomeSource(h, Path(f"/homes/{h}"), None, None, None) for h in HOMES]
    cfg = EvalConfig(trials=2)
    # h1 has no identical set among its goals: the average is h0's alone
    doc = build_results(cfg, sources, [ok, ctx], [], [], [home(0, True), home(1, False)],
                        {}, {}).to_json()  # fmt: skip
    m, c = doc["methods"]
    assert m["identical_sets"]["goals"] == {"h0": 2}
    assert list(m["identical_sets"]["per_home"]["h0"]) == ["twins", "others"]
    assert m["identical_sets"]["per_home"]["h0"]["twins"] == trial_stat([_scores(7), _scores(8)])
    assert m["identical_sets"]["average"]["twins"] == average_stat({"h0": [_scores(7), _scores(8)]})
    assert list(c["identical_sets"]["average"]) == [
        "twins", "others", "twins_object", "others_object",
    ]  # fmt: skip
    md = markdown_tables(doc)
    assert "h0 2" in md
    table = next(t for t in md.split("### ") if t.startswith("Table II on identical objects"))
    row = next(line for line in table.splitlines() if line.startswith("| model (pretrained) |"))
    cells = [x.strip() for x in row.strip("|").split("|")]
    assert cells[2] == fmt_mean_std(m["identical_sets"]["average"]["twins"]["same_category"])
    assert cells[5] == fmt_mean_std(m["identical_sets"]["average"]["others"]["map"])
    # a ranking with context: its object-only row first, then object + context
    labels = [line.split("|")[1].strip() for line in table.splitlines() if "SimView (" in line]
    assert labels == [
        "SimView (model, preset b) — object only",
        "SimView (model, preset b) — object + context",
    ]
    # no home with a set: no key, no table
    plain = build_results(cfg, sources, [ok], [], [], [home(0, False), home(1, False)],
                          {}, {}).to_json()  # fmt: skip
    assert "identical_sets" not in plain["methods"][0]
    assert "Table II on identical objects" not in markdown_tables(plain)
