"""The memory's only link to :mod:`simview.models`: build an encoder, embed images, sign it.

Everything torch-related that the memory stage needs goes through this module, imported
lazily, so :mod:`simview.memory.store` and :mod:`simview.memory.retrieve` stay NumPy-only.
An :class:`EncoderSignature` is what travels with the features in a memory's header: a memory
refuses queries whose signature differs (SimView design: "an encoder's preprocessing travels
with its features").
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from simview.errors import SimViewError
from simview.images import open_rgb

if TYPE_CHECKING:  # the encoder's type only; torch is imported when an encoder is built
    from simview.models import Encoder


@dataclass(frozen=True)
class EncoderSignature:
    """What identifies the feature space of an encoder.

    Attributes:
        name: encoder name (``Encoder.name``).
        weights_sha256: hex SHA-256 of the weights file the encoder was loaded from.
        preprocess: preprocessing (resize, crop, mean, std) as a JSON-compatible dict.
        dim: feature dimension.
    """

    name: str
    weights_sha256: str
    preprocess: dict[str, Any]
    dim: int

    def mismatch(self, other: EncoderSignature) -> str | None:
        """One line naming the first difference to ``other``, or None when they agree."""
        if self.name != other.name:
            return f"encoder name {other.name!r} != {self.name!r}"
        if self.weights_sha256 != other.weights_sha256:
            return (
                f"weights sha256 {other.weights_sha256[:12]}… != {self.weights_sha256[:12]}… "
                f"(same encoder {self.name!r}, different weights)"
            )
        if self.preprocess != other.preprocess:
            return f"preprocessing {other.preprocess} != {self.preprocess}"
        if self.dim != other.dim:
            return f"feature dimension {other.dim} != {self.dim}"
        return None


def _jsonable(value: Any) -> Any:
    """``value`` as plain JSON types (tuples → lists), as it reads back from a header."""
    return json.loads(json.dumps(value))


def preprocess_dict(preprocess: Any) -> dict[str, Any]:
    """A ``Preprocess`` record (dataclass, mapping or object) as a JSON-compatible dict."""
    if dataclasses.is_dataclass(preprocess) and not isinstance(preprocess, type):
        d = dataclasses.asdict(preprocess)
    elif isinstance(preprocess, dict):
        d = dict(preprocess)
    else:
        d = {k: v for k, v in vars(preprocess).items() if not k.startswith("_")}
    return _jsonable(d)  # type: ignore[no-any-return]


def signature_of(encoder: Encoder) -> EncoderSignature:
    """The :class:`EncoderSignature` of an ``Encoder`` (see docs/contracts.md, models)."""
    return EncoderSignature(
        name=str(encoder.name),
        weights_sha256=str(encoder.weights_sha256),
        preprocess=preprocess_dict(encoder.preprocess),
        dim=int(encoder.dim),
    )


def build_encoder(spec: str, *, weights: Path | None = None, device: str | None = None) -> Encoder:
    """Build an encoder with :func:`simview.models.build_encoder` (imports torch).

    Args:
        spec: encoder spec.
        weights: explicit weights file.
        device: ``auto`` | ``cpu`` | ``cuda``; default ``SIMVIEW_DEVICE`` or ``auto`` (CUDA
            when present; :mod:`simview.models.device`). :func:`embed` runs where it lives.
    """
    from simview.models import build_encoder as _build
    from simview.models.device import default_device, resolve_device

    dev = resolve_device(device) if device is not None else default_device()
    enc = _build(spec, weights=weights)
    return enc if dev.type == "cpu" else enc.to(dev)


#: Images decoded at once by :func:`embed` (a chunk's pixels are held in memory together).
EMBED_CHUNK = 1024


def embed(
    encoder: Encoder,
    images: Sequence[Path | str | np.ndarray],
    *,
    batch_size: int = 64,
    precision: str = "auto",
    progress: bool = False,
) -> np.ndarray:
    """Embed images with :func:`simview.models.embed_images`.

    Image files are decoded here, :data:`EMBED_CHUNK` at a time, by
    :func:`simview.images.open_rgb` (size limits and formats of ``docs/security.md``; pixels as
    stored, no EXIF rotation), so a bad crop is one line naming it.

    Args:
        encoder: an ``Encoder``.
        images: image paths or (H, W, 3) uint8 arrays, used as given.
        batch_size: images per forward pass.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
        progress: show a progress bar.

    Returns:
        (N, dim) float32, L2-normalised rows.

    Raises:
        SimViewError: an image file that is missing, unreadable, too large or not an image.
    """
    from simview.models import embed_images

    if not len(images):
        return np.zeros((0, int(encoder.dim)), np.float32)
    from tqdm import tqdm

    parts = []
    items = list(images)
    step = max(1, EMBED_CHUNK // max(batch_size, 1)) * max(batch_size, 1)  # whole batches
    with tqdm(total=len(items), unit="img", desc="embed", disable=not progress) as bar:
        for start in range(0, len(items), step):
            chunk = [
                im
                if isinstance(im, np.ndarray)
                else open_rgb(im, what="image", exif_transpose=False)
                for im in items[start : start + step]
            ]
            out = embed_images(encoder, chunk, batch_size=batch_size, precision=precision)
            parts.append(np.asarray(out, dtype=np.float32))
            bar.update(len(chunk))
    return np.concatenate(parts)


def check_unit_rows(x: np.ndarray, what: str) -> None:
    """Raise when the rows of ``x`` (N, d) are not L2-normalised (a caller's bug)."""
    if x.size == 0:
        return
    n = np.linalg.norm(x.astype(np.float32), axis=1)
    if not np.all(np.abs(n - 1.0) < 1e-2):
        raise SimViewError(
            f"{what} must be L2-normalised rows; norms range {n.min():.4f}..{n.max():.4f}"
        )
