import json
import re

import numpy as np
import pytest

from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.figures import (
    MapQuery,
    NeighbourRow,
    home_map_figure,
    neighbours_figure,
    pca3,
    pca_figure,
)
from simview.eval.metrics import score_rankings
from simview.eval.report import fmt_mean_std, read_results, write_report

CATS = {1: "chair", 2: "chair", 3: "tv"}


def _scores(seed):
    rng = np.random.default_rng(seed)
    true = np.repeat([1, 2, 3], 4)
    ranked = np.array([rng.permutation([1, 2, 3]) for _ in true])
    return score_rankings(true, ranked, CATS)


def test_trial_and_average_stats():
    a = [_scores(0), _scores(1), _scores(2)]
    b = [_scores(3), _scores(4), _scores(5)]
    st = trial_stat(a)
    assert st["map"]["values"] == [s.map for s in a]
    assert st["map"]["mean"] == pytest.approx(np.mean([s.map for s in a]))
    assert st["map"]["std"] == pytest.approx(np.std([s.map for s in a], ddof=1))
    av = average_stat({"h0": a, "h1": b})
    per_trial = [(x.map + y.map) / 2 for x, y in zip(a, b, strict=True)]
    assert av["map"]["values"] == pytest.approx(per_trial)
    assert av["map"]["std"] == pytest.approx(np.std(per_trial, ddof=1))
    with pytest.raises(ValueError):
        average_stat({"h0": a, "h1": b[:2]})


def _results(tmp_path):
    a = [_scores(0), _scores(1)]
    b = [_scores(2), _scores(3)]
    fig = home_map_figure(
        tmp_path / "figures" / "map.png",
        free=np.ones((10, 20), bool),
        extent=(0, 2, 0, 1),
        instances=[(1, "chair", 0.5, 0.5), (3, "tv", 1.5, 0.2)],
        points_xz=np.array([[0.2, 0.2], [1.0, 0.8]]),
        queries=[MapQuery((1.0, 0.5), (0.5, 0.5), (1.5, 0.2), (1.4, 0.3), False, "q1")],
    )
    assert fig.is_file() and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return {
        "created": "now",
        "homes": ["h0", "h1"],
        "settings": {"trials": 2},
        "methods": [
            {
                "method": "effnet-lite0",
                "arch": "EfficientNet-Lite0",
                "status": "ok",
                "per_home": {"h0": trial_stat(a), "h1": trial_stat(b)},
                "average": average_stat({"h0": a, "h1": b}),
            },
            {
                "method": "dinov2-vitb14",
                "arch": "ViT-B/14",
                "status": "missing",
                "note": "weights file missing: /x/dinov2.pth",
                "per_home": {},
                "average": None,
            },
        ],
        "ari": {
            "split_seed": 0,
            "rows": [
                {
                    "model": "pretrained",
                    "status": "ok",
                    "per_home": {
                        "h0": {"train": 0.5, "test": 0.25},
                        "h1": {"train": 0.75, "test": 0.5},
                    },
                    "average": {"train": 0.625, "test": 0.375},
                }
            ],
        },
        "figures": {"map": {"path": "figures/map.png", "caption": "a map"}},
    }


def test_report_tables_match_results_json(tmp_path):
    res = _results(tmp_path)
    paths = write_report(res, tmp_path)
    back = read_results(tmp_path)
    md = paths["tables"].read_text()
    # Every Table I cell is the formatted number of results.json.
    m = back["methods"][0]
    row = next(line for line in md.splitlines() if line.startswith("| effnet-lite0 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == fmt_mean_std(m["per_home"]["h0"]["map"])
    assert cells[3] == fmt_mean_std(m["per_home"]["h1"]["map"])
    assert cells[4] == fmt_mean_std(m["average"]["map"])
    mean, std = (float(v) for v in re.findall(r"[\d.]+", cells[4]))
    assert mean == pytest.approx(m["average"]["map"]["mean"], abs=5e-4)
    assert std == pytest.approx(m["average"]["map"]["std"], abs=5e-4)
    # The missing encoder is a row that names its file, not dropped.
    assert "weights file missing: /x/dinov2.pth" in md
    assert "| 0.625 | 0.375 |" in md
    html = paths["report"].read_text()
    assert (
        "data:image/png;base64," in html and "figures/map.png" not in html.split("<figure")[1][:200]
    )
    assert fmt_mean_std(m["average"]["map"]) in html
    assert json.loads(paths["results"].read_text())["format"] == "simview-results/1"


def test_neighbours_and_pca_figures(tmp_path):
    from PIL import Image

    img = tmp_path / "a.png"
    Image.fromarray(np.full((40, 30, 3), 200, np.uint8)).save(img)
    rows = [
        NeighbourRow(
            "m", str(img), "chair 1", ((str(img), "chair 1", True), (str(img), "tv 3", False))
        )
    ]
    assert neighbours_figure(rows, tmp_path / "n.png").is_file()
    rng = np.random.default_rng(0)
    x = rng.normal(size=(30, 8))
    ids = np.repeat([1, 2, 3], 10)
    assert pca_figure(
        {"pretrained": (x, ids), "fine-tuned": (x * 2, ids)}, tmp_path / "p.png"
    ).is_file()


def test_pca3_matches_covariance_eigenvectors():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 6)) * np.array([5, 3, 2, 1, 0.5, 0.1])
    z = pca3(x)
    xc = x - x.mean(0)
    w, v = np.linalg.eigh(np.cov(xc.T))
    ref = xc @ v[:, ::-1][:, :3]
    np.testing.assert_allclose(np.abs(z), np.abs(ref), atol=1e-8)
    assert pca3(rng.normal(size=(2, 5))).shape == (2, 3)
