import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from eval_helpers import TINY

from simview.cli.main import main
from simview.errors import SimViewError
from simview.eval.pipeline import (
    EvalConfig,
    check_out_dir,
    demo_config,
    differences_from_paper,
    evaluate,
    paper_config,
    resolve_homes,
)
from simview.eval.report import fmt_mean_std


def _cells(md: str, prefix: str) -> list[str]:
    row = next(line for line in md.splitlines() if line.startswith(f"| {prefix}"))
    return [c.strip() for c in row.strip().strip("|").split("|")]


@pytest.mark.slow
def test_tiny_end_to_end_report_matches_results(tmp_path, monkeypatch, tiny_scene_dir):
    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))  # dinov2 is missing
    scene_dir = tiny_scene_dir
    out = tmp_path / "report"
    res = evaluate([scene_dir], out, EvalConfig(**TINY)).results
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
    again = evaluate([scene_dir], out, EvalConfig(**TINY), overwrite=True).results
    t = json.loads((out / "timings.json").read_text())
    assert all(s["cached"] for s in t["stages"] if s["stage"] not in ("score", "ari", "figures"))
    assert [m["average"] for m in again["methods"]] == [m["average"] for m in res["methods"]]
    # the work dir is accepted as a home too
    homes = resolve_homes([out / "work" / "tinyhome"])
    assert homes[0].query_dir == out / "work" / "tinyhome" / "queries"


def _fake_obs_dir(d: Path, scene_dir=None) -> Path:
    d.mkdir(parents=True)
    pq.write_table(
        pa.table({"obs_id": [0], "instance_id": [1], "crop": ["crops/a.png"]}),
        d / "observations.parquet",
    )
    (d / "instances.json").write_text(
        json.dumps({"scene": "x", "scene_dir": scene_dir, "instances": []})
    )
    return d


def test_home_without_queries_is_one_clear_error(tmp_path):
    _fake_obs_dir(tmp_path / "w" / "explore")
    with pytest.raises(SimViewError, match="has no queries"):
        resolve_homes([tmp_path / "w"])
    with pytest.raises(SimViewError, match="neither a scene directory"):
        resolve_homes([tmp_path])


def test_encoder_listed_twice_and_bad_settings():
    with pytest.raises(SimViewError, match="twice"):
        EvalConfig(encoders=("effnet-lite0", "effnet-lite0"))
    with pytest.raises(SimViewError):
        EvalConfig(query_pool=5, queries_per_instance=10)
    with pytest.raises(SimViewError):
        EvalConfig(trials=0)


def test_existing_report_dir_refused_unless_overwrite(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "old.txt").write_text("x")
    with pytest.raises(SimViewError, match="--overwrite"):
        check_out_dir(tmp_path / "r", overwrite=False)
    assert check_out_dir(tmp_path / "r", overwrite=True) == (tmp_path / "r").resolve()
    assert check_out_dir(tmp_path / "new", overwrite=False).is_dir()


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
    _fake_obs_dir(tmp_path / "w" / "explore")
    rc = main(["evaluate", "--homes", str(tmp_path / "w"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "has no queries" in err[0]


def test_paper_settings_and_differences():
    assert differences_from_paper(paper_config()) == []
    diffs = differences_from_paper(demo_config())
    assert any(d.startswith("fine-tuning epochs: 10 here, 100") for d in diffs)
    assert any("exploration grid spacing" in d for d in diffs)
    assert paper_config().n_finetune_runs == 10 and demo_config().n_finetune_runs == 1
    assert re.search(
        r"K = 10",
        " ".join(__import__("simview.eval.pipeline", fromlist=["x"]).protocol_lines(demo_config())),
    )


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
    assert (cfg.trials, cfg.finetune_runs, cfg.max_per_instance) == (3, None, None)
    assert cfg.explore_size == (64, 48) and cfg.ari_presets == () and not cfg.ari_pretrained
    assert cfg.n_finetune_runs == 3 and cfg.epochs == 100
