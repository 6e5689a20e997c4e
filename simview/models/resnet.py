"""ResNet50 in the torchvision layout: SimSiam and SimCLR weights.

| key | network | official weights file | features |
|---|---|---|---|
| ``simsiam-rn50`` | torchvision ResNet50 | ``checkpoint_0099.pth.tar`` | 2048 |
| ``simclr-rn50`` | torchvision ResNet50 | ``resnet50-1x.pth`` | 2048 |

SimCLR v1 (TF, converted by tonylins/simclr-converter) takes [0, 1] input without
normalisation. A SimSiam checkpoint also holds the projector and predictor; their state dicts
are checked against the official layout (:func:`simsiam_head_layout`) and kept as data in
``Encoder.extras``; the modules that load them are training's (:mod:`simview.train.heads`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from simview.errors import SimViewError
from simview.models.base import RANDOM_INIT, Encoder
from simview.models.preprocess import IMAGENET_MEAN, IMAGENET_STD, UNIT_STD, ZERO_MEAN, Preprocess
from simview.models.registry import ENCODERS
from simview.models.weights import (
    WeightsSpec,
    check_layout,
    clone_state,
    load_exact,
    read_checkpoint,
    resolve_weights,
    sha256_file,
    split_prefix,
    strip_prefixes,
    unwrap_state_dict,
)

log = logging.getLogger(__name__)

ARCH = "ResNet50"


class ResNet50Encoder(Encoder):
    """torchvision ResNet50 with ``fc = Identity``: 2048-d global-average-pooled features.

    Freeze points: ``none``, ``conv1`` (stem incl. max-pool), ``layer1`` … ``layer4``.
    Default ``layer3``: conv1…layer3 frozen, layer4 trained.
    """

    def stages(self) -> list[tuple[str, nn.Module]]:
        """See :meth:`Encoder.stages`."""
        n: Any = self.net
        return [
            ("conv1", nn.Sequential(n.conv1, n.bn1, n.relu, n.maxpool)),
            ("layer1", n.layer1),
            ("layer2", n.layer2),
            ("layer3", n.layer3),
            ("layer4", n.layer4),
            ("pool", nn.Sequential(n.avgpool, nn.Flatten(1))),
        ]


def _resnet50() -> nn.Module:
    import torchvision  # slow to import (~1 s): only when a network is built

    net = torchvision.models.resnet50(weights=None)
    net.fc = nn.Identity()
    return net


def _batchnorm(prefix: str, n: int, *, affine: bool = True) -> dict[str, tuple[int, ...]]:
    out: dict[str, tuple[int, ...]] = {}
    if affine:
        out |= {f"{prefix}.weight": (n,), f"{prefix}.bias": (n,)}
    return out | {
        f"{prefix}.running_mean": (n,),
        f"{prefix}.running_var": (n,),
        f"{prefix}.num_batches_tracked": (),
    }


def simsiam_head_layout(
    in_dim: int = 2048, dim: int = 2048, pred_dim: int = 512
) -> tuple[dict[str, tuple[int, ...]], dict[str, tuple[int, ...]]]:
    """Key -> shape of the official SimSiam projector and predictor (facebookresearch/simsiam).

    Projector (``encoder.fc``): 0 Linear(in, in, no bias), 1 BN, 3 Linear(in, in, no bias),
    4 BN, 6 Linear(in, dim), 7 BN(dim, affine=False). Predictor: 0 Linear(dim, pred_dim, no
    bias), 1 BN, 3 Linear(pred_dim, dim). :func:`simview.train.heads.build_simsiam_projector`
    and ``build_simsiam_predictor`` build modules with exactly these state dicts.

    Returns:
        (projector layout, predictor layout).
    """
    projector = {"0.weight": (in_dim, in_dim), **_batchnorm("1", in_dim)}
    projector |= {"3.weight": (in_dim, in_dim), **_batchnorm("4", in_dim)}
    projector |= {"6.weight": (dim, in_dim), "6.bias": (dim,), **_batchnorm("7", dim, affine=False)}
    predictor = {"0.weight": (pred_dim, dim), **_batchnorm("1", pred_dim)}
    predictor |= {"3.weight": (dim, pred_dim), "3.bias": (dim,)}
    return projector, predictor


SIMSIAM_WEIGHTS = WeightsSpec(
    "checkpoint_0099.pth.tar",
    "https://dl.fbaipublicfiles.com/simsiam/models/100ep-256bs/pretrain/checkpoint_0099.pth.tar "
    "(facebookresearch/simsiam, ResNet50 100 ep; the 512-batch model at .../100ep/pretrain/ "
    "has the same layout)",
)


@ENCODERS.register("simsiam-rn50", arch=ARCH, weights=SIMSIAM_WEIGHTS)
def simsiam_rn50(*, weights: Path | None = None, load: bool = True) -> Encoder:
    """SimSiam ResNet50 (Chen & He 2021), features before the projector.

    The official checkpoint is ``{"state_dict": {"module.encoder.*", "module.predictor.*"}, ...}``
    with the projector at ``module.encoder.fc.*``. The projector and predictor state dicts go
    to ``extras["projector"]`` / ``extras["predictor"]`` (training loads
    them into :func:`simview.train.heads.build_simsiam_projector` / ``build_simsiam_predictor``).
    """
    path = resolve_weights("simsiam-rn50", SIMSIAM_WEIGHTS, weights) if load else None
    net = _resnet50()
    extras: dict[str, Any] = {}
    sha = RANDOM_INIT
    if path is not None:
        sd = strip_prefixes(unwrap_state_dict(read_checkpoint(path), path), ("module.",))
        enc = split_prefix(sd, "encoder.")
        pred = split_prefix(sd, "predictor.")
        other = [k for k in sd if not k.startswith(("encoder.", "predictor."))]
        if other or not enc or not pred:
            raise SimViewError(
                f"{path} is not a SimSiam checkpoint: expected only module.encoder.* and "
                f"module.predictor.* keys, found {len(enc)} encoder, {len(pred)} predictor, "
                f"{len(other)} other keys (e.g. {', '.join(other[:3]) or '-'})"
            )
        proj = split_prefix(enc, "fc.")
        load_exact(
            net,
            {k: v for k, v in enc.items() if not k.startswith("fc.")},
            what="a SimSiam ResNet50 checkpoint (module.encoder.* backbone)",
            path=path,
        )
        if "6.weight" not in proj or "0.weight" not in pred:
            raise SimViewError(
                f"{path}: SimSiam projector/predictor keys fc.6 / predictor.0 missing"
            )
        dim, in_dim = proj["6.weight"].shape
        pred_dim = pred["0.weight"].shape[0]
        proj_layout, pred_layout = simsiam_head_layout(in_dim, dim, pred_dim)
        check_layout(
            proj_layout,
            proj,
            what="a SimSiam checkpoint (module.encoder.fc.* projector)",
            path=path,
        )
        check_layout(pred_layout, pred, what="a SimSiam checkpoint (module.predictor.*)", path=path)
        extras = {"projector": clone_state(proj), "predictor": clone_state(pred)}
        sha = sha256_file(path)
    return ResNet50Encoder(
        net,
        name="simsiam-rn50",
        arch=ARCH,
        dim=2048,
        preprocess=Preprocess(256, 224, IMAGENET_MEAN, IMAGENET_STD),
        weights_sha256=sha,
        default_freeze="layer3",
        extras=extras,
    )


SIMCLR_WEIGHTS = WeightsSpec(
    "resnet50-1x.pth",
    "google-research/simclr (gs://simclr-checkpoints/simclrv1/pretrain/ResNet50_1x.zip), "
    "converted to a torchvision state dict with https://github.com/tonylins/simclr-converter",
)


def _find_resnet_prefix(sd: Mapping[str, torch.Tensor]) -> str | None:
    """The key prefix under which a torchvision ResNet lives (``""``, ``module.encoder.``, ...)."""
    cands = sorted(
        (k[: -len("conv1.weight")] for k in sd if k.endswith("conv1.weight")),
        key=len,
    )
    for p in cands:
        if f"{p}layer1.0.conv1.weight" in sd and f"{p}bn1.running_mean" in sd:
            return p
    return None


@ENCODERS.register("simclr-rn50", arch=ARCH, weights=SIMCLR_WEIGHTS)
def simclr_rn50(*, weights: Path | None = None, load: bool = True) -> Encoder:
    """SimCLR ResNet50 (Chen et al. 2020) from a torchvision-layout state dict; 2048-d.

    Accepts a bare state dict or ``{"state_dict": ...}``, under any common prefix
    (``module.``, ``encoder.``, ``backbone.``, ...); ``fc.*`` and keys outside the backbone
    (projection heads) are dropped. Input is [0, 1] without normalisation (TF SimCLR v1).
    """
    path = resolve_weights("simclr-rn50", SIMCLR_WEIGHTS, weights) if load else None
    net = _resnet50()
    sha = RANDOM_INIT
    if path is not None:
        sd = unwrap_state_dict(read_checkpoint(path), path)
        prefix = _find_resnet_prefix(sd)
        if prefix is None:
            raise SimViewError(
                f"{path} is not a torchvision ResNet50 state dict (no conv1.weight / layer1.* keys)"
            )
        body = split_prefix(sd, prefix)
        dropped = [k for k in body if k.startswith("fc.")]
        body = {k: v for k, v in body.items() if not k.startswith("fc.")}
        log.debug(
            "simclr-rn50: prefix %r, dropped %d fc keys and %d keys outside the backbone",
            prefix,
            len(dropped),
            len(sd) - len(body) - len(dropped),
        )
        load_exact(net, body, what="a torchvision ResNet50 state dict", path=path)
        sha = sha256_file(path)
    return ResNet50Encoder(
        net,
        name="simclr-rn50",
        arch=ARCH,
        dim=2048,
        preprocess=Preprocess(256, 224, ZERO_MEAN, UNIT_STD),
        weights_sha256=sha,
        default_freeze="layer3",
    )
