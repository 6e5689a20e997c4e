"""What a spec names without building it: architecture and weights file."""

from __future__ import annotations

import pytest
import torch
from models_helpers import randomize_

from simview.errors import SimViewError
from simview.models import (
    ENCODERS,
    FINETUNE_FORMAT,
    EncoderSpec,
    build_encoder,
    encoder_arch,
    weights_file,
)
from simview.models.weights import find_weights

ARCH = {
    "effnet-lite0": "EfficientNet-Lite0",
    "simsiam-rn50": "ResNet50",
    "simclr-rn50": "ResNet50",
    "dinov2-vitb14": "ViT-B/14",
    "clip-rn50": "CLIP-ModifiedResNet50",
    "clip-vitb16": "CLIP-ViT-B/16",
}


def test_registry_entries_name_their_architecture():
    assert {e.name: e.arch for e in ENCODERS} == ARCH
    assert encoder_arch("EffNet-Lite0") == "EfficientNet-Lite0"


@pytest.mark.parametrize("name", ["effnet-lite0", "simclr-rn50", "clip-rn50"])
def test_entry_arch_is_the_built_encoders(name):
    assert build_encoder(name, load=False).arch == encoder_arch(name)


def test_checkpoint_arch_is_its_base(tmp_path):
    enc = randomize_(build_encoder("effnet-lite0", load=False))
    path = tmp_path / "simview.pt"
    torch.save(
        {"format": FINETUNE_FORMAT, "base": "effnet-lite0", "encoder": enc.state_dict()}, path
    )
    assert encoder_arch(f"simview:{path}") == "EfficientNet-Lite0"
    with pytest.raises(SimViewError, match="not found"):
        encoder_arch(f"simview:{tmp_path / 'none.pt'}")


def test_weights_file(tmp_path, no_weights_dirs):
    assert weights_file("simclr-rn50") is None
    (no_weights_dirs / "resnet50-1x.pth").write_bytes(b"x")
    assert weights_file("simclr-rn50") == (no_weights_dirs / "resnet50-1x.pth").resolve()
    assert weights_file("effnet-lite0") == find_weights(ENCODERS.get("effnet-lite0").weights)
    missing = tmp_path / "later.pt"
    assert weights_file(f"simview:{missing}") == missing.resolve()  # named even when missing
    assert weights_file(EncoderSpec.parse(f"simview:{missing}")) == missing.resolve()
    with pytest.raises(SimViewError, match="unknown encoder"):
        weights_file("resnet9")
