"""Report: latency column, verification rows / table and the navigation table."""

import numpy as np
import pytest

from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.metrics import score_rankings
from simview.eval.report import fmt_mean_std, read_results, write_report
from simview.nav.navigate import summary

CATS = {1: "chair", 2: "chair", 3: "tv"}
HOMES = ["h0", "h1"]


def _scores(seed, n=4):
    rng = np.random.default_rng(seed)
    true = np.repeat([1, 2, 3], n)
    ranked = np.array([rng.permutation([1, 2, 3]) for _ in true])
    return score_rankings(true, ranked, CATS)


def _nav_records(seed, n):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        ok = bool(rng.random() < 0.6)
        short = float(rng.uniform(1.5, 8))
        path = short * float(rng.uniform(1, 1.5))
        out.append(
            {
                "success": ok,
                "spl": short / path if ok else 0.0,
                "final_distance": float(rng.uniform(0, 3)),
                "retrieved_correct": ok,
                "latency_s": float(rng.uniform(0.05, 0.2)),
            }
        )
    return out


def _cells(md: str, section: str, prefix: str) -> list[list[str]]:
    part = md.split(f"### {section}")[1].split("\n### ")[0]
    return [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in part.splitlines()
        if line.startswith(f"| {prefix}")
    ]


@pytest.fixture
def results():
    a = {h: [_scores(2 * k), _scores(2 * k + 1)] for k, h in enumerate(HOMES)}
    v = {h: _scores(10 + k, n=2) for k, h in enumerate(HOMES)}
    b = {h: _scores(20 + k, n=2) for k, h in enumerate(HOMES)}
    recs = {
        m: {h: _nav_records(30 + 3 * i + k, 7 + k) for k, h in enumerate(HOMES)}
        for i, m in enumerate(("SimView", "SimView + verification"))
    }
    return {
        "homes": HOMES,
        "settings": {"trials": 2},
        "methods": [
            {
                "method": "SimView",
                "arch": "EfficientNet-Lite0",
                "status": "ok",
                "per_home": {h: trial_stat(a[h]) for h in HOMES},
                "average": average_stat(a),
                "latency_ms": {"per_home": {"h0": 40.0, "h1": 44.0}, "mean": 42.0},
            },
            {
                "method": "SimView + verification",
                "arch": "EfficientNet-Lite0 + ALIKED + LightGlue",
                "kind": "verify",
                "status": "ok",
                "per_home": {h: trial_stat([v[h]]) for h in HOMES},
                "average": average_stat({h: [v[h]] for h in HOMES}),
                "subset": {"queries_per_instance": 2, "seed": 0, "n_queries": {"h0": 6, "h1": 6}},
                "baseline": {
                    "method": "SimView",
                    "per_home": {h: trial_stat([b[h]]) for h in HOMES},
                    "average": average_stat({h: [b[h]] for h in HOMES}),
                },
                "latency_ms": {"per_home": {"h0": 4000.0, "h1": 5000.0}, "mean": 4500.0},
            },
        ],
        "verification": {
            "top_n": 5,
            "per_instance": 3,
            "lambda": 1.0,
            "cap": 50,
            "features": "aliked",
            "queries_per_instance": 2,
            "seed": 0,
        },  # fmt: skip
        "navigation": {
            "per_instance": 3,
            "methods": [
                {
                    "method": m,
                    "per_home": {h: summary(recs[m][h]) for h in HOMES},
                    "overall": summary(recs[m]["h0"] + recs[m]["h1"]),
                }
                for m in recs
            ],
            "definitions": {"success": "within 1 m", "spl": "S l / max(p, l)"},
        },
        "figures": {},
    }


def test_verification_and_navigation_tables_are_the_numbers_of_results_json(tmp_path, results):
    paths = write_report(results, tmp_path)
    back = read_results(tmp_path)
    md = paths["tables"].read_text()
    plain, ver = back["methods"]
    # Table I: mean ± std for trial rows, the bare value (†) for the subset row; latency column
    (row,) = _cells(md, "Table I", "SimView |")
    assert row[2:] == [
        fmt_mean_std(plain["per_home"]["h0"]["map"]),
        fmt_mean_std(plain["per_home"]["h1"]["map"]),
        fmt_mean_std(plain["average"]["map"]),
        "42.0",
    ]
    (row,) = _cells(md, "Table I", "SimView + verification †")
    assert row[2:] == [
        f"{ver['per_home']['h0']['map']['mean']:.3f}",
        f"{ver['per_home']['h1']['map']['mean']:.3f}",
        f"{ver['average']['map']['mean']:.3f}",
        "4500.0",
    ]
    assert "±" not in " ".join(row)
    # verification table: verified vs embedding-only on the same queries, per home
    (row,) = _cells(md, "Keypoint verification", "SimView + verification")
    base = ver["baseline"]
    assert row[1] == "SimView"
    assert row[2:6] == [
        f"{ver['per_home']['h0']['map']['mean']:.3f}",
        f"{base['per_home']['h0']['map']['mean']:.3f}",
        f"{ver['per_home']['h1']['map']['mean']:.3f}",
        f"{base['per_home']['h1']['map']['mean']:.3f}",
    ]
    assert row[6:] == [
        f"{ver['average']['map']['mean']:.3f}",
        f"{base['average']['map']['mean']:.3f}",
        "4500.0",
        "42.0",
    ]
    # navigation: one row per (method, home) + the pooled row, SR / SPL / distance / latency
    for m in back["navigation"]["methods"]:
        rows = _cells(md, "Navigation", f"{m['method']} |")
        assert [r[1] for r in rows] == [*HOMES, "all homes"]
        for r, s in zip(rows, [*(m["per_home"][h] for h in HOMES), m["overall"]], strict=True):
            assert r[2:] == [
                str(s["episodes"]),
                f"{s['success']:.3f}",
                f"{s['spl']:.3f}",
                f"{s['final_distance']:.2f}",
                f"{s['retrieval_top1']:.3f}",
                f"{s['latency_ms']:.1f}",
            ]
        # the pooled row weights homes by their episodes (7 and 8), not a mean of the two
        n0, n1 = m["per_home"]["h0"]["episodes"], m["per_home"]["h1"]["episodes"]
        sr = (m["per_home"]["h0"]["success"] * n0 + m["per_home"]["h1"]["success"] * n1) / (n0 + n1)
        assert m["overall"]["success"] == pytest.approx(sr)
    html = paths["report"].read_text()
    assert 'id="navigation"' in html and 'id="verification_map"' in html
