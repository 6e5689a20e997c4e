"""SimSiam heads in the official layout (projector, predictor) and their loading from extras."""

import pytest
import torch
from torch import nn

from simview.train.heads import (
    build_simsiam_predictor,
    build_simsiam_projector,
    head_dims,
    load_head,
    prediction_mlp,
    projection_mlp,
)


def test_head_shapes():
    assert head_dims(2048, "ResNet50") == (2048, 512)
    assert head_dims(1280, "EfficientNet-Lite0") == (1280, 320)
    proj = projection_mlp(16, 32)
    lin = [m for m in proj if isinstance(m, nn.Linear)]
    bns = [m for m in proj if isinstance(m, nn.BatchNorm1d)]
    assert [(m.in_features, m.out_features) for m in lin] == [(16, 16), (16, 16), (16, 32)]
    assert [b.affine for b in bns] == [True, True, False]
    pred = prediction_mlp(32, 8)
    lin = [m for m in pred if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in lin] == [(32, 8), (8, 32)]


def test_official_layout_keys():
    assert [k for k in build_simsiam_projector(8, 4).state_dict() if k.endswith("weight")] == [
        "0.weight",
        "1.weight",
        "3.weight",
        "4.weight",
        "6.weight",
    ]
    assert list(build_simsiam_predictor(4, 2).state_dict()) == [
        "0.weight",
        "1.weight",
        "1.bias",
        "1.running_mean",
        "1.running_var",
        "1.num_batches_tracked",
        "3.weight",
        "3.bias",
    ]


def test_projection_mlp_keeps_the_last_bias_out_of_training():
    proj = projection_mlp(8, 4)
    assert not proj[6].bias.requires_grad
    assert all(p.requires_grad for n, p in proj.named_parameters() if n != "6.bias")


@pytest.mark.parametrize("prefix", ["", "fc.", "encoder.fc.", "module.encoder.fc."])
def test_load_head_strips_checkpoint_prefixes(prefix):
    torch.manual_seed(0)
    src, dst = build_simsiam_projector(8, 4), build_simsiam_projector(8, 4)
    for t in src.parameters():
        t.data.normal_()
    load_head(dst, {f"{prefix}{k}": v for k, v in src.state_dict().items()}, "projector")
    for a, b in zip(dst.state_dict().values(), src.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    with pytest.raises(RuntimeError, match="projector from encoder.extras"):
        load_head(dst, {"0.weight": src[0].weight}, "projector")
