"""A phone camera for query photos: what a person's photo adds to a rendered goal image.

:func:`phone_photo` turns a rendered goal image (H, W, 3) uint8 into the photo a phone would have
taken from the same pose, with the InstanceImageNav framing kept (same size, same pixels
framed; no crop or zoom). Every random draw comes from ``numpy.random.default_rng(seed)``;
:func:`phone_seed` gives ``(cfg.seed, instance_id, k)`` for ``images/{id}_{k:03d}``. The steps, in
the order light meets a phone (each switchable by its flag):

1. ``blur``: slight motion blur (hand shake), a line kernel of length uniform in
   ``blur_px`` pixels (scaled by W / 512) at a uniform angle, on linear light;
2. ``vignette``: lens fall-off, × (1 − v · r²), r = distance to the centre over the half
   diagonal, v uniform in ``vignette``;
3. ``exposure``: × e, log e uniform in log ``exposure``;
4. ``noise``: sensor noise on linear light, Gaussian with variance ``shot`` · x + ``read``²;
5. ``white_balance``: the red and blue gains relative to green, each uniform in
   ``white_balance`` (a wrong auto white balance);
6. ``jpeg``: JPEG compression at a quality uniform in ``jpeg_quality`` (4:2:0 chroma, as
   phones save), decoded again: :func:`phone_jpeg` gives the file's bytes.

Linear light is the rendered sRGB image through the sRGB transfer curve (and back after step
5). :func:`derive_phone_queries` makes a phone query directory from a rendered one: each goal
image as ``images/{id}_{k:03d}.jpg`` (the JPEG bytes), each crop cut from the decoded photo with
the rendered query's box (``crops/*.png``), the table through :mod:`simview.observe.table`.
So the pool is not rendered twice. No torch.
"""

from __future__ import annotations

import io
import json
import logging
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from PIL import Image

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.io import atomic_write, prepare_out_dir, write_json, write_png
from simview.observe.crops import crop_square, square_box
from simview.observe.table import QUERY_TABLE, RUN_FILES, read_queries, write_table

log = logging.getLogger(__name__)

#: The camera models of ``simview queries --camera``.
CAMERAS = ("render", "phone")


@dataclass(frozen=True)
class PhoneConfig:
    """The phone camera's parameters (see the module docstring); ranges are (low, high).

    Attributes:
        seed: seed of every draw (with the instance id and the image's number).
        blur: apply motion blur.
        blur_px: blur length in pixels at a width of 512.
        vignette: apply vignetting; ``vignette_strength`` is its range.
        vignette_strength: fall-off at the corners.
        exposure: apply an exposure shift; ``exposure_range`` is its range.
        exposure_range: exposure factor.
        noise: add sensor noise.
        shot: shot-noise variance per unit of linear signal.
        read: read-noise standard deviation (linear units).
        white_balance: apply a white-balance shift; ``wb_range`` is its range.
        wb_range: red and blue gains relative to green.
        jpeg: JPEG-compress.
        jpeg_quality: JPEG quality (integers).
    """

    seed: int = 0
    blur: bool = True
    blur_px: tuple[float, float] = (0.0, 3.0)
    vignette: bool = True
    vignette_strength: tuple[float, float] = (0.1, 0.35)
    exposure: bool = True
    exposure_range: tuple[float, float] = (0.7, 1.4)
    noise: bool = True
    shot: float = 0.0015
    read: float = 0.008
    white_balance: bool = True
    wb_range: tuple[float, float] = (0.88, 1.12)
    jpeg: bool = True
    jpeg_quality: tuple[int, int] = (60, 90)

    def __post_init__(self) -> None:
        """Reject impossible ranges."""
        for name, (lo, hi) in (
            ("blur_px", self.blur_px),
            ("vignette_strength", self.vignette_strength),
            ("exposure_range", self.exposure_range),
            ("wb_range", self.wb_range),
            ("jpeg_quality", self.jpeg_quality),
        ):
            if not (0 <= lo <= hi) or not np.isfinite(hi):
                raise SimViewError(
                    f"phone camera {name} must satisfy 0 <= low <= high, got {(lo, hi)}"
                )
        if self.exposure_range[0] <= 0 or self.wb_range[0] <= 0:
            raise SimViewError("phone camera exposure and white-balance gains must be > 0")
        if self.vignette_strength[1] >= 1:
            raise SimViewError("phone camera vignette strength must stay below 1")
        if not 1 <= self.jpeg_quality[0] <= self.jpeg_quality[1] <= 95:
            raise SimViewError(
                f"phone camera jpeg_quality must be in 1..95, got {self.jpeg_quality}"
            )
        if self.shot < 0 or self.read < 0:
            raise SimViewError("phone camera noise levels must be >= 0")

    def without(self, *effects: str) -> PhoneConfig:
        """The same camera with the named effects switched off (``"blur"``, ``"jpeg"``, …)."""
        from dataclasses import replace

        bad = [e for e in effects if e not in EFFECTS]
        if bad:
            raise SimViewError(f"unknown phone effect {bad[0]!r}; one of {', '.join(EFFECTS)}")
        return replace(self, **dict.fromkeys(effects, False))  # type: ignore[arg-type]


