"""clip-rn50 / clip-vitb16: OpenAI TorchScript archives and open_clip state dicts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from models_helpers import X224, close, randomize_
from torch import nn

from simview.errors import SimViewError
from simview.models import build_encoder

# ---------------------------------------------------------------------------------------------
# clip-rn50 / clip-vitb16: OpenAI TorchScript archive and open_clip state dict


def _clip_source(model: str, seed: int):
    import open_clip
    from open_clip.model import _build_vision_tower

    torch.manual_seed(seed)
    cfg = open_clip.get_model_config(model)
    tower = _build_vision_tower(cfg["embed_dim"], cfg["vision_cfg"], quick_gelu=True)
    randomize_(tower, seed=seed)
    with torch.no_grad():
        for p in tower.parameters():
            p.copy_(p.half().float())  # OpenAI ships fp16 weights: make them exactly representable
        for b in tower.buffers():
            if b.is_floating_point():
                b.copy_(b.half().float())
    return tower.eval()


class _Wrap(nn.Module):
    def __init__(self, visual):
        super().__init__()
        self.visual = visual

    def forward(self, x):
        return self.visual(x)


def _check_clip(name: str, model: str, tmp_path: Path, seed: int):
    tower = _clip_source(model, seed)
    with torch.no_grad():
        want = tower(X224)
    # open_clip / OpenAI state dict of the full CLIP model, fp16, with text-tower keys
    sd = {f"visual.{k}": v.half() for k, v in tower.state_dict().items()}
    sd.update(
        {
            "token_embedding.weight": torch.zeros(4, 8).half(),
            "logit_scale": torch.tensor(4.6),
            "input_resolution": torch.tensor(224),
        }
    )
    torch.save(sd, tmp_path / "sd.pt")
    torch.save(
        {"epoch": 32, "state_dict": {f"module.{k}": v for k, v in sd.items()}}, tmp_path / "t.pt"
    )
    traced = torch.jit.trace(_Wrap(tower), X224, check_trace=False)
    traced.save(str(tmp_path / "jit.pt"))
    for f in ["sd.pt", "t.pt", "jit.pt"]:
        enc = build_encoder(name, weights=tmp_path / f)
        with torch.no_grad():
            close(enc(X224), want, tol=1e-4)
    assert enc.preprocess.mean[0] == pytest.approx(0.48145466)


def test_clip_rn50_layouts(tmp_path):
    _check_clip("clip-rn50", "RN50", tmp_path, seed=4)


@pytest.mark.slow
def test_clip_vitb16_layouts(tmp_path):
    _check_clip("clip-vitb16", "ViT-B-16", tmp_path, seed=5)


def test_clip_rejects_text_only(tmp_path):
    torch.save({"token_embedding.weight": torch.zeros(4, 8)}, tmp_path / "x.pt")
    with pytest.raises(SimViewError, match="missing keys"):
        build_encoder("clip-rn50", weights=tmp_path / "x.pt")


def test_without_open_clip_the_models_import_and_clip_names_the_extra(monkeypatch):
    code = (
        "import sys; sys.modules['open_clip'] = None\n"
        "import simview.models as m\n"
        "from simview.errors import SimViewError\n"
        "assert 'clip-rn50' in m.encoder_names()\n"
        "assert m.encoder_arch('clip-vitb16') == 'CLIP-ViT-B/16'\n"
        "try:\n"
        "    m.build_encoder('clip-rn50', load=False)\n"
        "except SimViewError as e:\n"
        "    print(e)\n"
    )
    monkeypatch.setenv("PYTHONPATH", ":".join(sys.path))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "pip install 'simview[clip]'" in out.stdout
