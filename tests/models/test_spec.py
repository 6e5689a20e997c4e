"""EncoderSpec: the one parser of encoder specs."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from simview.errors import SimViewError
from simview.models import SIMVIEW_PREFIX, EncoderSpec


def test_registry_keys_are_lowercased_and_stripped():
    spec = EncoderSpec.parse("  EffNet-Lite0 ")
    assert spec == EncoderSpec("effnet-lite0")
    assert str(spec) == spec.name == "effnet-lite0"
    assert not spec.is_checkpoint and spec.checkpoint is None
    assert spec.safe_key == "effnet-lite0"


def test_checkpoints_are_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = EncoderSpec.parse("simview:runs/a b/simview.pt")
    path = (tmp_path / "runs" / "a b" / "simview.pt").resolve()
    assert spec.is_checkpoint and spec.checkpoint == path
    assert str(spec) == spec.name == f"{SIMVIEW_PREFIX}{path}"
    assert spec.safe_key == "ckpt-simview"
    assert EncoderSpec.parse(str(spec)) == spec  # canonical text parses to itself
    assert EncoderSpec.parse(spec) is spec


def test_home_is_expanded(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    spec = EncoderSpec.parse("simview:~/my model!.pt")
    assert spec.checkpoint == (tmp_path / "my model!.pt").resolve()
    assert spec.safe_key == "ckpt-my_model_"
    assert "/" not in spec.safe_key and " " not in spec.safe_key


def test_bad_specs():
    with pytest.raises(SimViewError, match="simview:PATH needs a checkpoint path"):
        EncoderSpec.parse("simview:")
    with pytest.raises(ValueError):
        EncoderSpec("simview:/a.pt")  # a checkpoint spec needs its path
    with pytest.raises(ValueError):
        EncoderSpec("simview:/a.pt", Path("/b.pt"))
    with pytest.raises(dataclasses.FrozenInstanceError):
        EncoderSpec("x").name = "y"  # type: ignore[misc]
