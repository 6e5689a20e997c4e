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

SimSiam's Gaussian blur is left out, as in the SimView paper's list. All randomness comes from
the ``torch.Generator`` passed in, so a seed fixes every view.

Two implementations of the same views: the reference, a handful of tensor ops on the whole batch
(one ``grid_sample`` for all crops; also the path for GPU tensors), and, for CPU tensors, one
compiled pass per image (:func:`_apply_views`: sample, jitter, grayscale and normalise with the
image in cache), images split over the torch threads. Both draw the same parameters from the
generator; the pixels agree to float rounding (``tests/train/test_train_augment.py``), and the
compiled pass takes a fraction of the time (``bench/augment.py``, docs/benchmarks.md).
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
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
    x: torch.Tensor,
    cfg: AugmentConfig,
    factors: torch.Tensor,
    order: list[int],
    apply: torch.Tensor,
) -> torch.Tensor:
    """torchvision-style ColorJitter with per-image factors, on the images where ``apply``.

    Args:
        x: (B, 3, H, W) float in [0, 1].
        cfg: strengths (a hue strength of 0 skips the hue step).
        factors: (B, 4) brightness, contrast, saturation factors and hue shift (turns).
        order: the order of the four steps (0 brightness, 1 contrast, 2 saturation, 3 hue).
        apply: (B,) bool, which images to jitter (the others' factors are neutral).

    Returns:
        (B, 3, H, W) float in [0, 1].
    """
    dev = x.device
    f = factors.to(dev)
    fb, fc, fs, fh = f[:, 0], f[:, 1], f[:, 2], f[:, 3]
    for op in order:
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


@numba.njit(cache=True, nogil=True)
def _gray_px(r, g, b):  # noqa: ANN001, ANN202
    v = r * np.float32(_LUMA[0]) + g * np.float32(_LUMA[1]) + b * np.float32(_LUMA[2])
    return min(max(v, np.float32(0.0)), np.float32(1.0))


@numba.njit(cache=True, nogil=True)
def _clamp01(v):  # noqa: ANN001, ANN202
    return min(max(v, np.float32(0.0)), np.float32(1.0))


@numba.njit(cache=True, nogil=True)
def _hue_px(r, g, b, shift):  # noqa: ANN001, ANN202
    """One pixel's hue rotated by ``shift`` turns (the reference's HSV round trip)."""
    maxc = max(max(r, g), b)
    delta = maxc - min(min(r, g), b)
    s = delta / max(maxc, np.float32(1e-12))
    d = max(delta, np.float32(1e-12))
    if r == maxc:
        h = (g - b) / d
    elif g == maxc:
        h = np.float32(2.0) + (b - r) / d
    else:
        h = np.float32(4.0) + (r - g) / d
    h = h / np.float32(6.0)
    h = h - np.floor(h)
    h = h + shift
    h = h - np.floor(h)
    out = np.empty(3, np.float32)
    for c, n in enumerate((np.float32(5.0), np.float32(3.0), np.float32(1.0))):
        k = n + h * np.float32(6.0)
        k = k - np.float32(6.0) * np.floor(k / np.float32(6.0))
        w = _clamp01(min(k, np.float32(4.0) - k))
        out[c] = maxc - maxc * s * w
    return out[0], out[1], out[2]


