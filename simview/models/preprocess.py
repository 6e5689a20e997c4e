"""Image preprocessing that travels with every encoder (SimView §III-A-3).

The paper's pipeline: resize the shorter side to ``resize`` pixels (bilinear, antialiased),
centre-crop ``crop`` x ``crop``, scale to [0, 1] and normalise with the model's mean/std.
The geometric part runs on uint8 images with PIL (thread-safe, releases the GIL), the
normalisation runs batched in torch. The result is identical to torchvision's
``Compose([Resize(resize), CenterCrop(crop), ToTensor(), Normalize(mean, std)])``
on a PIL image (same output-size rounding, same crop offsets, same PIL filter).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image

from simview.errors import SimViewError
from simview.images import open_rgb

#: ImageNet statistics (torchvision, timm).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: OpenAI CLIP statistics.
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
#: TF EfficientNet-Lite statistics ((x - 127) / 128 in the TF release, i.e. mean = std = 0.5).
HALF_MEAN = (0.5, 0.5, 0.5)
HALF_STD = (0.5, 0.5, 0.5)
#: No normalisation (SimCLR v1 TF checkpoints take [0, 1] input).
ZERO_MEAN = (0.0, 0.0, 0.0)
UNIT_STD = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Preprocess:
    """Resize → centre crop → normalise, as stored in a memory header.

    Attributes:
        resize: target length in pixels of the image's shorter side (bilinear, antialiased).
        crop: side in pixels of the square centre crop fed to the network.
        mean: per-channel RGB mean subtracted after scaling to [0, 1].
        std: per-channel RGB standard deviation divided by after subtracting the mean.
    """

    resize: int = 256
    crop: int = 224
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD

    def __post_init__(self) -> None:
        if self.resize <= 0 or self.crop <= 0 or self.crop > self.resize:
            raise SimViewError(
                f"preprocess needs 0 < crop <= resize, got resize={self.resize} crop={self.crop}"
            )
        if len(self.mean) != 3 or len(self.std) != 3 or min(self.std) <= 0:
            raise SimViewError(f"preprocess mean/std must be 3 values, std > 0: {self}")
        object.__setattr__(self, "mean", tuple(float(v) for v in self.mean))
        object.__setattr__(self, "std", tuple(float(v) for v in self.std))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (lists for mean/std)."""
        d = asdict(self)
        d["mean"] = list(self.mean)
        d["std"] = list(self.std)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Preprocess:
        """Inverse of :meth:`to_dict` (``__post_init__`` checks mean/std and makes float tuples)."""
        return cls(resize=int(d["resize"]), crop=int(d["crop"]), mean=d["mean"], std=d["std"])


ImageLike = str | Path | np.ndarray | Image.Image


def load_image(image: ImageLike) -> Image.Image:
    """Open an image as RGB.

    Args:
        image: a file path, an (H, W, 3) / (H, W) uint8 array, or a PIL image.

    Returns:
        A decoded RGB PIL image.

    Raises:
        SimViewError: the file is missing, unreadable or not an image; the array has a bad shape.
    """
    if isinstance(image, Image.Image):
        return image.convert("RGB") if image.mode != "RGB" else image
    if isinstance(image, np.ndarray):
        arr = image
        if arr.dtype != np.uint8:
            raise SimViewError(f"image arrays must be uint8, got {arr.dtype}")
        if arr.ndim == 3 and arr.shape[2] == 4:
            arr = arr[..., :3]
        if not (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] == 3)):
            raise SimViewError(f"image arrays must be (H, W, 3) uint8, got shape {arr.shape}")
        if arr.shape[0] == 0 or arr.shape[1] == 0:
            raise SimViewError(f"empty image array of shape {arr.shape}")
        return Image.fromarray(np.ascontiguousarray(arr)).convert("RGB")
    # the one image opener: size limits before decoding, 16-bit scaled, EXIF orientation
    return Image.fromarray(open_rgb(Path(image)))


def resize_crop(img: Image.Image, pp: Preprocess) -> np.ndarray:
    """Resize the shorter side to ``pp.resize`` (bilinear, antialiased), centre-crop ``pp.crop``.

    Matches ``torchvision.transforms.Resize(pp.resize)`` + ``CenterCrop(pp.crop)`` on PIL images.

    Args:
        img: RGB PIL image of any size.
        pp: the preprocessing parameters.

    Returns:
        (crop, crop, 3) uint8 array.
    """
    w, h = img.size
    short, long = (w, h) if w <= h else (h, w)
    new_short, new_long = pp.resize, int(pp.resize * long / short)
    new_w, new_h = (new_short, new_long) if w <= h else (new_long, new_short)
    if (new_w, new_h) != (w, h):
        img = img.resize((new_w, new_h), Image.Resampling.BILINEAR)
    top = int(round((new_h - pp.crop) / 2.0))
    left = int(round((new_w - pp.crop) / 2.0))
    img = img.crop((left, top, left + pp.crop, top + pp.crop))
    return np.array(img, dtype=np.uint8)  # owned, writable


def prepare(image: ImageLike, pp: Preprocess) -> np.ndarray:
    """Decode one image and apply the geometric part of ``pp``.

    Args:
        image: a path, an (H, W, 3) uint8 array or a PIL image.
        pp: the preprocessing parameters.

    Returns:
        (pp.crop, pp.crop, 3) uint8 array.
    """
    return resize_crop(load_image(image), pp)


def normalize(
    batch: torch.Tensor,
    pp: Preprocess,
    dtype: torch.dtype = torch.float32,
    out: torch.Tensor | None = None,
) -> torch.Tensor:
    """Scale a uint8 batch to [0, 1] and normalise: ``(x / 255 - mean) / std``.

    One fused pass (``x * 1/(255 std) - mean/std``); equal to torchvision's
    ``ToTensor`` + ``Normalize`` up to float rounding (< 1e-6).

    Args:
        batch: (B, H, W, 3) uint8 tensor (as stacked from :func:`prepare`).
        pp: the preprocessing parameters (mean/std).
        dtype: output dtype.
        out: optional (B, 3, H, W) channels_last buffer of ``dtype`` to write into (reusing one
            buffer across batches avoids page-faulting a fresh one each time).

    Returns:
        (B, 3, H, W) tensor in channels_last memory layout.
    """
    if batch.dtype != torch.uint8 or batch.ndim != 4 or batch.shape[-1] != 3:
        raise ValueError(f"expected (B, H, W, 3) uint8, got {tuple(batch.shape)} {batch.dtype}")
    mean = torch.tensor(pp.mean, dtype=torch.float64).view(1, 3, 1, 1)
    std = torch.tensor(pp.std, dtype=torch.float64).view(1, 3, 1, 1)
    scale = (1.0 / (255.0 * std)).to(dtype)
    shift = (-mean / std).to(dtype)
    x = batch.permute(0, 3, 1, 2)  # a (B, H, W, C) buffer is channels_last already
    if out is None:
        out = torch.empty(batch.shape, dtype=dtype, device=batch.device).permute(0, 3, 1, 2)
    return torch.addcmul(shift.to(out.device), x, scale.to(out.device), out=out)


def preprocess_image(image: ImageLike, pp: Preprocess) -> torch.Tensor:
    """Full preprocessing of one image.

    Args:
        image: a path, an (H, W, 3) uint8 array or a PIL image.
        pp: the preprocessing parameters.

    Returns:
        (3, pp.crop, pp.crop) float32 tensor, ready for ``encoder(x[None])``.
    """
    arr = prepare(image, pp)
    return normalize(torch.from_numpy(arr)[None], pp)[0].contiguous()
