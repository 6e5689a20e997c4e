"""``simview evaluate --verify --navigate`` on the tiny home, with a fake keypoint matcher."""

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from eval_helpers import TINY_VN as TINY
from eval_helpers import VERIFY_NAV
from PIL import Image

from simview.cli.main import main
from simview.errors import SimViewError
from simview.eval.config import EvalConfig
from simview.eval.metrics import score_rankings
from simview.eval.pool import read_pool, verification_subset
from simview.eval.report import fmt_mean_std
from simview.eval.run import evaluate
from simview.eval.verification import SubsetRanking
from simview.verify import keypoints
from simview.verify.keypoints import Features, MatcherStats, PairResult

CFG = EvalConfig().replace(**TINY, **VERIFY_NAV)


class FakeKeypointMatcher:
    """KeypointMatcher's interface; inliers from the two images' mean colours (deterministic)."""

    def __init__(self, cfg=None, cache_dir=None) -> None:
        self.stats = MatcherStats()

    def features(self, image) -> Features:
        a = image if isinstance(image, np.ndarray) else np.asarray(Image.open(image).convert("RGB"))
        self.stats.extracted += 1
        m = a.reshape(-1, 3).mean(axis=0).astype(np.float32)
        return Features(m[None, :2].copy(), m[None], (a.shape[1], a.shape[0]))

    def match(self, f0: Features, f1: Features) -> PairResult:
        self.stats.pairs += 1
        d = float(np.abs(f0.descriptors - f1.descriptors).sum())
        return PairResult(60, max(0, 60 - int(d)))

    def inliers(self, query, crop) -> int:
        return self.match(self.features(query), self.features(crop)).inliers

    def describe(self):
        return {"fake": True}


def fake_inliers(q: str, c: str) -> int:
    m = FakeKeypointMatcher()
    return m.inliers(q, c)


@pytest.fixture(scope="module")
def run_vn(tmp_path_factory, tiny_scene_dir):
    out = tmp_path_factory.mktemp("verify-nav") / "report"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(keypoints, "KeypointMatcher", FakeKeypointMatcher)
        res = evaluate([tiny_scene_dir], out, CFG).results
        t1 = json.loads((out / "timings.json").read_text())
        again = evaluate([tiny_scene_dir], out, CFG, overwrite=True)
    t2 = json.loads((out / "timings.json").read_text())
    return out, res, again.results, t1, t2


def _rows(md: str, section: str) -> list[list[str]]:
    part = md.split(f"### {section}")[1].split("\n### ")[0]
    return [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in part.splitlines()
        if line.startswith("| ") and not line.startswith("| Method")
    ]


@pytest.mark.slow
def test_navigation_table_equals_results_json_and_the_runs(run_vn):
    from simview.nav.navigate import read_run, summary

    out, res, _, _, _ = run_vn
    back = json.loads((out / "results.json").read_text())
    nav = back["navigation"]
    assert [m["method"] for m in nav["methods"]] == [
        "effnet-lite0 (pretrained)",
        "SimView (effnet-lite0, preset b)",
        "SimView (effnet-lite0, preset b) + verification",
    ]
    n_eps = nav["episodes"]["tinyhome"]["episodes"]
    assert n_eps >= 2
    rows = _rows((out / "tables.md").read_text(), "Navigation")
    assert len(rows) == 2 * len(nav["methods"])
    for m in nav["methods"]:
        _, recs = read_run(Path(m["runs"]["tinyhome"]))
        assert len(recs) == n_eps
        assert m["per_home"]["tinyhome"] == pytest.approx(summary(recs))
        assert m["overall"] == pytest.approx(summary(recs))  # one home: pooled = that home
        s = m["overall"]
        assert 0.0 <= s["spl"] <= s["success"] <= 1.0 and s["latency_ms"] > 0
        mine = [r for r in rows if r[0] == m["method"]]
        assert [r[1] for r in mine] == ["tinyhome", "all homes"]
        for r in mine:
            assert r[2:] == [
                str(s["episodes"]),
                f"{s['success']:.3f}",
                f"{s['spl']:.3f}",
                f"{s['final_distance']:.2f}",
                f"{s['retrieval_top1']:.3f}",
                f"{s['latency_ms']:.1f}",
            ]
    # episode maps: at most one success and one failure per method, embedded in the report
    maps = [k for k in back["figures"] if k.startswith("nav-")]
    assert 1 <= len(maps) <= 2 * len(nav["methods"])
    for k in maps:
        assert (out / back["figures"][k]["path"]).is_file()
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(back["figures"])
    assert 'id="navigation"' in html


