import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from simview.train.losses import negative_cosine, simview_loss


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 6), st.integers(2, 9))
def test_loss_symmetric_in_the_views(seed, b, k):
    g = torch.Generator().manual_seed(seed)
    p1, p2, z1, z2 = (torch.randn(b, 8, generator=g) for _ in range(4))
    y1, y2 = torch.randn(b, k, generator=g), torch.randn(b, k, generator=g)
    lab = torch.randint(0, k, (b,), generator=g)
    a = simview_loss(p1, p2, z1, z2, y1, y2, lab)
    s = simview_loss(p2, p1, z2, z1, y2, y1, lab)
    for key in ("loss", "simsiam", "ce"):
        torch.testing.assert_close(a[key], s[key])
    assert -1.0 - 1e-6 <= float(a["simsiam"]) <= 1.0 + 1e-6


def test_identical_views_give_minus_one_plus_ce():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(5, 12, generator=g)
    logits = torch.randn(5, 4, generator=g)
    lab = torch.tensor([0, 3, 1, 1, 2])
    out = simview_loss(z * 2.0, z * 0.5, z, z, logits, logits, lab)
    torch.testing.assert_close(out["simsiam"], torch.tensor(-1.0))
    # Brute-force CE: -log softmax of the true class, averaged.
    ce = (
        -torch.stack([logits[i].exp()[lab[i]] / logits[i].exp().sum() for i in range(5)])
        .log()
        .mean()
    )
    torch.testing.assert_close(out["ce"], ce)
    torch.testing.assert_close(out["loss"], -1.0 + ce)
    no_cls = simview_loss(z, z, z, z)
    assert "ce" not in no_cls
    torch.testing.assert_close(no_cls["loss"], torch.tensor(-1.0))


def test_stop_gradient_on_the_target():
    p = torch.randn(4, 6, requires_grad=True)
    z = torch.randn(4, 6, requires_grad=True)
    negative_cosine(p, z).backward()
    assert z.grad is None
    assert p.grad is not None and p.grad.abs().sum() > 0
    # Opposite vectors: +1.
    torch.testing.assert_close(negative_cosine(z.detach(), -z.detach()), torch.tensor(1.0))


def test_logits_need_labels():
    x = torch.randn(2, 3)
    with pytest.raises(ValueError):
        simview_loss(x, x, x, x, x, x, None)
