from __future__ import annotations

import json

from simview.cli.main import main
from simview.models import encoder_names


def test_weights_list(no_weights_dirs, capsys):
    (no_weights_dirs / "RN50.pt").write_bytes(b"x")
    assert main(["weights", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert str(no_weights_dirs) in out[0]
    rows = {line.split()[0]: line for line in out[1:]}
    assert list(rows) == encoder_names()
    assert (
        " present " in rows["clip-rn50"] and str(no_weights_dirs / "RN50.pt") in rows["clip-rn50"]
    )
    assert (
        " missing " in rows["dinov2-vitb14"]
        and "dinov2_vitb14_pretrain.pth" in rows["dinov2-vitb14"]
    )
    assert " present " in rows["effnet-lite0"]  # shipped in its PyPI package


def test_weights_list_json(no_weights_dirs, capsys):
    assert main(["weights", "list", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["encoder"] for r in rows] == encoder_names()
    by = {r["encoder"]: r for r in rows}
    assert by["effnet-lite0"]["default"] and by["effnet-lite0"]["present"]
    assert by["simsiam-rn50"] == {
        "encoder": "simsiam-rn50",
        "default": False,
        "file": "checkpoint_0099.pth.tar",
        "present": False,
        "path": None,
        "source": by["simsiam-rn50"]["source"],
    }
    assert "dl.fbaipublicfiles.com/simsiam" in by["simsiam-rn50"]["source"]


def test_weights_without_action_shows_help(capsys):
    assert main(["weights"]) == 2
    assert "list" in capsys.readouterr().out
