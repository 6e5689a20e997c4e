"""SimView's fine-tuning model: backbone, SimSiam projector and predictor, instance classifier.

SimView §III-B, following the official SimSiam (facebookresearch/simsiam, ``simsiam/builder.py``):

- backbone ``f``: the pretrained :class:`~simview.models.Encoder`, split into a frozen part and a
  trained part with ``Encoder.split(freeze_until)``; its output is the (B, d) feature used for
  retrieval;
- projector ``g``: three linear layers with BatchNorm, the last BN without affine parameters,
  ``d → d → d → D`` with ``D = 2048`` for ResNet50 and ``D = d`` (the backbone's width) otherwise
  (1280 for EfficientNet-Lite0);
- predictor ``h``: bottleneck ``D → D/4 → D`` (2048 → 512 → 2048 for ResNet50);
- classifier: one linear layer on the backbone feature, one output per instance id of the
  semantic map, initialised N(0, 0.01) with bias 0.

Module indices inside the projector and predictor match the official checkpoint
(``encoder.fc.0 … encoder.fc.7`` and ``predictor.0 … predictor.3``), so the ``simsiam-rn50``
heads load without renaming.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import torch
from torch import nn

from simview.models.encoders import build_simsiam_predictor, build_simsiam_projector

log = logging.getLogger(__name__)


def projection_mlp(in_dim: int, dim: int) -> nn.Sequential:
    """SimSiam projector: 3 linear layers with BN, the last BN without affine (SimSiam §3).

    The layout is :func:`simview.models.build_simsiam_projector` (the official one, so the
    checkpoint's ``module.encoder.fc.*`` loads into it strictly).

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


def _load_head(module: nn.Module, sd: Mapping[str, torch.Tensor], what: str) -> None:
    res = module.load_state_dict(
        _strip(sd, ("module.encoder.fc.", "encoder.fc.", "fc.", "module.predictor.", "predictor.")),
        strict=False,
    )
    if res.missing_keys or res.unexpected_keys:
        raise RuntimeError(
            f"{what} from encoder.extras does not match the SimSiam layout: "
            f"missing {res.missing_keys}, unexpected {res.unexpected_keys}"
        )


class SimViewModel(nn.Module):
    """Backbone (frozen + trained parts), projector, predictor and optional classifier.

    Args:
        frozen: the encoder's frozen part (``Encoder.split`` first output); may be empty.
        trainable: the encoder's trained part; ``trainable(frozen(x))`` is the (B, d) feature.
        feature_dim: d, the backbone feature width.
        arch: the encoder's architecture (selects the head widths, see :func:`head_dims`).
        num_classes: number of instance ids; 0 disables the classifier (presets c, d).
        extras: ``Encoder.extras``; ``"projector"`` / ``"predictor"`` state dicts in the official
            SimSiam layout initialise the heads (``simsiam-rn50``).

    The frozen part has ``requires_grad=False`` and stays in eval mode whatever
    :meth:`train` is called with, so its BatchNorm running statistics never change.
    """

    def __init__(
        self,
        frozen: nn.Module,
        trainable: nn.Module,
        *,
        feature_dim: int,
        arch: str,
        num_classes: int,
        extras: Mapping[str, object] | None = None,
    ) -> None:
        super().__init__()
        self.frozen = frozen
        self.trainable = trainable
        for p in self.frozen.parameters():
            p.requires_grad_(False)
        dim, hidden = head_dims(feature_dim, arch)
        self.projector = projection_mlp(feature_dim, dim)
        self.predictor = prediction_mlp(dim, hidden)
        extras = dict(extras or {})
        if isinstance(extras.get("projector"), Mapping):
            _load_head(self.projector, extras["projector"], "projector")  # type: ignore[arg-type]
            self.projector[6].bias.requires_grad_(False)
            log.info("projector initialised from encoder.extras")
        if isinstance(extras.get("predictor"), Mapping):
            _load_head(self.predictor, extras["predictor"], "predictor")  # type: ignore[arg-type]
            log.info("predictor initialised from encoder.extras")
        self.classifier: nn.Linear | None = None
        if num_classes > 0:
            self.classifier = nn.Linear(feature_dim, num_classes)
            nn.init.normal_(self.classifier.weight, mean=0.0, std=0.01)
            nn.init.zeros_(self.classifier.bias)
        self.train()

    def train(self, mode: bool = True) -> SimViewModel:
        """Set train/eval mode; the frozen part always stays in eval mode."""
        super().train(mode)
        self.frozen.eval()
        return self

    def encode_frozen(self, x: torch.Tensor) -> torch.Tensor:
        """Frozen part, without autograd: (B, 3, H, W) normalised images -> intermediate map."""
        with torch.no_grad():
            return self.frozen(x)

    def forward_from_frozen(
        self, h: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Trained part and heads on the frozen part's output.

        Args:
            h: output of :meth:`encode_frozen` (e.g. (B, C, H', W')).

        Returns:
            feature (B, d), z = projector (B, D), p = predictor (B, D), logits (B, K) or None.
        """
        f = self.trainable(h)
        z = self.projector(f)
        p = self.predictor(z)
        logits = self.classifier(f) if self.classifier is not None else None
        return f, z, p, logits

    def forward(
        self, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Full model on (B, 3, H, W) normalised images; see :meth:`forward_from_frozen`."""
        return self.forward_from_frozen(self.encode_frozen(x))

    def trainable_parameters(self) -> list[nn.Parameter]:
        """Parameters the optimiser updates (frozen part excluded)."""
        return [p for p in self.parameters() if p.requires_grad]
