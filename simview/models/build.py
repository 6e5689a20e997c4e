"""Building encoders from specs, and what a spec names without building it.

This module imports every encoder family, so that their ``@ENCODERS.register`` calls have run
(the registry itself is a leaf and imports none of them).
"""

from __future__ import annotations

from pathlib import Path

# isort: off
# Registration order is the order of ``simview weights list`` and of the default methods
# table: the default encoder first, then the paper's comparison.
from simview.models import effnet  # noqa: F401
from simview.models import resnet  # noqa: F401
from simview.models import dinov2  # noqa: F401
from simview.models import clip  # noqa: F401

# isort: on
from simview.models.base import Encoder
from simview.models.finetuned import load_finetuned, read_finetuned
from simview.models.registry import ENCODERS, Entry
from simview.models.spec import EncoderSpec
from simview.models.weights import find_weights


def _entry(spec: EncoderSpec) -> Entry:
    return ENCODERS.get(spec.name)


def build_encoder(
    spec: str | EncoderSpec, *, weights: Path | str | None = None, load: bool = True
) -> Encoder:
    """Build an encoder from a registry key or ``simview:PATH``.

    Args:
        spec: ``effnet-lite0``, ``simsiam-rn50``, ``simclr-rn50``, ``dinov2-vitb14``,
            ``clip-rn50``, ``clip-vitb16`` or ``simview:PATH`` (a fine-tuned checkpoint), as
            text or parsed (:meth:`EncoderSpec.parse`).
        weights: explicit weights file (``--weights``); ignored for ``simview:PATH``.
        load: False builds the architecture with random init (no weights file needed).

    Returns:
        The encoder in eval mode, on the CPU, float32.

    Raises:
        SimViewError: unknown spec, missing or malformed weights.
    """
    parsed = EncoderSpec.parse(spec)
    if parsed.checkpoint is not None:
        return load_finetuned(parsed.checkpoint)
    entry = _entry(parsed)
    enc = entry.factory(weights=Path(weights) if weights is not None else None, load=load)
    return enc.eval()


def encoder_arch(spec: str | EncoderSpec) -> str:
    """The architecture a spec builds (``"ResNet50"``), without building the network.

    For ``simview:PATH`` it is the architecture of the checkpoint's base encoder (the file is
    read, the network is not built).

    Raises:
        SimViewError: an unknown key; a missing or malformed checkpoint.
    """
    parsed = EncoderSpec.parse(spec)
    if parsed.checkpoint is not None:
        _, obj = read_finetuned(parsed.checkpoint)
        return ENCODERS.get(str(obj["base"])).arch
    return _entry(parsed).arch


def weights_file(spec: str | EncoderSpec) -> Path | None:
    """The file a spec's weights are read from, found the way :func:`build_encoder` finds it.

    For ``simview:PATH`` it is the checkpoint's absolute path, whether or not the file exists
    (so that callers can name it); for a registry key, the first existing candidate of
    :func:`~simview.models.weights.find_weights`, or None when the file is not found.

    Raises:
        SimViewError: an unknown key.
    """
    parsed = EncoderSpec.parse(spec)
    if parsed.checkpoint is not None:
        return parsed.checkpoint
    return find_weights(_entry(parsed).weights)
