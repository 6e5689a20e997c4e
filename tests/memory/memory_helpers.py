"""Helpers for the memory tests: a fake encoder, hand-made memories, a tiny explored scene.

The fake encoder implements the ``Encoder`` contract of docs/contracts.md (name, dim,
preprocess, weights_sha256) with NumPy features: the image is resized (shorter side) and
centre-cropped as its ``preprocess`` says, normalised, average-pooled to 8 × 8 and flattened
(192-d), then L2-normalised. Deterministic, so a crop's own vector has cosine 1 with it.
"""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from simview.memory import encoding
from simview.memory.encoding import EncoderSignature
from simview.memory.store import FORMAT_VERSION, InstanceRecord, Memory, MemoryHeader, Source


@dataclass(frozen=True)
class FakePreprocess:
    resize: int = 32
    crop: int = 32
    mean: tuple[float, float, float] = (0.485, 0.456, 0.406)
    std: tuple[float, float, float] = (0.229, 0.224, 0.225)


class FakeEncoder:
    """Pooled-pixel features; ``seed`` changes the weights (a fixed random projection)."""

    def __init__(self, name: str = "fake-pool8", seed: int = 0, preprocess=None) -> None:
        self.name = name
        self.dim = 192
        self.preprocess = preprocess or FakePreprocess()
        self.weights_sha256 = hashlib.sha256(f"{name}/{seed}".encode()).hexdigest()
        rng = np.random.default_rng(seed)
        self._proj = np.eye(192) + 0.1 * rng.standard_normal((192, 192))

    def features(self, images) -> np.ndarray:
        out = []
        p = self.preprocess
        for im in images:
            img = (
                Image.open(im).convert("RGB")
                if not isinstance(im, np.ndarray)
                else Image.fromarray(im)
            )
            w, h = img.size
            s = p.resize / min(w, h)
            img = img.resize((max(p.crop, round(w * s)), max(p.crop, round(h * s))), Image.BILINEAR)
            w, h = img.size
            x0, y0 = (w - p.crop) // 2, (h - p.crop) // 2
            a = np.asarray(img.crop((x0, y0, x0 + p.crop, y0 + p.crop)), np.float64) / 255.0
            a = (a - np.asarray(p.mean)) / np.asarray(p.std)
            k = p.crop // 8
            pooled = a.reshape(8, k, 8, k, 3).mean(axis=(1, 3)).reshape(-1)
            out.append(pooled @ self._proj)
        v = np.asarray(out, np.float64).reshape(-1, self.dim)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        return v.astype(np.float32)


@pytest.fixture
def fake_models(monkeypatch):
    """Route the memory's encoder hooks to :class:`FakeEncoder`; returns the build log."""
    built: list[tuple[str, Path | None]] = []

    def build(spec, *, weights=None):
        built.append((spec, weights))
        if weights is not None and not Path(weights).is_file():
            from simview.errors import SimViewError

            raise SimViewError(f"weights file {weights} does not exist")
        seed = 0 if weights is None else int(Path(weights).read_text().strip() or 0)
        return FakeEncoder(spec, seed=seed)

    def embed(encoder, images, *, batch_size=64, precision="auto", progress=False):
        return encoder.features(list(images))

    monkeypatch.setattr(encoding, "build_encoder", build)
    monkeypatch.setattr(encoding, "embed", embed)
    return built


def unit_rows(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    v = rng.standard_normal((n, d)).astype(np.float32)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v


def make_memory(
    vectors: np.ndarray,
    instance_id: np.ndarray,
    *,
    signature: EncoderSignature | None = None,
    dtype: str = "float32",
    centroids: dict[int, tuple[float, float, float]] | None = None,
) -> Memory:
    """A memory straight from arrays (rows sorted by instance id, obs_id = original row)."""
    vectors = np.asarray(vectors, np.float32)
    instance_id = np.asarray(instance_id, np.int32)
    n, d = vectors.shape
    sig = signature or EncoderSignature("fake", "0" * 64, {"resize": 32}, d)
    order = np.lexsort((np.arange(n), instance_id))
    ids = np.unique(instance_id)
    cents = centroids or {}
    instances = {
        int(i): InstanceRecord(
            int(i),
            f"cat{int(i) % 3}",
            0,
            cents.get(int(i), (float(i), 0.0, -float(i))),
            None,
            None,
            int((instance_id == i).sum()),
        )
        for i in ids
    }
    header = MemoryHeader(
        encoder=sig.name,
        encoder_spec=sig.name,
        weights=None,
        weights_sha256=sig.weights_sha256,
        preprocess=sig.preprocess,
        dim=d,
        dtype=dtype,
        count=n,
        n_instances=len(ids),
        sources=(Source("/nowhere", "s", None, None, n, 0),),
        format_version=FORMAT_VERSION,
    )
    return Memory(
        header,
        vectors[order].astype(dtype),
        np.arange(n, dtype=np.int64)[order],
        instance_id[order],
        np.asarray([f"/crops/{k}.png" for k in range(n)], object)[order],
        np.zeros(n, np.int32),
        np.arange(n, dtype=np.int64)[order],
        instances,
    )


# --------------------------------------------------------------------------- tiny scene
def tiny_scene():
    """Floor, a tall wall and three coloured objects (chair, bed, plant); ids 1..5."""
    from simview.scene.builder import MeshBuilder
    from simview.scene.types import Material

    b = MeshBuilder("tiny-home")
    grey = b.add_material(Material(np.array([128, 128, 128], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([40, 60, 210], np.uint8)))
    green = b.add_material(Material(np.array([40, 180, 60], np.uint8)))
    floor = b.add_instance("floor", region=0)
    b.add_box((0, -0.05, 0), (8, 0.1, 8), floor, grey)
    chair = b.add_instance("chair", region=0)
    b.add_box((-1.0, 0.45, -2.0), (0.5, 0.9, 0.5), chair, red)
    bed = b.add_instance("bed", region=0)
    b.add_box((0.6, 0.3, -2.2), (1.0, 0.6, 0.8), bed, blue)
    plant = b.add_instance("plant", region=1)
    b.add_cylinder((1.8, 0.5, -1.5), 0.2, 1.0, plant, green)
    wall = b.add_instance("wall", region=0)
    b.add_box((0, 1.5, -3.5), (8, 3.0, 0.1), wall, grey)
    return b.build()


@pytest.fixture(scope="session")
def tiny_obs(tmp_path_factory):
    """(scene, observation dir) of the tiny scene: written to disk, explored at small size."""
    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig, explore
    from simview.observe.freespace import FreeSpaceConfig
    from simview.scene.hm3d_io import load_scene, write_scene

    root = tmp_path_factory.mktemp("tiny")
    scene_dir = write_scene(tiny_scene(), root / "scene")
    scene = load_scene(scene_dir)
    cfg = ExploreConfig(
        spacing=1.0,
        headings=4,
        width=96,
        height=72,
        workers=1,
        max_points=8,
        free_space=FreeSpaceConfig(cell=0.1),
        crops=CropConfig(min_area=40, min_side=6),
    )
    res = explore(scene, root / "obs", cfg, scene_dir=scene_dir)
    return scene, res.out_dir


def distinct_copy(src: Path, dst: Path) -> Path:
    """A copy of an observation directory with the same rows whose table bytes differ.

    A byte-identical copy is refused by ``append`` (its fingerprint is already registered); this
    one stands for a second recording of the same scene with the same obs_ids.
    """
    shutil.copytree(src, dst)
    table = pq.read_table(dst / "observations.parquet")
    pq.write_table(table, dst / "observations.parquet", compression="none")
    return dst
