import dataclasses
import json
import re

import pytest

from simview.errors import SimViewError
from simview.eval.config import (
    EvalConfig,
    demo_config,
    differences_from_paper,
    paper_config,
    protocol_lines,
    settings_record,
)

# results.json "settings" of the two presets as the flat config recorded them (format 1)
DEMO = json.loads(
    '{"encoders": null, "run_encoders": ["effnet-lite0"], "finetune_preset": "b", '
    '"finetune_backbones": null, "trials": 10, "queries_per_instance": 10, "query_pool": 30, '
    '"query_seed": 0, "finetune_runs": 1, "finetune_seed": 0, "explore_spacing": 0.6, '
    '"explore_headings": 8, "explore_size": [320, 240], "epochs": 10, "batch_size": 32, '
    '"max_per_instance": 24, "cached": null, "bank_size": 4, "ari_presets": ["b"], '
    '"ari_pretrained": true, "ari_split_seed": 0, "ari_reuse_main": true, "ari_n_init": 10, '
    '"figure_queries": 4, "ranked": 5, "paper": false, "budgets": [["generate", 90.0], '
    '["explore", 240.0], ["queries", 300.0], ["split", 10.0], ["register", 360.0], '
    '["finetune", 720.0], ["register-simview", 360.0], ["score", 15.0], ["ari", 120.0], '
    '["figures", 90.0]], "verify": false, "verify_rows": ["simview", "pretrained", '
    '"keypoints"], "verify_queries_per_instance": 2, "verify_top": 5, "verify_views": 3, '
    '"verify_features": "aliked", "navigate": false, "nav_per_instance": 3, "nav_seed": 0, '
    '"nav_figures": 1, "explore_pitches": [0.0, -45.0], "explore_fill": true, '
    '"n_finetune_runs": 1}'
)
PAPER = {
    **DEMO,
    "run_encoders": None,
    "query_pool": 100,
    "finetune_runs": None,
    "explore_spacing": 0.30,
    "explore_headings": 12,
    "explore_size": [640, 480],
    "epochs": 100,
    "explore_pitches": [0.0],
    "explore_fill": False,
    "max_per_instance": None,
    "cached": False,
    "bank_size": 8,
    "ari_presets": ["a", "b", "c", "d"],
    "ari_reuse_main": False,
    "paper": True,
    "budgets": [],
    "n_finetune_runs": 10,
}


def _as_json(d):
    return json.loads(json.dumps(d))


def test_presets_record_the_same_settings_as_before():
    assert _as_json(settings_record(demo_config())) == DEMO
    assert list(settings_record(demo_config())) == list(DEMO)  # same keys, same order
    assert _as_json(settings_record(paper_config())) == PAPER
    # one name for the exploration spacing: the demo keeps 0.6, the paper 0.30
    assert demo_config().explore.spacing == 0.6 and paper_config().explore.spacing == 0.30
    # the demo's camera also looks down and visits fill points; evaluate's default is level
    level = EvalConfig().explore
    assert level.pitches == (0.0,) and not level.fill
    assert demo_config().explore == dataclasses.replace(level, pitches=(0.0, -45.0), fill=True)
    # a change of another exploration setting keeps the demo's camera; --pitch 0 --no-fill undo it
    assert demo_config(explore={"spacing": 1.2}).explore.pitches == (0.0, -45.0)
    assert demo_config(explore={"pitches": (0,), "fill": False}).explore == level


def test_replace_changes_one_field_of_a_stage_and_keeps_the_rest():
    cfg = paper_config(trials=3, explore={"headings": 4}, finetune={"runs": 2})
    assert cfg.trials == 3 and cfg.explore.headings == 4 and cfg.explore.spacing == 0.30
    assert cfg.explore.size == (640, 480) and cfg.finetune.epochs == 100
    assert cfg.n_finetune_runs == 2 and cfg.paper
    with pytest.raises(TypeError):
        EvalConfig().replace(explore={"spacin": 1.0})


@pytest.mark.parametrize(
    "changes, needle",
    [
        ({"encoders": ("effnet-lite0", "effnet-lite0")}, "twice"),
        ({"finetune": {"backbones": ("a", "a")}}, "--backbones lists 'a' twice"),
        ({"queries": {"pool": 5, "per_trial": 10}}, "--query-pool"),
        ({"trials": 0}, "trials must be >= 1"),
        ({"queries": {"per_trial": 0}}, "queries-per-instance must be >= 1"),
        ({"finetune": {"epochs": 0}}, "epochs must be >= 1"),
        ({"finetune": {"runs": 0}}, "finetune-runs"),
        ({"explore": {"spacing": 0.0}}, "spacing must be > 0"),
        ({"ari": {"presets": ("b", "b")}}, "preset twice"),
        ({"verify": {"rows": ()}}, "--verify-rows"),
        ({"verify": {"features": "sift"}}, "aliked or disk"),
        ({"verify": {"top": 0}}, "verify-top must be >= 1"),
        ({"nav": {"figures": -1}}, "nav-figures"),
        ({"nav": {"per_instance": 0}}, "nav-per-instance"),
    ],
)
def test_bad_settings_are_one_clear_error(changes, needle):
    with pytest.raises(SimViewError, match=re.escape(needle)):
        EvalConfig().replace(**changes)


