"""simsiam-rn50 and simclr-rn50 on checkpoints built here in the official key layouts."""

from __future__ import annotations

import pytest
import torch
import torchvision
from models_helpers import X64, close, randomize_
from torch import nn

from simview.errors import SimViewError
from simview.models import build_encoder, sha256_file
from simview.models.resnet import simsiam_head_layout
from simview.train.heads import build_simsiam_predictor, build_simsiam_projector

# ---------------------------------------------------------------------------------------------
# simsiam-rn50: the facebookresearch/simsiam builder's layout


class OfficialSimSiam(nn.Module):
    """simsiam/builder.py: SimSiam(models.resnet50, dim=2048, pred_dim=512)."""

    def __init__(self, dim=2048, pred_dim=512):
        super().__init__()
        self.encoder = torchvision.models.resnet50(num_classes=dim, zero_init_residual=True)
        prev_dim = self.encoder.fc.weight.shape[1]
        self.encoder.fc = nn.Sequential(
            nn.Linear(prev_dim, prev_dim, bias=False),
            nn.BatchNorm1d(prev_dim),
            nn.ReLU(inplace=True),
            nn.Linear(prev_dim, prev_dim, bias=False),
            nn.BatchNorm1d(prev_dim),
            nn.ReLU(inplace=True),
            self.encoder.fc,
            nn.BatchNorm1d(dim, affine=False),
        )
        self.encoder.fc[6].bias.requires_grad = False
        self.predictor = nn.Sequential(
            nn.Linear(dim, pred_dim, bias=False),
            nn.BatchNorm1d(pred_dim),
            nn.ReLU(inplace=True),
            nn.Linear(pred_dim, dim),
        )


@pytest.fixture(scope="module")
def simsiam_ckpt(tmp_path_factory):
    torch.manual_seed(1)
    model = randomize_(OfficialSimSiam(), seed=1)
    sd = {f"module.{k}": v for k, v in model.state_dict().items()}  # DistributedDataParallel
    path = tmp_path_factory.mktemp("simsiam") / "checkpoint_0099.pth.tar"
    opt = torch.optim.SGD(model.parameters(), lr=0.05).state_dict()
    torch.save({"epoch": 100, "arch": "resnet50", "state_dict": sd, "optimizer": opt}, path)
    return model, path


def test_simsiam_official_layout(simsiam_ckpt):
    model, path = simsiam_ckpt
    enc = build_encoder("simsiam-rn50", weights=path)
    assert enc.weights_sha256 == sha256_file(path)
    proj_ref, model.encoder.fc = model.encoder.fc, nn.Identity()
    try:
        with torch.no_grad():
            feats = enc(X64)
            close(feats, model.encoder(X64))  # features before the projector
            proj = build_simsiam_projector().eval()
            proj.load_state_dict(enc.extras["projector"], strict=True)
            pred = build_simsiam_predictor().eval()
            pred.load_state_dict(enc.extras["predictor"], strict=True)
            z = proj(feats)
            close(z, proj_ref(feats))
            close(pred(z), model.predictor(z))
    finally:
        model.encoder.fc = proj_ref
    # extras are copies, not views of the file's tensors
    assert set(enc.extras) == {"projector", "predictor"}
    assert set(enc.extras["projector"]) == set(proj_ref.state_dict())


def test_simsiam_rejects_other_layouts(tmp_path, simsiam_ckpt):
    model, _ = simsiam_ckpt
    torch.save({"state_dict": model.encoder.state_dict()}, tmp_path / "plain.pth")
    with pytest.raises(SimViewError, match="not a SimSiam checkpoint"):
        build_encoder("simsiam-rn50", weights=tmp_path / "plain.pth")
    sd = {f"module.{k}": v for k, v in model.state_dict().items()}
    del sd["module.encoder.layer4.2.bn3.running_var"]
    torch.save({"state_dict": sd}, tmp_path / "cut.pth")
    with pytest.raises(SimViewError, match=r"1 missing keys \(e.g. layer4.2.bn3.running_var"):
        build_encoder("simsiam-rn50", weights=tmp_path / "cut.pth")


def test_simsiam_rejects_a_predictor_of_the_wrong_shape(tmp_path, simsiam_ckpt):
    model, _ = simsiam_ckpt
    sd = {f"module.{k}": v for k, v in model.state_dict().items()}
    sd["module.predictor.3.bias"] = torch.zeros(7)
    torch.save({"state_dict": sd}, tmp_path / "bad.pth")
    with pytest.raises(SimViewError, match=r"module\.predictor.*1 shape mismatches.*3\.bias"):
        build_encoder("simsiam-rn50", weights=tmp_path / "bad.pth")


@pytest.mark.parametrize("dims", [(2048, 2048, 512), (1280, 1280, 320), (16, 8, 4)])
def test_head_layout_is_the_training_heads_state_dict(dims):
    in_dim, dim, pred_dim = dims
    proj_layout, pred_layout = simsiam_head_layout(in_dim, dim, pred_dim)
    proj = build_simsiam_projector(in_dim, dim).state_dict()
    pred = build_simsiam_predictor(dim, pred_dim).state_dict()
    assert proj_layout == {k: tuple(v.shape) for k, v in proj.items()}
    assert pred_layout == {k: tuple(v.shape) for k, v in pred.items()}


# ---------------------------------------------------------------------------------------------
# simclr-rn50: torchvision layout under common wrappers


@pytest.fixture(scope="module")
def resnet50_random():
    torch.manual_seed(2)
    return randomize_(torchvision.models.resnet50(), seed=2)


@pytest.mark.parametrize(
    "wrap",
    [
        lambda sd: sd,  # bare torchvision state dict incl. fc
        lambda sd: {"state_dict": sd},  # tonylins/simclr-converter
        lambda sd: {"state_dict": {f"module.{k}": v for k, v in sd.items()}},
        lambda sd: {
            **{f"encoder.{k}": v for k, v in sd.items()},
            "projector.0.weight": torch.zeros(8, 2048),
        },
        lambda sd: {"model": {f"module.backbone.{k}": v for k, v in sd.items() if "fc" not in k}},
    ],
    ids=["bare", "state_dict", "module", "encoder+head", "backbone-nofc"],
)
def test_simclr_layouts(wrap, resnet50_random, tmp_path):
    path = tmp_path / "resnet50-1x.pth"
    torch.save(wrap(resnet50_random.state_dict()), path)
    enc = build_encoder("simclr-rn50", weights=path)
    ref = torchvision.models.resnet50()
    ref.load_state_dict(resnet50_random.state_dict())
    ref.fc = nn.Identity()
    with torch.no_grad():
        close(enc(X64), ref.eval()(X64))
    assert enc.preprocess.mean == (0.0, 0.0, 0.0) and enc.preprocess.std == (1.0, 1.0, 1.0)


def test_simclr_rejects_non_resnet(tmp_path):
    torch.save({"state_dict": {"foo.weight": torch.zeros(2)}}, tmp_path / "x.pth")
    with pytest.raises(SimViewError, match="not a torchvision ResNet50"):
        build_encoder("simclr-rn50", weights=tmp_path / "x.pth")
    torch.save(torchvision.models.resnet18().state_dict(), tmp_path / "r18.pth")
    with pytest.raises(SimViewError, match="missing keys|shape mismatch"):
        build_encoder("simclr-rn50", weights=tmp_path / "r18.pth")
    (tmp_path / "junk.pth").write_bytes(b"\x00garbage")
    with pytest.raises(SimViewError, match="cannot read weights file"):
        build_encoder("simclr-rn50", weights=tmp_path / "junk.pth")
