"""Configuration of a SimView fine-tuning run (defaults: the SimView paper, §IV-A)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simview.errors import SimViewError
from simview.train.augment import AugmentConfig
from simview.train.data import PAIRS
from simview.train.presets import get_preset


@dataclass(frozen=True)
class FinetuneConfig:
    """Everything that decides a fine-tuning run's result (plus a few that only decide speed).

    Attributes:
        encoder: encoder spec for ``simview.models.build_encoder`` (``effnet-lite0``, …).
        weights: explicit weights file for the encoder, or None for its default file.
        preset: ``a`` | ``b`` | ``c`` | ``d`` (see :mod:`simview.train.presets`); ``b`` = SimView.
        freeze_until: last frozen stage for partial presets (one of ``Encoder.freeze_points``),
            ``"none"`` to train everything, or None for the encoder's ``default_freeze``.
            Ignored (everything trains) for presets a and c.
        epochs: number of epochs (paper: 100).
        batch_size: pairs per SGD step (paper: 32).
        lr: base learning rate (paper: 0.07), cosine-decayed per epoch to 0.
        momentum: SGD momentum (0.9).
        weight_decay: SGD weight decay (1.5e-6).
        pairs: ``same-crop`` (two views of one crop, the paper) or ``cross-view`` (a different
            observation of the same instance).
        cached: precompute the frozen part on a bank of views (None = on for partial presets).
        bank_size: A, augmented views per crop in the bank (8).
        max_per_instance: keep at most this many observations per instance (seeded), or None.
        context: also train on each kept observation's context crop (``simview explore
            --context``) as one more crop labelled with its instance id; False is the paper.
        seed: seed of every random choice (subsample, heads init, views, order).
        precision: ``auto`` (bf16 autocast where the hardware has fast bf16), ``bf16`` or ``fp32``.
        channels_last: channels-last memory format (on CPU it makes the depthwise-conv
            backward of EfficientNet ~3x faster).
        device: ``auto`` (CUDA when available), ``cpu`` or ``cuda``.
        augment: augmentation parameters (size is taken from the encoder's preprocessing).
        progress: show progress bars (does not affect the result).
    """

    encoder: str = "effnet-lite0"
    weights: Path | None = None
    preset: str = "b"
    freeze_until: str | None = None
    epochs: int = 100
    batch_size: int = 32
    lr: float = 0.07
    momentum: float = 0.9
    weight_decay: float = 1.5e-6
    pairs: str = "same-crop"
    cached: bool | None = None
    bank_size: int = 8
    max_per_instance: int | None = None
    context: bool = False
    seed: int = 0
    precision: str = "auto"
    channels_last: bool = True
    device: str = "auto"
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    progress: bool = False

    def __post_init__(self) -> None:
        """Reject impossible settings with one clear line."""
        preset = get_preset(self.preset)
        if self.epochs < 1:
            raise SimViewError(f"--epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 2:
            raise SimViewError(f"--batch-size must be >= 2 (BatchNorm), got {self.batch_size}")
        if not self.lr > 0:
            raise SimViewError(f"--lr must be > 0, got {self.lr}")
        if self.pairs not in PAIRS:
            raise SimViewError(f"--pairs must be one of {', '.join(PAIRS)}, got {self.pairs!r}")
        if self.precision not in ("auto", "bf16", "fp32"):
            raise SimViewError(f"precision must be auto, bf16 or fp32, got {self.precision!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise SimViewError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.bank_size < 1:
            raise SimViewError(f"--bank-size must be >= 1, got {self.bank_size}")
        if self.cached and not preset.partial:
            raise SimViewError(
                f"--cached needs a frozen part, but preset {preset.name} trains every layer; "
                "use --no-cached or preset b/d"
            )

    @property
    def use_cache(self) -> bool:
        """Whether this run trains from a bank of frozen-part outputs."""
        partial = get_preset(self.preset).partial
        return partial if self.cached is None else bool(self.cached and partial)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (paths as strings) for checkpoints and metrics."""
        d = dataclasses.asdict(self)
        d["weights"] = None if self.weights is None else str(self.weights)
        d["augment"] = {k: list(v) if isinstance(v, tuple) else v for k, v in d["augment"].items()}
        if not self.context:
            del d["context"]  # the paper's setting keeps the keys of runs made before it existed
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FinetuneConfig:
        """Inverse of :meth:`to_dict`."""
        d = dict(d)
        aug: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("augment", {}).items()
        }
        w = d.pop("weights", None)
        return cls(weights=None if w is None else Path(w), augment=AugmentConfig(**aug), **d)


#: Fields that may differ between a run and its resumption without changing the result.
RESUME_FREE = ("progress",)