#: The switchable effects, in the order they are applied.
EFFECTS = ("blur", "vignette", "exposure", "noise", "white_balance", "jpeg")


def phone_seed(cfg: PhoneConfig, instance_id: int, k: int) -> tuple[int, int, int]:
    """The seed of query ``images/{instance_id}_{k:03d}``."""
    return (int(cfg.seed), int(instance_id), int(k))


def _to_linear(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def _to_srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def _motion_blur(x: np.ndarray, length: float, angle: float) -> np.ndarray:
    """Average of the image shifted along a line of ``length`` pixels (edges repeated)."""
    if length < 0.5:
        return x
    n = int(np.ceil(length)) + 1
    t = np.linspace(-length / 2, length / 2, n)
    dx = np.rint(t * np.cos(angle)).astype(int)
    dy = np.rint(t * np.sin(angle)).astype(int)
    p = int(max(np.abs(dx).max(), np.abs(dy).max()))
    pad = np.pad(x, ((p, p), (p, p), (0, 0)), mode="edge")
    h, w = x.shape[:2]
    out = np.zeros_like(x)
    for ox, oy in zip(dx.tolist(), dy.tolist(), strict=True):
        out += pad[p + oy : p + oy + h, p + ox : p + ox + w]
    return out / n


def _draws(cfg: PhoneConfig, rng: np.random.Generator) -> dict[str, float]:
    """Every random factor of one photo, drawn in a fixed order whatever is switched off."""
    lo, hi = np.log(cfg.exposure_range[0]), np.log(cfg.exposure_range[1])
    return {
        "blur_len": float(rng.uniform(*cfg.blur_px)),
        "blur_angle": float(rng.uniform(0, np.pi)),
        "vignette": float(rng.uniform(*cfg.vignette_strength)),
        "exposure": float(np.exp(rng.uniform(lo, hi))),
        "wb_r": float(rng.uniform(*cfg.wb_range)),
        "wb_b": float(rng.uniform(*cfg.wb_range)),
        "quality": int(rng.integers(cfg.jpeg_quality[0], cfg.jpeg_quality[1] + 1)),
        "noise_seed": int(rng.integers(2**31)),
    }


def phone_jpeg(
    rgb: np.ndarray, cfg: PhoneConfig, seed: int | tuple[int, ...]
) -> bytes | np.ndarray:
    """The phone's photo of a rendered image: JPEG bytes (``cfg.jpeg``) or (H, W, 3) uint8.

    Args:
        rgb: (H, W, 3) uint8 rendered image.
        cfg: the camera.
        seed: the photo's seed (:func:`phone_seed`).
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise SimViewError(f"a phone photo is made of an (H, W, 3) uint8 image, got {rgb.shape}")
    rng = np.random.default_rng(seed)
    d = _draws(cfg, rng)
    h, w = rgb.shape[:2]
    x = _to_linear(rgb.astype(np.float64) / 255.0)
    if cfg.blur:
        x = _motion_blur(x, d["blur_len"] * w / 512.0, d["blur_angle"])
    if cfg.vignette:
        yy, xx = np.mgrid[0:h, 0:w]
        r2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (
            ((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2 + 1e-9
        )
        x = x * (1.0 - d["vignette"] * r2)[..., None]
    if cfg.exposure:
        x = x * d["exposure"]
    if cfg.noise:
        nrng = np.random.default_rng(int(d["noise_seed"]))
        sd = np.sqrt(cfg.shot * np.clip(x, 0, None) + cfg.read**2)
        x = x + nrng.standard_normal(x.shape) * sd
    if cfg.white_balance:
        x = x * np.array([d["wb_r"], 1.0, d["wb_b"]])
    out = np.rint(_to_srgb(x) * 255.0).astype(np.uint8)
    if not cfg.jpeg:
        return out
    buf = io.BytesIO()
    Image.fromarray(out).save(buf, format="JPEG", quality=d["quality"], subsampling=2)
    return buf.getvalue()


def phone_photo(rgb: np.ndarray, cfg: PhoneConfig, seed: int | tuple[int, ...]) -> np.ndarray:
    """The phone's photo of a rendered image as (H, W, 3) uint8 pixels (JPEG decoded)."""
    got = phone_jpeg(rgb, cfg, seed)
    if isinstance(got, np.ndarray):
        return got
    return open_rgb(got, what="phone photo")


def _copy_side_files(src: Path, out: Path) -> None:
    for p in sorted(src.iterdir()):
        if p.is_file() and (p.name == "instances.json" or p.name.startswith("free_space")):
            shutil.copyfile(p, out / p.name)


def derive_phone_queries(
    src_dir: Path | str,
    out_dir: Path | str,
    cfg: PhoneConfig | None = None,
    *,
    overwrite: bool = False,
    rows: Sequence[int] | None = None,
) -> dict[str, object]:
    """A phone query directory from a rendered one (see the module docstring).

    Args:
        src_dir: a query directory of rendered goal images (``simview queries``).
        out_dir: the phone query directory (empty unless ``overwrite``).
        cfg: the camera.
        overwrite: clear a previous run's outputs.
        rows: photograph and keep only these rows of the table, in this order (each photo is
            the one the whole pool would get: the seeds do not depend on the selection).

    Returns:
        The ``summary.json`` document (the rendered one's, plus ``camera``).

    Raises:
        SimViewError: a source that is not a query directory, an unwritable output.
    """
    cfg = cfg or PhoneConfig()
    t0 = time.perf_counter()
    src = Path(src_dir).expanduser().resolve()
    qt = read_queries(src)
    if qt.num_rows == 0:
        raise SimViewError(f"{qt.path}: no queries to photograph")
    out = prepare_out_dir(
        out_dir,
        overwrite=overwrite,
        owned=(*RUN_FILES, "images/*.jpg"),
        marker=QUERY_TABLE,
        what="phone query directory",
    )
    if out.resolve() == src:
        raise SimViewError(f"{out}: the phone queries must go to another directory than {src}")
    (out / "images").mkdir(exist_ok=True)
    (out / "crops").mkdir(exist_ok=True)
    iids = qt.array("instance_id", np.int64)
    boxes = np.stack([qt.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
    counter: dict[int, int] = {}
    ks = []
    for iid in iids.tolist():
        ks.append(counter.get(iid, 0))
        counter[iid] = ks[-1] + 1
    sel = list(range(qt.num_rows)) if rows is None else [int(r) for r in rows]
    if any(not 0 <= r < qt.num_rows for r in sel):
        raise SimViewError(f"{qt.path}: rows outside its {qt.num_rows} queries")
    files = qt.files("image")
    images, crops = [], []
    for row in sel:
        img_path, iid, k = files[row], int(iids[row]), ks[row]
        stem = Path(img_path).stem
        rgb = open_rgb(img_path, what="goal image", exif_transpose=False)
        data = phone_jpeg(rgb, cfg, phone_seed(cfg, iid, k))
        if isinstance(data, np.ndarray):
            photo = data
            rel_img = f"images/{stem}.png"
            write_png(out / rel_img, photo)
        else:
            rel_img = f"images/{stem}.jpg"
            atomic_write(out / rel_img, data)
            photo = open_rgb(data, what="phone photo")
        rel_crop = f"crops/{stem}.png"
        write_png(out / rel_crop, crop_square(photo, square_box(tuple(boxes[row].tolist()))))
        images.append(rel_img)
        crops.append(rel_crop)
    _copy_side_files(src, out)
    table = qt.table if rows is None else qt.table.take(pa.array(sel, pa.int64()))
    for name, vals in (("image", images), ("crop", crops)):
        table = table.set_column(
            table.schema.get_field_index(name), name, pa.array(vals, pa.string())
        )
    try:
        summary = json.loads((src / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    summary["camera"] = {"model": "phone", "from": str(src), **asdict(cfg)}
    summary["phone_seconds"] = round(time.perf_counter() - t0, 3)
    write_json(out / "summary.json", summary)
    write_table(table, out / QUERY_TABLE)  # the table last: a directory with it is complete
    return summary


__all__ = [
    "CAMERAS",
    "EFFECTS",
    "PhoneConfig",
    "derive_phone_queries",
    "phone_jpeg",
    "phone_photo",
    "phone_seed",
]
