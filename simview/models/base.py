"""The :class:`Encoder` every family builds: a network, its preprocessing, its freeze points.

Every encoder is an :class:`Encoder`: a network under ``self.net`` plus its name, feature
dimension, preprocessing and the sha256 of the weights file it was loaded from. The families
(:mod:`~simview.models.effnet`, :mod:`~simview.models.resnet`, :mod:`~simview.models.dinov2`,
:mod:`~simview.models.clip`) subclass it to name their stages.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from simview.errors import SimViewError
from simview.models.preprocess import Preprocess

#: ``weights_sha256`` of an encoder built with ``load=False``.
RANDOM_INIT = "random-init"


class Encoder(nn.Module):
    """An image encoder with its preprocessing (SimView §III-A-3).

    Attributes:
        name: the spec it was built from (``effnet-lite0`` or ``simview:/abs/path.pt``).
        arch: the architecture, e.g. ``"ResNet50"``.
        dim: feature dimension.
        preprocess: resize / crop / mean / std its inputs need.
        weights_sha256: sha256 of the weights file (``"random-init"`` when built with load=False).
        default_freeze: the freeze point fine-tuning uses by default.
        extras: extra state from the checkpoint (SimSiam ``projector`` / ``predictor`` state
            dicts, the ImageNet ``classifier`` of effnet-lite0, fine-tuning heads).
        net: the wrapped network; ``state_dict()`` keys start with ``net.``.
    """

    def __init__(
        self,
        net: nn.Module,
        *,
        name: str,
        arch: str,
        dim: int,
        preprocess: Preprocess,
        weights_sha256: str,
        default_freeze: str,
        extras: dict[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.net = net
        self.name = name
        self.arch = arch
        self.dim = dim
        self.preprocess = preprocess
        self.weights_sha256 = weights_sha256
        self.default_freeze = default_freeze
        self.extras: dict[str, Any] = dict(extras or {})
        if default_freeze not in self.freeze_points:
            raise ValueError(f"default_freeze {default_freeze!r} not in {self.freeze_points}")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Features of a preprocessed batch.

        Args:
            x: (B, 3, crop, crop) float tensor, normalised with ``self.preprocess``.

        Returns:
            (B, dim) un-normalised features.
        """
        return self.net(x)

    def stages(self) -> list[tuple[str, nn.Module]]:
        """The network as an ordered list of (name, module) sharing parameters with ``net``.

        Applying the modules in order equals :meth:`forward`. The name of stage i is the freeze
        point that freezes stages 0..i; the last stage (pooling/head) is never a freeze point.
        """
        raise NotImplementedError

    @property
    def freeze_points(self) -> tuple[str, ...]:
        """Valid ``freeze_until`` values for :meth:`split`: ``"none"``, then stage names."""
        return ("none",) + tuple(n for n, _ in self.stages()[:-1])

    def split(self, freeze_until: str) -> tuple[nn.Module, nn.Module]:
        """Split into a frozen trunk and a trainable rest (SimView §III-B fine-tuning).

        Both parts share parameters with this encoder (training ``trainable`` updates it), and
        ``trainable(frozen(x)) == forward(x)``. Nothing is frozen here: the caller sets
        ``requires_grad_(False)`` / ``eval()`` on ``frozen``.

        Args:
            freeze_until: ``"none"`` (``frozen`` is the identity) or one of :attr:`freeze_points`;
                the named stage and every stage before it go to ``frozen``.

        Returns:
            (frozen, trainable) modules.

        Raises:
            SimViewError: unknown freeze point.
        """
        stages = self.stages()
        names = ["none"] + [n for n, _ in stages[:-1]]
        if freeze_until not in names:
            raise SimViewError(
                f"unknown freeze point {freeze_until!r} for {self.name}; "
                f"choose one of {', '.join(names)}"
            )
        k = names.index(freeze_until)  # number of stages frozen
        frozen: nn.Module = nn.Sequential(*[m for _, m in stages[:k]]) if k else nn.Identity()
        trainable = nn.Sequential(*[m for _, m in stages[k:]])
        return frozen, trainable

    def extra_repr(self) -> str:
        """Name, architecture and dimension in the module's repr."""
        return f"name={self.name!r}, arch={self.arch!r}, dim={self.dim}"
