"""Fixtures for the train tests: a tiny Encoder that follows docs/contracts.md, tiny obs dirs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from PIL import Image
from torch import nn


@dataclass(frozen=True)
class FakePreprocess:
    resize: int = 32
    crop: int = 32
    mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    std: tuple[float, float, float] = (0.25, 0.25, 0.25)


class TinyEncoder(nn.Module):
    """Contract-shaped encoder: stem → stage1 → stage2 → pooled 16-d feature."""

    name = "tiny"
    arch = "TinyNet"
    dim = 16
    freeze_points = ("stem", "stage1", "stage2")
    default_freeze = "stage1"
    weights_sha256 = "0" * 64

    def __init__(self, seed: int = 0, nan: bool = False) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.preprocess = FakePreprocess()
        self.extras: dict = {}
        self.nan = nan
        self.stem = nn.Sequential(
            nn.Conv2d(3, 8, 3, 2, 1, bias=False), nn.BatchNorm2d(8), nn.ReLU()
        )
        self.stage1 = nn.Sequential(
            nn.Conv2d(8, 16, 3, 2, 1, bias=False), nn.BatchNorm2d(16), nn.ReLU()
        )
        self.stage2 = nn.Sequential(
            nn.Conv2d(16, 16, 3, 1, 1, bias=False), nn.BatchNorm2d(16), nn.ReLU()
        )
        self.head = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten())
        if nan:
            self.head.append(_Nan())

    def _mods(self) -> list[nn.Module]:
        return [self.stem, self.stage1, self.stage2, self.head]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for m in self._mods():
            x = m(x)
        return x

    def split(self, freeze_until: str) -> tuple[nn.Module, nn.Module]:
        mods = self._mods()
        k = 0 if freeze_until == "none" else self.freeze_points.index(freeze_until) + 1
        return nn.Sequential(*mods[:k]), nn.Sequential(*mods[k:])


class _Nan(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * float("nan")


def _pattern(inst: int, k: int, rng: np.random.Generator, size: int = 40) -> np.ndarray:
    """A crop of instance ``inst``: its own colour pair and stripe direction, jittered."""
    base = np.array([[220, 40, 40], [40, 200, 60], [50, 60, 220], [200, 200, 40]][inst % 4])
    other = 255 - base
    yy, xx = np.mgrid[0:size, 0:size]
    period = 6 + inst * 2
    phase = rng.integers(0, period)
    stripes = ((xx if inst % 2 == 0 else yy) + phase) // (period // 2) % 2
    img = np.where(stripes[..., None] == 1, base, other).astype(np.float64)
    img *= rng.uniform(0.7, 1.2)
    img += rng.normal(0, 12, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def write_obs_dir(root: Path, counts: dict[int, int], seed: int = 0) -> Path:
    """An observation directory in the contract layout with ``counts[instance_id]`` crops each."""
    rng = np.random.default_rng(seed)
    (root / "crops").mkdir(parents=True, exist_ok=True)
    cols: dict[str, list] = {
        c: []
        for c in (
            "obs_id",
            "instance_id",
            "category",
            "frame_id",
            "point_id",
            "pos_x",
            "pos_y",
            "pos_z",
            "qx",
            "qy",
            "qz",
            "qw",
            "hfov",
            "width",
            "height",
            "x0",
            "y0",
            "x1",
            "y1",
            "mask_area",
            "truncated",
            "crop",
        )
    }
    oid = 0
    for j, (iid, n) in enumerate(sorted(counts.items())):
        for k in range(n):
            rel = f"crops/{oid:06d}.png"
            Image.fromarray(_pattern(j, k, rng)).save(root / rel)
            vals = dict(
                obs_id=oid,
                instance_id=iid,
                category="chair",
                frame_id=oid,
                point_id=-1,
                pos_x=0.0,
                pos_y=1.0,
                pos_z=0.0,
                qx=0.0,
                qy=0.0,
                qz=0.0,
                qw=1.0,
                hfov=90.0,
                width=64,
                height=64,
                x0=0,
                y0=0,
                x1=40,
                y1=40,
                mask_area=900,
                truncated=False,
                crop=rel,
            )
            for c, v in vals.items():
                cols[c].append(v)
            oid += 1
    types = {
        "obs_id": pa.int64(),
        "instance_id": pa.int32(),
        "frame_id": pa.int32(),
        "point_id": pa.int32(),
        "width": pa.int32(),
        "height": pa.int32(),
        "x0": pa.int32(),
        "y0": pa.int32(),
        "x1": pa.int32(),
        "y1": pa.int32(),
        "mask_area": pa.int32(),
    }
    arrays = {
        c: pa.array(v, type=types.get(c, pa.float32() if isinstance(v[0], float) else None))
        for c, v in cols.items()
    }
    pq.write_table(pa.table(arrays), root / "observations.parquet")
    return root


@pytest.fixture
def obs_dir(tmp_path: Path) -> Path:
    return write_obs_dir(tmp_path / "obs", {3: 8, 7: 8, 11: 8})


@pytest.fixture
def tiny_encoder() -> TinyEncoder:
    return TinyEncoder()


@pytest.fixture
def encoder_cls() -> type[TinyEncoder]:
    return TinyEncoder


@pytest.fixture
def make_obs():
    return write_obs_dir
