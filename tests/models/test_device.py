"""The one device resolver of the model stages (``--device auto|cpu|cuda``)."""

import pytest
import torch

from simview.errors import SimViewError
from simview.memory.encoding import build_encoder
from simview.models.device import DEVICE_ENV, default_device, resolve_device


def test_auto_and_cpu(monkeypatch):
    assert resolve_device("cpu") == torch.device("cpu")
    want = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == want
    monkeypatch.setenv(DEVICE_ENV, "cpu")
    assert default_device() == torch.device("cpu")
    monkeypatch.delenv(DEVICE_ENV)
    assert default_device().type == want


def test_bad_and_absent_devices_are_refused(monkeypatch):
    with pytest.raises(SimViewError, match="one of"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(SimViewError, match="no CUDA"):
            resolve_device("cuda")
        monkeypatch.setenv(DEVICE_ENV, "cuda")
        with pytest.raises(SimViewError, match="no CUDA"):
            build_encoder("effnet-lite0")


def test_encoder_lives_on_the_device_asked_for():
    enc = build_encoder("effnet-lite0", device="cpu")
    assert next(enc.parameters()).device == torch.device("cpu")
    if torch.cuda.is_available():  # not run on the CPU machines of this project
        gpu = build_encoder("effnet-lite0", device="cuda")
        assert next(gpu.parameters()).device.type == "cuda"
