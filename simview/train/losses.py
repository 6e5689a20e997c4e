"""SimView's loss (SimView §III-B, Eq. 1–3).

``L = ½ [D(p1, sg(z2)) + D(p2, sg(z1))] + ½ [CE(ŷ1, y) + CE(ŷ2, y)]``

with ``D`` the negative cosine similarity, ``sg`` the stop-gradient, ``p = h(z)`` the predictor
output, ``z = g(f(x))`` the projector output and ``ŷ`` the instance classifier's logits on the
backbone feature ``f(x)``. The SimSiam term lies in [-1, 1] (−1 when the views agree).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from simview.train.model import SimViewModel


def negative_cosine(p: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """``D(p, sg(z))``: mean negative cosine similarity with a stop-gradient on ``z``.

    Args:
        p: (B, D) predictor outputs.
        z: (B, D) projector outputs of the other view (detached here).

    Returns:
        Scalar in [-1, 1].
    """
    return -F.cosine_similarity(p, z.detach(), dim=-1).mean()


def simview_loss(
    p1: torch.Tensor,
    p2: torch.Tensor,
    z1: torch.Tensor,
    z2: torch.Tensor,
    logits1: torch.Tensor | None = None,
    logits2: torch.Tensor | None = None,
    labels: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The symmetric SimSiam term plus, when logits are given, the symmetric instance CE.

    Args:
        p1: (B, D) predictor output of view 1.
        p2: (B, D) predictor output of view 2.
        z1: (B, D) projector output of view 1.
        z2: (B, D) projector output of view 2.
        logits1: (B, K) classifier logits of view 1, or None (presets c, d).
        logits2: (B, K) classifier logits of view 2, or None.
        labels: (B,) int64 class indices in [0, K) (the pseudo-labels: instance ids).

    Returns:
        ``{"loss", "simsiam"}`` and, with a classifier, ``"ce"``; all scalars, ``loss`` the sum.
    """
    sim = 0.5 * (negative_cosine(p1, z2) + negative_cosine(p2, z1))
    out = {"simsiam": sim}
    loss = sim
    if logits1 is not None and logits2 is not None:
        if labels is None:
            raise ValueError("labels are required with classifier logits")
        ce = 0.5 * (
            F.cross_entropy(logits1.float(), labels) + F.cross_entropy(logits2.float(), labels)
        )
        out["ce"] = ce
        loss = loss + ce
    out["loss"] = loss
    return out


class SimViewTask:
    """One training step's forward pass: two views in, a dict of loss terms out.

    Args:
        model: the :class:`SimViewModel`.

    Calling the task with a pair returns ``{"loss", "simsiam", ["ce", "acc"]}``; ``acc`` (the
    classifier's training accuracy over both views, no gradient) is a metric, not a loss term.
    """

    def __init__(self, model: SimViewModel) -> None:
        self.model = model

    def __call__(
        self, v1: torch.Tensor, v2: torch.Tensor, labels: torch.Tensor, *, from_frozen: bool = False
    ) -> dict[str, torch.Tensor]:
        """Loss terms for a batch of pairs.

        Args:
            v1: (B, 3, H, W) normalised images of view 1, or with ``from_frozen`` the frozen
                part's outputs (cached mode).
            v2: the same for view 2.
            labels: (B,) int64 class indices.
            from_frozen: the inputs are already frozen-part outputs.

        Returns:
            Dict of scalar tensors; ``loss`` is the one to back-propagate.
        """
        fwd = self.model.forward_from_frozen if from_frozen else self.model
        b = v1.shape[0]
        # The official SimSiam runs the two views as separate batches (BN statistics per view).
        _, z1, p1, y1 = fwd(v1)
        _, z2, p2, y2 = fwd(v2)
        terms = simview_loss(p1, p2, z1, z2, y1, y2, labels)
        if y1 is not None and y2 is not None:
            with torch.no_grad():
                hit = (y1.argmax(1) == labels).sum() + (y2.argmax(1) == labels).sum()
                terms["acc"] = hit.float() / (2 * b)
        return terms