@numba.njit(cache=True, nogil=True)
def _apply_views(src, grid, fac, order, flags, hue, mean, std, out, lo, hi):  # noqa: ANN001, ANN202, PLR0912, PLR0915
    """Views ``lo .. hi`` of the batch into ``out`` (the reference's steps, per image).

    Bilinear border sampling of ``grid`` (``grid_sample``, align_corners False), the jitter
    steps in ``order``, grayscale, normalisation.
    """
    s_h, s_w = src.shape[2], src.shape[3]
    size_h, size_w = out.shape[2], out.shape[3]
    inv = np.float32(1.0 / 255.0)
    fw, fh = np.float32(s_w), np.float32(s_h)
    for i in range(lo, hi):
        x = out[i]
        for y in range(size_h):
            for xo in range(size_w):
                gx = grid[i, y, xo, 0]
                gy = grid[i, y, xo, 1]
                ix = ((gx + np.float32(1.0)) * fw - np.float32(1.0)) / np.float32(2.0)
                iy = ((gy + np.float32(1.0)) * fh - np.float32(1.0)) / np.float32(2.0)
                ix = min(max(ix, np.float32(0.0)), fw - np.float32(1.0))
                iy = min(max(iy, np.float32(0.0)), fh - np.float32(1.0))
                x0 = int(np.floor(ix))
                y0 = int(np.floor(iy))
                tx = ix - np.float32(x0)
                ty = iy - np.float32(y0)
                x1 = min(x0 + 1, s_w - 1)
                y1 = min(y0 + 1, s_h - 1)
                w00 = (np.float32(1.0) - tx) * (np.float32(1.0) - ty)
                w01 = tx * (np.float32(1.0) - ty)
                w10 = (np.float32(1.0) - tx) * ty
                w11 = tx * ty
                for c in range(3):
                    v = (
                        w00 * (np.float32(src[i, c, y0, x0]) * inv)
                        + w01 * (np.float32(src[i, c, y0, x1]) * inv)
                        + w10 * (np.float32(src[i, c, y1, x0]) * inv)
                        + w11 * (np.float32(src[i, c, y1, x1]) * inv)
                    )
                    x[c, y, xo] = v
        for op in order:
            if op == 0:
                f = fac[i, 0]
                for c in range(3):
                    for y in range(size_h):
                        for xo in range(size_w):
                            x[c, y, xo] = _clamp01(x[c, y, xo] * f)
            elif op == 1:
                acc = 0.0
                for y in range(size_h):
                    for xo in range(size_w):
                        acc += _gray_px(x[0, y, xo], x[1, y, xo], x[2, y, xo])
                m = np.float32(acc / (size_h * size_w))
                f = fac[i, 1]
                for c in range(3):
                    for y in range(size_h):
                        for xo in range(size_w):
                            x[c, y, xo] = _clamp01(m + (x[c, y, xo] - m) * f)
            elif op == 2:
                f = fac[i, 2]
                for y in range(size_h):
                    for xo in range(size_w):
                        gr = _gray_px(x[0, y, xo], x[1, y, xo], x[2, y, xo])
                        for c in range(3):
                            x[c, y, xo] = _clamp01(gr + (x[c, y, xo] - gr) * f)
            elif hue and flags[i, 0]:
                sh = fac[i, 3]
                for y in range(size_h):
                    for xo in range(size_w):
                        r, g, b = _hue_px(x[0, y, xo], x[1, y, xo], x[2, y, xo], sh)
                        x[0, y, xo] = r
                        x[1, y, xo] = g
                        x[2, y, xo] = b
        gray = flags[i, 1]
        for y in range(size_h):
            for xo in range(size_w):
                if gray:
                    gr = _gray_px(x[0, y, xo], x[1, y, xo], x[2, y, xo])
                    for c in range(3):
                        x[c, y, xo] = (gr - mean[c]) / std[c]
                else:
                    for c in range(3):
                        x[c, y, xo] = (x[c, y, xo] - mean[c]) / std[c]


@dataclass(frozen=True)
class ViewParams:
    """Everything drawn for one batch of views (in the generator's order).

    Attributes:
        grid: (B, size, size, 2) sampling grid of the resized crop (with the flip).
        jitter: (B,) bool, colour jitter applied.
        factors: (B, 4) float32 brightness, contrast, saturation factors and hue shift (1, 1,
            1, 0 where not jittered).
        order: the four jitter operations' order (0 brightness, 1 contrast, 2 saturation,
            3 hue), one for the batch.
        gray: (B,) bool, converted to grayscale.
    """

    grid: torch.Tensor
    jitter: torch.Tensor
    factors: torch.Tensor
    order: list[int]
    gray: torch.Tensor