@pytest.mark.slow
def test_verification_rows_scored_on_one_subset_beside_the_embedding(run_vn, tiny_scene_dir):
    from simview.memory.retrieve import retrieve
    from simview.memory.store import Memory
    from simview.verify.rerank import VerifyConfig, ranked_ids, verify_rankings

    out, res, _, _, _ = run_vn
    w = out / "work" / "tinyhome"
    pool = read_pool(w / "queries")
    sub = verification_subset(pool, CFG)
    n_inst = len(np.unique(pool.instance_id))
    assert len(sub) == n_inst  # 1 query per instance
    by = {m["method"]: m for m in res["methods"]}
    assert {m["kind"] for m in res["methods"] if m.get("subset")} == {"verify", "keypoints"}
    for label, mem_key in (
        ("effnet-lite0 (pretrained)", "effnet-lite0"),
        ("SimView (effnet-lite0, preset b)", "simview-effnet-lite0-b-s0"),
    ):
        row = by[f"{label} + verification"]
        assert row["subset"]["n_queries"] == {"tinyhome": len(sub)}
        assert row["baseline"]["method"] == label
        mem = Memory.load(w / "memory" / mem_key)
        q = np.load(w / "qfeat" / f"{mem_key}.npy")
        cats = {i: r.category for i, r in mem.instances.items()}
        glob = retrieve(mem, q[sub], top_k=1, n_instances=5)
        emb = score_rankings(pool.instance_id[sub], ranked_ids(glob, 5), cats)
        assert row["baseline"]["per_home"]["tinyhome"]["map"]["mean"] == pytest.approx(emb.map)
        # the verified ranking is verify_rankings with the same (fake) matcher, re-scored
        ver = verify_rankings(mem, list(pool.crop[sub]), q[sub], glob, VerifyConfig(),
                              FakeKeypointMatcher())  # fmt: skip
        saved = SubsetRanking.load(w / "verify" / f"{mem_key.rsplit('-s0', 1)[0]}_verify.json")
        assert np.array_equal(saved.ids, ranked_ids(ver, 5))
        got = score_rankings(pool.instance_id[sub], saved.ids, cats)
        assert row["per_home"]["tinyhome"]["map"]["mean"] == pytest.approx(got.map)
        # latency: embedding + verification, more than the embedding row's own
        assert row["latency_ms"]["mean"] > by[label]["latency_ms"]["mean"] > 0
    kp = by["keypoints (GOAT/Mod-IIN-style)"]
    assert kp["baseline"]["method"] == "SimView (effnet-lite0, preset b)"
    assert kp["latency_ms"]["mean"] > 0
    # Table I shows every row with its latency; subset rows without ± and marked †
    md = (out / "tables.md").read_text()
    t1 = {r[0]: r for r in _rows(md, "Table I")}
    for m in json.loads((out / "results.json").read_text())["methods"]:
        label = m["method"] + (" †" if m.get("subset") else "")
        cells = t1[label]
        want = m["average"]["map"]
        assert cells[3] == (f"{want['mean']:.3f}" if m.get("subset") else fmt_mean_std(want))
        assert cells[4] == f"{m['latency_ms']['mean']:.1f}"


@pytest.mark.slow
def test_rerun_reuses_verification_and_navigation(run_vn):
    _, res, again, t1, t2 = run_vn
    stages = {"verify", "keypoints", "episodes", "navigate", "navigate-verify"}
    assert stages <= {s["stage"] for s in t1["stages"]}
    assert all(not s["cached"] for s in t1["stages"] if s["stage"] in stages)
    assert all(s["cached"] for s in t2["stages"] if s["stage"] in stages)
    strip = [{k: v for k, v in m.items() if k != "latency_ms"} for m in res["methods"]]
    assert strip == [{k: v for k, v in m.items() if k != "latency_ms"} for m in again["methods"]]
    assert res["navigation"]["methods"] == again["navigation"]["methods"]


def test_navigate_needs_the_scene(tmp_path):
    w = tmp_path / "w"
    for sub in ("explore", "queries"):
        d = w / sub
        d.mkdir(parents=True)
        tab = {"obs_id": [0], "instance_id": [1], "crop": ["crops/a.png"]}
        name = "observations.parquet" if sub == "explore" else "queries.parquet"
        pq.write_table(pa.table(tab), d / name)
        (d / "instances.json").write_text(json.dumps({"scene": "x", "scene_dir": None}))
    with pytest.raises(SimViewError, match="--navigate needs each home's scene"):
        cfg = EvalConfig(encoders=("effnet-lite0",)).replace(nav={"enabled": True})
        evaluate([w], tmp_path / "r", cfg)


def test_cli_verify_and_navigate_flags_map_onto_the_config():
    from simview.cli.evaluate import _overrides
    from simview.cli.main import build_parser

    for cmd in (["evaluate", "--homes", "h", "--out", "o"], ["demo", "--out", "o"]):
        args = build_parser().parse_args(
            [*cmd, "--verify", "--navigate", "--verify-rows", "simview,keypoints",
             "--verify-queries-per-instance", "3", "--nav-per-instance", "4", "--features",
             "disk", "--nav-figures", "0"]
        )  # fmt: skip
        cfg = EvalConfig().replace(**_overrides(args))
        v, n = cfg.verify, cfg.nav
        assert v.enabled and n.enabled and v.rows == ("simview", "keypoints")
        assert (v.queries_per_instance, n.per_instance) == (3, 4)
        assert v.features == "disk" and n.figures == 0
        plain = EvalConfig().replace(**_overrides(build_parser().parse_args(cmd)))
        assert not plain.verify.enabled and not plain.nav.enabled
    with pytest.raises(SimViewError, match="--verify-rows"):
        EvalConfig().replace(verify={"rows": ("simview", "bogus")})


def test_cli_bad_verify_rows_is_one_line(tmp_path, capsys, tiny_scene_dir):
    rc = main(["evaluate", "--homes", str(tiny_scene_dir), "--out", str(tmp_path / "r"),
               "--verify", "--verify-rows", "nope"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--verify-rows" in err[0]
