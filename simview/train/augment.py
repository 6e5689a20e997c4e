"""SimSiam augmentations, batched on tensors (SimView §III-B; official SimSiam ``main_simsiam.py``).

Each view of a crop is drawn independently with these parameters (``AugmentConfig`` defaults):

- random resized crop to ``size`` × ``size``: area fraction ``scale`` = (0.2, 1.0) of the
  source, aspect ratio ``ratio`` = (3/4, 4/3) (log-uniform), bilinear (torchvision's
  ``RandomResizedCrop`` with 10 tries and a full-image fall-back);
- colour jitter with probability ``jitter_p`` = 0.8: brightness 0.4, contrast 0.4, saturation
  0.4, hue 0.1 (factors uniform in [1-x, 1+x], hue shift uniform in [-0.1, 0.1] turns), applied
  in a random order (one order per batch; torchvision draws one per image);
- random grayscale with probability ``gray_p`` = 0.2 (ITU-R 601 luma);
- horizontal flip with probability ``flip_p`` = 0.5;
- then normalisation with the encoder's mean / std.

SimSiam's Gaussian blur is left out, as in the SimView paper's list. Everything runs as a handful
of tensor ops on the whole batch (one ``grid_sample`` for all crops), so two CPU cores spend
milliseconds per batch rather than a PIL call per image. All randomness comes from the
``torch.Generator`` passed in, so a seed fixes every view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

_LUMA = (0.2989, 0.587, 0.114)  # torchvision rgb_to_grayscale


@dataclass(frozen=True)
class AugmentConfig:
    """Augmentation parameters (defaults: SimSiam / SimView).

    Attributes:
        size: output side in pixels (the encoder's input crop, 224).
        scale: random-resized-crop area fraction range.
        ratio: random-resized-crop aspect-ratio range (w / h).
        brightness, contrast, saturation, hue: colour-jitter strengths.
        jitter_p: probability of colour jitter.
        gray_p: probability of grayscale.
        flip_p: probability of a horizontal flip.
    """

    size: int = 224
    scale: tuple[float, float] = (0.2, 1.0)
    ratio: tuple[float, float] = (3 / 4, 4 / 3)
    brightness: float = 0.4
    contrast: float = 0.4
    saturation: float = 0.4
    hue: float = 0.1
    jitter_p: float = 0.8
    gray_p: float = 0.2
    flip_p: float = 0.5


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return torch.rand(n, generator=g) * (hi - lo) + lo


def resized_crop_boxes(
    n: int, scale: tuple[float, float], ratio: tuple[float, float], g: torch.Generator
) -> torch.Tensor:
    """Random-resized-crop boxes in normalised units (torchvision's sampling, vectorised).

    Args:
        n: number of boxes.
        scale: area fraction range.
        ratio: aspect-ratio range (w / h), sampled log-uniformly.
        g: random generator.

    Returns:
        (n, 4) float32 ``cx, cy, w, h`` in [0, 1] image units (square source assumed).
    """
    tries = 10
    area = _uniform(n * tries, scale[0], scale[1], g).view(n, tries)
    logr = _uniform(n * tries, math.log(ratio[0]), math.log(ratio[1]), g).view(n, tries)
    r = torch.exp(logr)
    w = torch.sqrt(area * r)
    h = torch.sqrt(area / r)
    ok = (w <= 1.0) & (h <= 1.0)
    first = torch.where(ok.any(1), ok.float().argmax(1), torch.full((n,), -1))
    idx = first.clamp(min=0)
    w = torch.where(first >= 0, w.gather(1, idx[:, None])[:, 0], torch.ones(n))
    h = torch.where(first >= 0, h.gather(1, idx[:, None])[:, 0], torch.ones(n))
    cx = w / 2 + torch.rand(n, generator=g) * (1 - w)
    cy = h / 2 + torch.rand(n, generator=g) * (1 - h)
    return torch.stack([cx, cy, w, h], 1)


def _gray(x: torch.Tensor) -> torch.Tensor:
    return (x[:, 0:1] * _LUMA[0] + x[:, 1:2] * _LUMA[1] + x[:, 2:3] * _LUMA[2]).clamp(0, 1)


def _rgb_to_hsv(x: torch.Tensor) -> torch.Tensor:
    r, g, b = x[:, 0], x[:, 1], x[:, 2]
    maxc = torch.maximum(torch.maximum(r, g), b)
    delta = maxc - torch.minimum(torch.minimum(r, g), b)
    s = delta / maxc.clamp_min(1e-12)
    d = delta.clamp_min(1e-12)
    # torchvision's tie order: red, then green, then blue when channels share the maximum.
    h = torch.where(
        r == maxc, (g - b) / d, torch.where(g == maxc, 2.0 + (b - r) / d, 4.0 + (r - g) / d)
    )
    h = torch.remainder(h / 6.0, 1.0)
    return torch.stack([h, s, maxc], 1)


def _hsv_to_rgb(x: torch.Tensor) -> torch.Tensor:
    # c_n = v - v s clamp(min(k, 4 - k), 0, 1), k = (n + 6 h) mod 6, n = 5, 3, 1 for r, g, b.
    h, s, v = x[:, 0:1], x[:, 1:2], x[:, 2:3]
    n = torch.tensor([5.0, 3.0, 1.0], device=x.device, dtype=x.dtype).view(1, 3, 1, 1)
    k = torch.remainder(n + h * 6.0, 6.0)
    w = torch.minimum(k, 4.0 - k).clamp_(0.0, 1.0)
    return v - v * s * w


def adjust_hue(x: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Rotate the hue of (B, 3, H, W) images in [0, 1] by ``shift`` (B,) turns."""
    hsv = _rgb_to_hsv(x)
    h = torch.remainder(hsv[:, 0] + shift.view(-1, 1, 1), 1.0)
    return _hsv_to_rgb(torch.stack([h, hsv[:, 1], hsv[:, 2]], 1))


def color_jitter(
    x: torch.Tensor, cfg: AugmentConfig, g: torch.Generator, apply: torch.Tensor
) -> torch.Tensor:
    """torchvision-style ColorJitter with per-image factors, on the images where ``apply``.

    Args:
        x: (B, 3, H, W) float in [0, 1].
        cfg: strengths.
        g: random generator.
        apply: (B,) bool, which images to jitter.

    Returns:
        (B, 3, H, W) float in [0, 1].
    """
    b = x.shape[0]
    one = torch.ones(b)
    fb = torch.where(apply, _uniform(b, 1 - cfg.brightness, 1 + cfg.brightness, g), one)
    fc = torch.where(apply, _uniform(b, 1 - cfg.contrast, 1 + cfg.contrast, g), one)
    fs = torch.where(apply, _uniform(b, 1 - cfg.saturation, 1 + cfg.saturation, g), one)
    fh = torch.where(apply, _uniform(b, -cfg.hue, cfg.hue, g), torch.zeros(b))
    dev = x.device
    fb, fc, fs, fh = fb.to(dev), fc.to(dev), fs.to(dev), fh.to(dev)
    for op in torch.randperm(4, generator=g).tolist():
        if op == 0:
            x = (x * fb.view(-1, 1, 1, 1)).clamp(0, 1)
        elif op == 1:
            m = _gray(x).mean(dim=(1, 2, 3), keepdim=True)
            x = (m + (x - m) * fc.view(-1, 1, 1, 1)).clamp(0, 1)
        elif op == 2:
            gr = _gray(x)
            x = (gr + (x - gr) * fs.view(-1, 1, 1, 1)).clamp(0, 1)
        elif cfg.hue > 0 and bool(apply.any()):
            sel = apply.to(dev)
            x = x.clone()
            x[sel] = adjust_hue(x[sel], fh[sel])
    return x


class BatchAugment:
    """Draws SimSiam views for a batch of uint8 crops.

    Args:
        cfg: augmentation parameters.
        mean: (3,) per-channel mean of the encoder's normalisation (0–1 scale).
        std: (3,) per-channel standard deviation.
    """

    def __init__(self, cfg: AugmentConfig, mean: tuple[float, ...], std: tuple[float, ...]) -> None:
        self.cfg = cfg
        self.mean = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)

    def __call__(self, crops: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        """One augmented, normalised view of each crop.

        Args:
            crops: (B, 3, S, S) uint8 square crops.
            g: random generator (CPU); all random draws come from it.

        Returns:
            (B, 3, size, size) float32 normalised images on ``crops.device``.
        """
        c = self.cfg
        b = crops.shape[0]
        dev = crops.device
        x = crops.float().div_(255.0)
        box = resized_crop_boxes(b, c.scale, c.ratio, g)
        flip = torch.rand(b, generator=g) < c.flip_p
        sx = box[:, 2] * torch.where(flip, -1.0, 1.0)
        theta = torch.zeros(b, 2, 3)
        theta[:, 0, 0] = sx
        theta[:, 0, 2] = 2 * box[:, 0] - 1
        theta[:, 1, 1] = box[:, 3]
        theta[:, 1, 2] = 2 * box[:, 1] - 1
        grid = F.affine_grid(theta.to(dev), [b, 3, c.size, c.size], align_corners=False)
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
        jit = torch.rand(b, generator=g) < c.jitter_p
        x = color_jitter(x, c, g, jit)
        gray = (torch.rand(b, generator=g) < c.gray_p).to(dev)
        x = torch.where(gray.view(-1, 1, 1, 1), _gray(x).expand(-1, 3, -1, -1), x)
        return (x - self.mean.to(dev)) / self.std.to(dev)

    def plain(self, crops: torch.Tensor) -> torch.Tensor:
        """Un-augmented view: resize to ``size`` and normalise. (B,3,S,S) uint8 -> float32."""
        x = crops.float().div_(255.0)
        if x.shape[-1] != self.cfg.size or x.shape[-2] != self.cfg.size:
            x = F.interpolate(
                x,
                size=(self.cfg.size, self.cfg.size),
                mode="bilinear",
                antialias=True,
                align_corners=False,
            )
        return (x - self.mean.to(x.device)) / self.std.to(x.device)
