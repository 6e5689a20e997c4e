from __future__ import annotations

import numpy as np
import torch
from torch import nn

G = torch.Generator().manual_seed(0)
X64 = torch.randn(2, 3, 64, 64, generator=G)
X224 = torch.randn(1, 3, 224, 224, generator=G)


def close(a: torch.Tensor, b: torch.Tensor, tol: float = 1e-5) -> None:
    """``assert_close`` with one absolute and relative tolerance."""
    torch.testing.assert_close(a, b, rtol=tol, atol=tol)


def randomize_(model: nn.Module, seed: int = 0) -> nn.Module:
    """Give every parameter and BN buffer distinct random values (so a swapped key shows)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * 0.05 + (1.0 if p.ndim == 1 else 0.0))
        for m in model.modules():
            if isinstance(m, nn.modules.batchnorm._BatchNorm) and m.running_mean is not None:
                m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=g) * 0.1)
                m.running_var.copy_(torch.rand(m.running_var.shape, generator=g) + 0.5)
    return model.eval()


def real_photos() -> list[np.ndarray]:
    """A few skimage photos (bundled with scikit-image, no download)."""
    import skimage.data as d

    return [d.chelsea(), d.coffee(), d.astronaut(), d.rocket(), d.stereo_motorcycle()[0]]
