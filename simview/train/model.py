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

The projector and predictor are built by :mod:`simview.train.heads` in the official layout, so
the ``simsiam-rn50`` heads in ``Encoder.extras`` load without renaming.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import torch
from torch import nn

from simview.train.heads import head_dims, load_head, prediction_mlp, projection_mlp

log = logging.getLogger(__name__)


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
        projector, predictor = extras.get("projector"), extras.get("predictor")
        if isinstance(projector, Mapping):
            load_head(self.projector, projector, "projector")
            self.projector[6].bias.requires_grad_(False)
            log.info("projector initialised from encoder.extras")
        if isinstance(predictor, Mapping):
            load_head(self.predictor, predictor, "predictor")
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