def test_paper_settings_and_differences():
    assert differences_from_paper(paper_config()) == []
    diffs = differences_from_paper(demo_config())
    assert any(d.startswith("fine-tuning epochs: 10 here, 100") for d in diffs)
    assert any(d.startswith("exploration grid spacing (m): 0.6 here, 0.3 in") for d in diffs)
    assert any(d.startswith("exploration frame size (px): 320x240 here, 640x480") for d in diffs)
    assert any(d.startswith("cached frozen-part bank") and "auto" in d for d in diffs)
    assert any(d.startswith("camera pitches at each heading") for d in diffs)
    assert any(d.startswith("fill points where the grid") for d in diffs)
    assert paper_config().n_finetune_runs == 10 and demo_config().n_finetune_runs == 1
    assert re.search(r"K = 10", " ".join(protocol_lines(demo_config())))
    on = demo_config(verify={"enabled": True}, nav={"enabled": True})
    assert len(protocol_lines(on)) == len(protocol_lines(demo_config())) + 3


@pytest.mark.parametrize("spacing", [float("inf"), float("nan"), 0.0, -1.0])
def test_non_finite_or_non_positive_spacing_is_refused(spacing):
    with pytest.raises(SimViewError, match="spacing"):
        EvalConfig().replace(explore={"spacing": spacing})


def test_cli_exploration_pitch_and_fill_map_onto_the_config():
    from simview.cli.evaluate import _overrides
    from simview.cli.main import build_parser

    for cmd in (["evaluate", "--homes", "h", "--out", "o"], ["demo", "--out", "o"]):
        args = build_parser().parse_args([*cmd, "--pitch", "0", "-45", "--fill"])
        cfg = EvalConfig().replace(**_overrides(args))
        assert cfg.explore.pitches == (0.0, -45.0) and cfg.explore.fill
        rec = settings_record(cfg)
        assert rec["explore_pitches"] == [0.0, -45.0] and rec["explore_fill"] is True
        diffs = differences_from_paper(cfg)
        assert any(d.startswith("camera pitches at each heading") for d in diffs)
        plain = EvalConfig().replace(**_overrides(build_parser().parse_args(cmd)))
        assert plain.explore.pitches == (0.0,) and not plain.explore.fill
        level = build_parser().parse_args([*cmd, "--pitch", "0", "--no-fill"])
        cfg = demo_config(**_overrides(level))
        assert cfg.explore.pitches == (0.0,) and cfg.explore.fill is False
        assert not any(d.startswith("camera pitches") for d in differences_from_paper(cfg))
        with pytest.raises(SystemExit) as e:  # both: refused, not the last one winning
            build_parser().parse_args([*cmd, "--fill", "--no-fill"])
        assert e.value.code == 2
    for bad in ((), (0.0, 90.0)):
        with pytest.raises(SimViewError, match="--pitch"):
            EvalConfig().replace(explore={"pitches": bad})


def test_exploration_cache_key_keeps_old_runs_and_tells_new_settings_apart():
    import dataclasses

    from simview.observe.explore import ExploreConfig

    plain = ExploreConfig(spacing=0.6).key()
    # the fields of ExploreConfig before fill points existed (commit 4708b8f), in order
    old = ["spacing", "camera_height", "headings", "pitches", "hfov", "width", "height",
           "max_points", "seed", "workers", "compress_level", "lighting", "photo_variation",
           "free_space", "crops", "context"]  # fmt: skip
    assert list(plain) == old and plain["pitches"] == (0.0,) and plain["context"] is None
    assert plain == {
        k: v for k, v in dataclasses.asdict(ExploreConfig(spacing=0.6)).items() if k in old
    }
    assert EvalConfig().replace(explore={"pitches": (0, -45)}).explore.pitches == (0.0, -45.0)
    assert ExploreConfig(spacing=0.6, fill=True).key()["fill"] is True
    assert ExploreConfig(spacing=0.6, pitches=(0.0, -45.0)).key() != plain
