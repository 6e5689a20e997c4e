import pytest
import torch
from torch import nn

from simview.train.augment import AugmentConfig, BatchAugment
from simview.train.heads import prediction_mlp, projection_mlp
from simview.train.losses import SimViewTask
from simview.train.model import SimViewModel


def test_classifier_init():
    torch.manual_seed(0)
    m = SimViewModel(nn.Identity(), nn.Flatten(), feature_dim=512, arch="x", num_classes=300)
    w = m.classifier.weight
    assert w.shape == (300, 512)
    assert abs(float(w.detach().std()) - 0.01) < 5e-4 and abs(float(w.detach().mean())) < 5e-4
    assert float(m.classifier.bias.detach().abs().max()) == 0.0
    none = SimViewModel(nn.Identity(), nn.Flatten(), feature_dim=8, arch="x", num_classes=0)
    assert none.classifier is None


def test_heads_load_from_official_layout():
    torch.manual_seed(1)
    src_p, src_q = projection_mlp(16, 16), prediction_mlp(16, 4)
    for t in list(src_p.parameters()) + list(src_q.parameters()):
        t.data.normal_()
    extras = {
        "projector": {f"module.encoder.fc.{k}": v for k, v in src_p.state_dict().items()},
        "predictor": {f"module.predictor.{k}": v for k, v in src_q.state_dict().items()},
    }
    m = SimViewModel(
        nn.Identity(), nn.Flatten(), feature_dim=16, arch="x", num_classes=2, extras=extras
    )
    for a, b in zip(m.projector.state_dict().values(), src_p.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    for a, b in zip(m.predictor.state_dict().values(), src_q.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b)
    bad = {"projector": {"weird.weight": torch.zeros(1)}}
    with pytest.raises(RuntimeError, match="SimSiam layout"):
        SimViewModel(
            nn.Identity(), nn.Flatten(), feature_dim=16, arch="x", num_classes=2, extras=bad
        )


def _snapshot(mod):
    return {k: v.detach().clone() for k, v in mod.state_dict().items()}


@pytest.mark.parametrize("point", ["stem", "stage1", "stage2"])
def test_step_keeps_frozen_part_and_trains_the_rest(encoder_cls, point):
    enc = encoder_cls()
    frozen, trainable = enc.split(point)
    m = SimViewModel(frozen, trainable, feature_dim=16, arch="TinyNet", num_classes=3)
    m.train()
    assert all(not x.training for x in m.frozen.modules())
    assert all(x.training for x in m.trainable.modules())
    before_frozen, before_train = _snapshot(m.frozen), _snapshot(m.trainable)
    before_cls = m.classifier.weight.detach().clone()
    aug = BatchAugment(AugmentConfig(size=32), (0.5,) * 3, (0.25,) * 3)
    g = torch.Generator().manual_seed(0)
    x = torch.randint(0, 256, (6, 3, 32, 32), dtype=torch.uint8, generator=g)
    y = torch.tensor([0, 1, 2, 0, 1, 2])
    opt = torch.optim.SGD(m.trainable_parameters(), lr=0.5, momentum=0.9)
    terms = SimViewTask(m)(aug(x, g), aug(x, g), y)
    opt.zero_grad()
    terms["loss"].backward()
    # Gradients: classifier, predictor, projector and every trained backbone weight get one.
    for name, p in m.named_parameters():
        if name.startswith("frozen."):
            assert not p.requires_grad and p.grad is None, name
        elif name != "projector.6.bias":
            assert p.grad is not None and p.grad.abs().sum() > 0, name
    opt.step()
    for k, v in _snapshot(m.frozen).items():
        torch.testing.assert_close(v, before_frozen[k], rtol=0, atol=0, msg=k)
    after = _snapshot(m.trainable)
    for k, v in before_train.items():  # trained BN keeps learning statistics, weights move
        if k.endswith(("running_mean", "weight")):
            assert not torch.equal(after[k], v), k
    assert not torch.equal(m.classifier.weight, before_cls)


def test_train_all_trains_everything(encoder_cls):
    enc = encoder_cls()
    frozen, trainable = enc.split("none")
    m = SimViewModel(frozen, trainable, feature_dim=16, arch="TinyNet", num_classes=2)
    assert len(list(m.frozen.parameters())) == 0
    n_enc = sum(p.numel() for p in enc.parameters())
    n_tr = sum(p.numel() for p in m.trainable_parameters())
    heads = sum(p.numel() for p in m.parameters()) - n_enc
    assert n_tr == n_enc + heads - m.projector[6].bias.numel()
