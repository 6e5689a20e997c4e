"""``simview:PATH``: the fine-tuned checkpoint format of docs/contracts.md."""

from __future__ import annotations

import pytest
import torch
from models_helpers import randomize_

from simview.errors import SimViewError
from simview.models import FINETUNE_FORMAT, build_encoder, sha256_file


def _checkpoint(tmp_path, **over):
    enc = randomize_(build_encoder("effnet-lite0", load=False), seed=7)
    ckpt = {
        "format": FINETUNE_FORMAT,
        "base": "effnet-lite0",
        "base_weights_sha256": "ab" * 32,
        "encoder": enc.state_dict(),
        "projector": {"0.weight": torch.zeros(4, 1280)},
        "predictor": {"0.weight": torch.zeros(2, 4)},
        "classifier": {"weight": torch.zeros(3, 1280), "bias": torch.zeros(3)},
        "instance_ids": [4, 9, 11],
        "config": {"lr": 0.05, "freeze": "blocks4"},
        "epoch": 3,
    }
    ckpt.update(over)
    path = tmp_path / "simview.pt"
    torch.save(ckpt, path)
    return enc, path


def test_round_trip(tmp_path):
    enc, path = _checkpoint(tmp_path)
    got = build_encoder(f"simview:{path}")
    assert got.name == f"simview:{path.resolve()}"
    assert got.weights_sha256 == sha256_file(path)
    assert got.dim == 1280 and got.preprocess == enc.preprocess and got.arch == enc.arch
    assert got.extras["instance_ids"] == [4, 9, 11] and got.extras["epoch"] == 3
    assert set(got.extras) >= {"projector", "predictor", "classifier", "config"}
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(got(x), enc.eval()(x), rtol=0, atol=0)
    assert not got.training


def test_relative_path_and_weights_arg_ignored(tmp_path, monkeypatch):
    _, path = _checkpoint(tmp_path)
    monkeypatch.chdir(tmp_path)
    got = build_encoder("simview:simview.pt", weights=tmp_path / "ignored.pth")
    assert got.name == f"simview:{path.resolve()}"


@pytest.mark.parametrize(
    "over,match",
    [
        ({"format": "simview-finetune/2"}, "format"),
        ({"base": "resnet9"}, "base encoder"),
        ({"base": "simclr-rn50"}, "missing keys"),
    ],
)
def test_bad_checkpoints(tmp_path, over, match):
    _, path = _checkpoint(tmp_path, **over)
    with pytest.raises(SimViewError, match=match):
        build_encoder(f"simview:{path}")


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(SimViewError, match="not found"):
        build_encoder(f"simview:{tmp_path / 'nope.pt'}")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(SimViewError, match="not a SimView fine-tuned checkpoint"):
        build_encoder(f"simview:{tmp_path / 'other.pt'}")
    cut = dict(_checkpoint(tmp_path)[0].state_dict())
    cut.pop(next(iter(cut)))
    _, path = _checkpoint(tmp_path, encoder=cut)
    with pytest.raises(SimViewError, match="1 missing keys"):
        build_encoder(f"simview:{path}")
