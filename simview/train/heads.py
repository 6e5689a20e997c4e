"""SimSiam heads in the official layout: projector ``g`` and predictor ``h`` (SimView §III-B).

Following facebookresearch/simsiam (``simsiam/builder.py``): module indices inside the projector
and predictor match the official checkpoint (``encoder.fc.0 … encoder.fc.7`` and
``predictor.0 … predictor.3``), so the heads that ``simsiam-rn50`` carries in
``Encoder.extras`` load without renaming. :func:`simview.models.resnet.simsiam_head_layout`
describes the same state dicts, key by key, for checking checkpoints without building modules.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
from torch import nn


def build_simsiam_projector(in_dim: int = 2048, dim: int = 2048) -> nn.Sequential:
    """The SimSiam projector in the official layout (``encoder.fc`` of facebookresearch/simsiam).

    Keys: 0 Linear(in, in, no bias), 1 BN, 3 Linear(in, in, no bias), 4 BN, 6 Linear(in, dim),
    7 BN(dim, affine=False).

    Args:
        in_dim: backbone feature dimension (2048 for ResNet50).
        dim: projection dimension.

    Returns:
        (B, in_dim) -> (B, dim) module.
    """
    return nn.Sequential(
        nn.Linear(in_dim, in_dim, bias=False),
        nn.BatchNorm1d(in_dim),
        nn.ReLU(inplace=True),
        nn.Linear(in_dim, in_dim, bias=False),
        nn.BatchNorm1d(in_dim),
        nn.ReLU(inplace=True),
        nn.Linear(in_dim, dim),
        nn.BatchNorm1d(dim, affine=False),
    )


def build_simsiam_predictor(dim: int = 2048, pred_dim: int = 512) -> nn.Sequential:
    """The SimSiam predictor in the official layout: 0 Linear(no bias), 1 BN, 3 Linear.

    Args:
        dim: projection dimension.
        pred_dim: bottleneck dimension.

    Returns:
        (B, dim) -> (B, dim) module.
    """
    return nn.Sequential(
        nn.Linear(dim, pred_dim, bias=False),
        nn.BatchNorm1d(pred_dim),
        nn.ReLU(inplace=True),
        nn.Linear(pred_dim, dim),
    )


def projection_mlp(in_dim: int, dim: int) -> nn.Sequential:
    """SimSiam projector: 3 linear layers with BN, the last BN without affine (SimSiam §3).

    The layout is :func:`build_simsiam_projector` (the official one, so the checkpoint's
    ``module.encoder.fc.*`` loads into it strictly).

    Args:
        in_dim: backbone feature width d.
        dim: output width D.

    Returns:
        Module mapping (B, d) to (B, D).
    """
    mlp = build_simsiam_projector(in_dim, dim)
    # The official code keeps fc[6].bias out of training: it is followed by an affine-free BN
    # that removes any constant shift, so it would only drift under weight decay.
    mlp[6].bias.requires_grad_(False)
    return mlp


def prediction_mlp(dim: int, hidden: int) -> nn.Sequential:
    """SimSiam predictor: bottleneck ``D → hidden → D`` (SimSiam §3), official layout.

    Args:
        dim: projector width D.
        hidden: bottleneck width (D/4).

    Returns:
        Module mapping (B, D) to (B, D).
    """
    return build_simsiam_predictor(dim, hidden)


def head_dims(encoder_dim: int, arch: str) -> tuple[int, int]:
    """Projector width D and predictor bottleneck for a backbone.

    Args:
        encoder_dim: backbone feature width d.
        arch: the encoder's architecture name (``Encoder.arch``).

    Returns:
        (D, D // 4): (2048, 512) for ResNet50, else (d, d // 4).
    """
    dim = 2048 if arch.lower().replace("-", "") == "resnet50" else int(encoder_dim)
    return dim, max(1, dim // 4)


def _strip(sd: Mapping[str, torch.Tensor], prefixes: tuple[str, ...]) -> dict[str, torch.Tensor]:
    out = {}
    for k, v in sd.items():
        for p in prefixes:
            if k.startswith(p):
                k = k[len(p) :]
                break
        out[k] = v
    return out


def load_head(module: nn.Module, sd: Mapping[str, torch.Tensor], what: str) -> None:
    """Load a head's state dict from ``Encoder.extras`` (official or bare key prefixes).

    Raises:
        RuntimeError: keys that do not match the head's layout.
    """
    res = module.load_state_dict(
        _strip(sd, ("module.encoder.fc.", "encoder.fc.", "fc.", "module.predictor.", "predictor.")),
        strict=False,
    )
    if res.missing_keys or res.unexpected_keys:
        raise RuntimeError(
            f"{what} from encoder.extras does not match the SimSiam layout: "
            f"missing {res.missing_keys}, unexpected {res.unexpected_keys}"
        )