class BatchAugment:
    """Draws SimSiam views for a batch of uint8 crops.

    Args:
        cfg: augmentation parameters.
        mean: (3,) per-channel mean of the encoder's normalisation (0–1 scale).
        std: (3,) per-channel standard deviation.
        compiled: CPU batches go through the compiled pass (False: the tensor-op reference).
    """

    def __init__(
        self,
        cfg: AugmentConfig,
        mean: tuple[float, ...],
        std: tuple[float, ...],
        *,
        compiled: bool = True,
    ) -> None:
        self.cfg = cfg
        self.mean = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)
        self.compiled = compiled

    def draw(self, b: int, g: torch.Generator, device: torch.device | None = None) -> ViewParams:
        """The random parameters of ``b`` views (the same draws for both implementations)."""
        c = self.cfg
        box = resized_crop_boxes(b, c.scale, c.ratio, g)
        flip = torch.rand(b, generator=g) < c.flip_p
        sx = box[:, 2] * torch.where(flip, -1.0, 1.0)
        theta = torch.zeros(b, 2, 3)
        theta[:, 0, 0] = sx
        theta[:, 0, 2] = 2 * box[:, 0] - 1
        theta[:, 1, 1] = box[:, 3]
        theta[:, 1, 2] = 2 * box[:, 1] - 1
        grid = F.affine_grid(theta.to(device), [b, 3, c.size, c.size], align_corners=False)
        jit = torch.rand(b, generator=g) < c.jitter_p
        one = torch.ones(b)
        fb = torch.where(jit, _uniform(b, 1 - c.brightness, 1 + c.brightness, g), one)
        fc = torch.where(jit, _uniform(b, 1 - c.contrast, 1 + c.contrast, g), one)
        fs = torch.where(jit, _uniform(b, 1 - c.saturation, 1 + c.saturation, g), one)
        fh = torch.where(jit, _uniform(b, -c.hue, c.hue, g), torch.zeros(b))
        order = torch.randperm(4, generator=g).tolist()
        gray = torch.rand(b, generator=g) < c.gray_p
        return ViewParams(grid, jit, torch.stack([fb, fc, fs, fh], 1), order, gray)

    def __call__(self, crops: torch.Tensor, g: torch.Generator) -> torch.Tensor:
        """One augmented, normalised view of each crop.

        Args:
            crops: (B, 3, S, S) uint8 square crops.
            g: random generator (CPU); all random draws come from it.

        Returns:
            (B, 3, size, size) float32 normalised images on ``crops.device``.
        """
        prm = self.draw(crops.shape[0], g, crops.device)
        if self.compiled and crops.device.type == "cpu" and crops.dtype == torch.uint8:
            return self._compiled(crops, prm)
        return self.reference(crops, prm)

    def reference(self, crops: torch.Tensor, prm: ViewParams) -> torch.Tensor:
        """The views of ``prm`` by tensor ops on the whole batch."""
        c = self.cfg
        dev = crops.device
        x = crops.float().div_(255.0)
        x = F.grid_sample(x, prm.grid, mode="bilinear", padding_mode="border", align_corners=False)
        x = color_jitter(x, c, prm.factors, prm.order, prm.jitter)
        gray = prm.gray.to(dev)
        x = torch.where(gray.view(-1, 1, 1, 1), _gray(x).expand(-1, 3, -1, -1), x)
        return (x - self.mean.to(dev)) / self.std.to(dev)

    def _compiled(self, crops: torch.Tensor, prm: ViewParams) -> torch.Tensor:
        b, size = crops.shape[0], self.cfg.size
        src = np.ascontiguousarray(crops.numpy())
        grid = np.ascontiguousarray(prm.grid.numpy(), dtype=np.float32)
        fac = np.ascontiguousarray(prm.factors.numpy(), dtype=np.float32)
        order = np.asarray(prm.order, np.int64)
        flags = np.stack([prm.jitter.numpy(), prm.gray.numpy()], 1).astype(np.bool_)
        mean = self.mean.view(3).numpy().astype(np.float32)
        std = self.std.view(3).numpy().astype(np.float32)
        out = np.empty((b, 3, size, size), np.float32)
        hue = self.cfg.hue > 0 and bool(prm.jitter.any())
        parts = max(1, min(torch.get_num_threads(), b))
        cuts = np.linspace(0, b, parts + 1).round().astype(int)

        def run(k: int) -> None:
            lo, hi = int(cuts[k]), int(cuts[k + 1])
            _apply_views(src, grid, fac, order, flags, hue, mean, std, out, lo, hi)

        if parts == 1:
            run(0)
        else:
            with ThreadPoolExecutor(parts) as ex:
                list(ex.map(run, range(parts)))
        return torch.from_numpy(out)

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
