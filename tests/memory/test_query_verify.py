"""``simview query --verify`` with a fake keypoint matcher (no LightGlue in fast tests)."""

import json
import shutil

import pyarrow.parquet as pq
import pytest

from simview.cli.main import main
from simview.verify import keypoints
from simview.verify.rerank import combined_score


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def crop_instances(obs):
    t = pq.read_table(obs / "observations.parquet").to_pylist()
    return {str((obs / r["crop"]).resolve()): r["instance_id"] for r in t}, t


@pytest.fixture
def fake_matcher(monkeypatch):
    """Replace KeypointMatcher: inliers = ``table[instance of the stored crop]``."""
    state = {"table": {}, "crop_instance": {}, "calls": [], "built": []}

    class FakeKeypointMatcher:
        def __init__(self, cfg=None, cache_dir=None):
            state["built"].append(cfg)

        def inliers(self, query, crop):
            state["calls"].append((str(query), str(crop)))
            return state["table"].get(state["crop_instance"][str(crop)], 0)

    monkeypatch.setattr(keypoints, "KeypointMatcher", FakeKeypointMatcher)
    return state


@pytest.fixture
def registered(tiny_obs, tmp_path, fake_models, capsys):
    _, obs = tiny_obs
    mem_dir = tmp_path / "mem"
    assert run(capsys, "register", obs, "--out", mem_dir)[0] == 0
    return obs, mem_dir


def test_query_verify_reranks_by_the_formula(registered, fake_matcher, capsys):
    obs, mem_dir = registered
    crop_inst, rows = crop_instances(obs)
    fake_matcher["crop_instance"] = crop_inst
    query = obs / rows[0]["crop"]
    rc, out, err = run(capsys, "query", mem_dir, query, "--json", "--no-goal", "--top-k", "3")
    assert rc == 0, err
    plain = json.loads(out)
    assert plain["seconds"] > 0 and "verified" not in plain
    glob = [(r["instance_id"], r["score"]) for r in plain["ranking"]]
    assert len(glob) == 3 and glob[0][0] == rows[0]["instance_id"]
    # the second instance gets the most inliers: score' = cos + 1 beats the first's cos = 1
    assert glob[1][1] > 0, "fixture: the second instance must have a positive cosine"
    inl = {glob[0][0]: 0, glob[1][0]: 50, glob[2][0]: 20}
    fake_matcher["table"] = inl
    rc, out, err = run(
        capsys, "query", mem_dir, query, "--json", "--no-goal", "--top-k", "3", "--verify"
    )
    assert rc == 0, err
    ver = json.loads(out)
    assert ver["verified"] is True and ver["seconds"] > 0
    expected = sorted(
        ((combined_score(c, inl[i], 1.0, 50), -k, i) for k, (i, c) in enumerate(glob)),
        reverse=True,
    )
    assert [r["instance_id"] for r in ver["ranking"]] == [i for _, _, i in expected]
    assert ver["instance_id"] == glob[1][0] != glob[0][0]
    for r in ver["ranking"]:
        cos = dict(glob)[r["instance_id"]]
        assert r["cosine"] == pytest.approx(cos, abs=1e-6)
        assert r["inliers"] == inl[r["instance_id"]]
        assert r["score"] == pytest.approx(combined_score(cos, r["inliers"], 1.0, 50), abs=1e-6)
    # every matched crop is a stored crop of one of the verified instances, 3 per instance
    assert len(fake_matcher["calls"]) <= 3 * 3
    assert {c for _, c in fake_matcher["calls"]} <= set(crop_inst)


def test_query_verify_top_k_below_verify_top_and_text_output(registered, fake_matcher, capsys):
    obs, mem_dir = registered
    crop_inst, rows = crop_instances(obs)
    fake_matcher["crop_instance"] = crop_inst
    query = obs / rows[0]["crop"]
    rc, out, _ = run(capsys, "query", mem_dir, query, "--json", "--no-goal", "--top-k", "3")
    glob = [r["instance_id"] for r in json.loads(out)["ranking"]]
    fake_matcher["table"] = {glob[2]: 50}
    # --top-k 1 still verifies the top 5 (all 3 instances) and shows the re-ranked best
    rc, out, err = run(
        capsys, "query", mem_dir, query, "--json", "--no-goal", "--top-k", "1", "--verify"
    )
    assert rc == 0, err
    a = json.loads(out)
    assert len(a["ranking"]) == 1 and a["instance_id"] == glob[2]
    assert len(fake_matcher["calls"]) <= 3 * 3  # 3 instances x at most 3 views
    # --verify-top 2: the third instance keeps its cosine and is not verified
    fake_matcher["calls"].clear()
    rc, out, err = run(
        capsys, "query", mem_dir, query, "--json", "--no-goal", "--top-k", "3", "--verify",
        "--verify-top", "2", "--verify-views", "1",
    )  # fmt: skip
    a = json.loads(out)
    assert [r["instance_id"] for r in a["ranking"]] == glob
    assert a["ranking"][2]["inliers"] is None and a["ranking"][0]["inliers"] == 0
    assert len(fake_matcher["calls"]) == 2  # 2 instances x 1 view
    rc, out, err = run(capsys, "query", mem_dir, query, "--no-goal", "--top-k", "3", "--verify")
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 3 and "50 inliers" in lines[0] and lines[0].endswith(" ms)")


def test_query_verify_bad_input_one_line(registered, fake_matcher, tmp_path, capsys):
    obs, mem_dir = registered
    _, rows = crop_instances(obs)
    query = obs / rows[0]["crop"]
    rc, out, err = run(capsys, "query", mem_dir, query, "--verify", "--verify-top", "0")
    assert rc == 2 and out == "" and err.count("\n") == 1 and "--verify-top" in err
    # a memory whose crops are gone cannot be verified: one line, before any matcher work
    obs2 = tmp_path / "obs2"
    shutil.copytree(obs, obs2)
    assert run(capsys, "register", obs2, "--out", tmp_path / "m2")[0] == 0
    shutil.rmtree(obs2 / "crops")
    rc, out, err = run(capsys, "query", tmp_path / "m2", query, "--verify", "--no-goal")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "needed to verify" in err
    assert fake_matcher["calls"] == []
