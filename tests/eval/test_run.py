import json
import os

import numpy as np
import pytest
from eval_helpers import TINY, fake_obs_dir

from simview.cli.main import main
from simview.eval.config import EvalConfig, paper_config
from simview.eval.homes import resolve_homes
from simview.eval.report import fmt_mean_std
from simview.eval.run import evaluate


def _cells(md: str, prefix: str) -> list[str]:
    row = next(line for line in md.splitlines() if line.startswith(f"| {prefix}"))
    return [c.strip() for c in row.strip().strip("|").split("|")]


@pytest.mark.slow
def test_tiny_end_to_end_report_matches_results(tmp_path, monkeypatch, tiny_scene_dir):
    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))  # dinov2 is missing
    scene_dir = tiny_scene_dir
    out = tmp_path / "report"
    res = evaluate([scene_dir], out, EvalConfig().replace(**TINY)).results
    for name in ("report.html", "results.json", "tables.md", "timings.json"):
        assert (out / name).is_file()
    back = json.loads((out / "results.json").read_text())
    assert back["homes"] == ["tinyhome"]
    md = (out / "tables.md").read_text()
    by_kind = {m["kind"] + ":" + m["status"]: m for m in back["methods"]}
    assert set(by_kind) == {"pretrained:ok", "pretrained:missing", "simview:ok"}
    # every method row of Table I shows the numbers of results.json
    for m in back["methods"]:
        cells = _cells(md, m["method"])
        if m["status"] != "ok":
            assert "dinov2_vitb14_pretrain.pth" in cells[0] and cells[2] == "—"
            continue
        assert cells[2] == fmt_mean_std(m["per_home"]["tinyhome"]["map"])
        assert cells[3] == fmt_mean_std(m["average"]["map"])
        vals = m["per_home"]["tinyhome"]["map"]["values"]
        assert len(vals) == 2 and all(0.0 <= v <= 1.0 for v in vals)
        # mAP is the mean of the per-instance APs of trial 0
        ap = m["ap_trial0"]["tinyhome"]
        assert vals[0] == pytest.approx(np.mean(list(ap.values())))
        # error shares and top-1 add up
        av = m["average"]
        total = av["top1"]["mean"] + av["same_category"]["mean"] + av["other_category"]["mean"]
        assert total == pytest.approx(1.0)
    ari = back["ari"]["rows"]
    assert {r["model"] for r in ari} == {"effnet-lite0 (pretrained)", "effnet-lite0, preset b"}
    ari_md = md.split("### Table III")[1]
    for r in ari:
        cells = _cells(ari_md, r["model"])
        assert cells[1] == f"{r['per_home']['tinyhome']['train']:.3f}"
        assert cells[2] == f"{r['per_home']['tinyhome']['test']:.3f}"
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(back["figures"]) >= 3
    assert "src='figures/" not in html  # self-contained
    # a re-run reuses every stage and gives the same numbers
    again = evaluate([scene_dir], out, EvalConfig().replace(**TINY), overwrite=True).results
    t = json.loads((out / "timings.json").read_text())
    assert all(s["cached"] for s in t["stages"] if s["stage"] not in ("score", "figures"))
    assert sum(s["stage"] == "ari" for s in t["stages"]) == 2  # both rows, reused
    assert [m["average"] for m in again["methods"]] == [m["average"] for m in res["methods"]]
    assert again["ari"] == res["ari"]
    # a row whose memory changed is measured again, the other reused
    vec = out / "work" / "tinyhome" / "memory" / "effnet-lite0" / "vectors.npy"
    os.utime(vec, ns=(vec.stat().st_atime_ns, vec.stat().st_mtime_ns + 1_000_000))
    third = evaluate([scene_dir], out, EvalConfig().replace(**TINY), overwrite=True).results
    t = json.loads((out / "timings.json").read_text())
    assert sorted(s["cached"] for s in t["stages"] if s["stage"] == "ari") == [False, True]
    assert third["ari"] == res["ari"]
    # the work dir is accepted as a home too
    homes = resolve_homes([out / "work" / "tinyhome"])
    assert homes[0].query_dir == out / "work" / "tinyhome" / "queries"


@pytest.mark.parametrize(
    "argv_tail, needle",
    [
        (["--encoders", "effnet-lite0,effnet-lite0"], "twice"),
        (["--encoders", "no-such-net"], "unknown encoder"),
        ([], "--overwrite"),
    ],
)
def test_cli_bad_input_one_line(tmp_path, capsys, argv_tail, needle, tiny_scene_dir):
    scene_dir = tiny_scene_dir
    out = tmp_path / "report"
    out.mkdir()
    (out / "x").write_text("")
    if argv_tail:
        argv_tail = [*argv_tail, "--overwrite"]
    rc = main(["evaluate", "--homes", str(scene_dir), "--out", str(out), *argv_tail])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and needle in err[0] and err[0].startswith("simview evaluate: error:")


def test_cli_home_without_queries(tmp_path, capsys):
    fake_obs_dir(tmp_path / "w" / "explore")
    rc = main(["evaluate", "--homes", str(tmp_path / "w"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "has no queries" in err[0]


def test_demo_refuses_a_foreign_directory(tmp_path, capsys):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("x")
    rc = main(["demo", "--out", str(d)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not a demo directory" in err[0]
    assert sorted(p.name for p in d.iterdir()) == ["thesis.tex"]


def test_cli_settings_map_onto_the_config():
    from simview.cli.evaluate import _overrides
    from simview.cli.main import build_parser

    args = build_parser().parse_args(
        [
            "evaluate",
            "--homes",
            "h",
            "--out",
            "o",
            "--trials",
            "3",
            "--finetune-runs",
            "0",
            "--max-per-instance",
            "0",
            "--size",
            "64x48",
            "--presets",
            "none",
            "--paper",
        ]
    )
    o = _overrides(args)
    cfg = paper_config(**o)
    assert (cfg.trials, cfg.finetune.runs, cfg.finetune.max_per_instance) == (3, None, None)
    assert cfg.explore.size == (64, 48) and cfg.ari.presets == () and not cfg.ari.pretrained
    assert cfg.n_finetune_runs == 3 and cfg.finetune.epochs == 100
    # the flags not given keep the preset's values
    assert cfg.explore.spacing == 0.30 and cfg.explore.headings == 12
