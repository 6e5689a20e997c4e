"""The MIRO and ObjectPI multi-view object sets → SimView observation directories.

- MIRO (Kanezaki et al., RotationNet, CVPR 2018; github.com/kanezaki/MIRO): ``SRC/<category>/
  <name>_<instance>_<view>.png`` with instances 1..10 and views 001..160 (12 categories).
- ObjectPI (Ho et al., "PIEs: Pose Invariant Embeddings", CVPR 2019; a.k.a. OOWL):
  ``SRC/{train,eval}/<category>/<instance>/<image>`` with 8 views per instance.

Labels are instances (what fine-tuning and the ARI evaluation cluster). Each image becomes one
crop: the whole image, squared with black padding exactly like SimView's crops; there are no
poses (NaN), ``instances.json`` has ``centroid: null``. ``split`` gives ``OUT/train`` and
``OUT/test``: ``"views"`` puts a seeded random half of each instance's views in each;
``"instances"`` splits the objects (ObjectPI: its own train/eval folders; MIRO: a seeded half
of each category's instances); ``"none"`` writes ``OUT`` itself.
"""

from __future__ import annotations

import logging
import re
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.observe.crops import crop_square, square_box
from simview.observe.table import ObservationRecord, ObservationWriter, write_json

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
SPLITS = ("views", "instances", "none")
_MIRO_NAME = re.compile(r"^(?P<name>.+)_(?P<instance>\d+)_(?P<view>\d+)\.png$", re.IGNORECASE)


@dataclass(frozen=True)
class ViewImage:
    """One image of a multi-view set.

    Attributes:
        path: the image file.
        category: object category (folder name).
        instance: instance label, unique over the set (e.g. ``"car_3"``, ``"train/mug/mug_01"``).
        view: view index within the instance (sorted order for ObjectPI).
        part: the source part (``"train"``/``"eval"`` for ObjectPI, ``""`` for MIRO).
    """

    path: Path
    category: str
    instance: str
    view: int
    part: str = ""


def scan_miro(src: str | Path) -> list[ViewImage]:
    """Every image of a MIRO tree (``SRC/<category>/<name>_<instance>_<view>.png``).

    Raises:
        SimViewError: a missing folder, no images, or a PNG whose name does not follow the pattern.
    """
    root = Path(src)
    if not root.is_dir():
        raise SimViewError(f"{root}: MIRO folder not found")
    out: list[ViewImage] = []
    for cat_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for f in sorted(cat_dir.iterdir()):
            if f.suffix.lower() != ".png":
                continue
            m = _MIRO_NAME.match(f.name)
            if m is None:
                raise SimViewError(
                    f"{f}: MIRO names must be <name>_<instance>_<view>.png, e.g. car_3_017.png"
                )
            out.append(
                ViewImage(
                    path=f,
                    category=cat_dir.name,
                    instance=f"{cat_dir.name}_{int(m['instance'])}",
                    view=int(m["view"]),
                )
            )
    if not out:
        raise SimViewError(f"{root}: no MIRO images (<category>/<name>_<instance>_<view>.png)")
    return out


def scan_objectpi(src: str | Path) -> list[ViewImage]:
    """Every image of an ObjectPI tree (``SRC/{train,eval}/<category>/<instance>/<image>``).

    Raises:
        SimViewError: no ``train``/``eval`` folder, or no images.
    """
    root = Path(src)
    parts = [p for p in ("train", "eval") if (root / p).is_dir()]
    if not parts:
        raise SimViewError(
            f"{root}: no train/ or eval/; ObjectPI is SRC/{{train,eval}}/<category>/<instance>/"
        )
    out: list[ViewImage] = []
    for part in parts:
        for cat_dir in sorted(p for p in (root / part).iterdir() if p.is_dir()):
            for inst_dir in sorted(p for p in cat_dir.iterdir() if p.is_dir()):
                files = sorted(f for f in inst_dir.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
                for v, f in enumerate(files):
                    out.append(
                        ViewImage(
                            path=f,
                            category=cat_dir.name,
                            instance=f"{part}/{cat_dir.name}/{inst_dir.name}",
                            view=v,
                            part=part,
                        )
                    )
    if not out:
        raise SimViewError(f"{root}: no images under {'/, '.join(parts)}/<category>/<instance>/")
    return out


def split_images(images: list[ViewImage], split: str, seed: int = 0) -> dict[str, list[ViewImage]]:
    """Split a set into named parts.

    Args:
        images: the set.
        split: ``"views"`` (half of each instance's views to test, seeded), ``"instances"`` (by
            object: ObjectPI's train/eval parts when both exist, else a seeded half of each
            category's instances), or ``"none"``.
        seed: random seed.

    Returns:
        ``{"all": ...}`` for ``"none"``, else ``{"train": ..., "test": ...}``.
    """
    if split not in SPLITS:
        raise SimViewError(f"split must be one of {', '.join(SPLITS)}, got {split!r}")
    if split == "none":
        return {"all": list(images)}
    rng = np.random.default_rng(seed)
    by_inst: dict[str, list[ViewImage]] = {}
    for im in images:
        by_inst.setdefault(im.instance, []).append(im)
    train: list[ViewImage] = []
    test: list[ViewImage] = []
    if split == "views":
        for inst in sorted(by_inst):
            views = sorted(by_inst[inst], key=lambda v: v.view)
            if len(views) < 2:
                raise SimViewError(
                    f"instance {inst!r} has {len(views)} view; a views split needs 2+"
                )
            perm = rng.permutation(len(views))
            n_test = len(views) // 2
            test_idx = set(perm[:n_test].tolist())
            for i, v in enumerate(views):
                (test if i in test_idx else train).append(v)
        return {"train": train, "test": test}
    parts = {im.part for im in images}
    if parts == {"train", "eval"}:
        return {
            "train": [im for im in images if im.part == "train"],
            "test": [im for im in images if im.part == "eval"],
        }
    by_cat: dict[str, list[str]] = {}
    for inst, views in by_inst.items():
        by_cat.setdefault(views[0].category, []).append(inst)
    test_inst: set[str] = set()
    for cat in sorted(by_cat):
        insts = sorted(by_cat[cat])
        if len(insts) < 2:
            raise SimViewError(
                f"category {cat!r} has {len(insts)} instance; an instances split needs 2+"
            )
        perm = rng.permutation(len(insts))
        test_inst.update(insts[i] for i in perm[: len(insts) // 2])
    return {
        "train": [im for im in images if im.instance not in test_inst],
        "test": [im for im in images if im.instance in test_inst],
    }


def write_multiview(
    images: list[ViewImage],
    out_dir: Path,
    ids: dict[str, int],
    *,
    dataset: str,
    src: Path,
    summary_extra: dict[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write one observation directory of multi-view images (one whole-image crop each).

    Each image is squared with black padding by the observe stage's crop geometry
    (``square_box`` of the whole-image box, then ``crop_square``); the row's box is the whole
    image, ``mask_area`` its pixel count, poses and ``hfov`` NaN, ``point_id`` -1.
    ``sources.json`` lists each ``obs_id``'s source file, instance label and view.
    """
    t0 = time.perf_counter()
    writer = ObservationWriter(out_dir, overwrite=overwrite)
    try:
        nan = float("nan")
        sources: list[dict[str, object]] = []
        for frame_id, im in enumerate(images):
            # pixels as stored: an importer never rotates a dataset's images by their EXIF tag
            rgb = open_rgb(im.path, what=f"{dataset} image", exif_transpose=False)
            h, w = rgb.shape[:2]
            box = (0, 0, w, h)
            rel = writer.write_crop(
                f"{frame_id:06d}_{ids[im.instance]}", crop_square(rgb, square_box(box))
            )
            sources.append(
                {
                    "obs_id": len(writer.records),
                    "source": str(im.path.relative_to(src)),
                    "label": im.instance,
                    "view": im.view,
                }
            )
            writer.add(
                ObservationRecord(
                    instance_id=ids[im.instance],
                    category=im.category,
                    frame_id=frame_id,
                    point_id=-1,
                    position=(nan, nan, nan),
                    rotation=(nan, nan, nan, nan),
                    hfov=nan,
                    width=w,
                    height=h,
                    bbox=box,
                    mask_area=w * h,
                    truncated=False,
                    crop=rel,
                )
            )
        present = sorted({im.instance for im in images}, key=lambda s: ids[s])
        cats = {im.instance: im.category for im in images}
        doc: dict[str, object] = {
            "scene": dataset,
            "scene_dir": None,
            "instances": [
                {
                    "id": ids[s],
                    "category": cats[s],
                    "region": -1,
                    "name": s,
                    "centroid": None,
                    "bounds_min": None,
                    "bounds_max": None,
                }
                for s in present
            ],
        }
        views = Counter(im.instance for im in images)
        per_cat = Counter(im.category for im in images)
        summary: dict[str, object] = {
            "source": dataset,
            "src": str(src.resolve()),
            "frames": len(images),
            "crops": len(images),
            "instances_seen": len(present),
            "crops_per_category": dict(sorted(per_cat.items())),
            "views_per_instance": {
                "min": min(views.values(), default=0),
                "max": max(views.values(), default=0),
            },
            **(summary_extra or {}),
            "seconds": round(time.perf_counter() - t0, 3),
        }
        write_json(writer.dir / "sources.json", sources)
        writer.finish(instances=doc, summary=summary)
    except BaseException:
        writer.abort()
        raise
    return writer.dir


def import_multiview(
    images: list[ViewImage],
    src: Path,
    out_dir: str | Path,
    *,
    dataset: str,
    split: str,
    seed: int,
    overwrite: bool = False,
) -> Path:
    """Split a scanned set and write ``OUT/train`` + ``OUT/test`` (or ``OUT`` for ``"none"``).

    Instance ids are 1..N over the whole set (sorted labels), so both parts share them.
    """
    names = sorted({im.instance for im in images})
    ids = {s: i + 1 for i, s in enumerate(names)}
    parts = split_images(images, split, seed)
    extra = {"split": split, "seed": seed}
    if split == "none":
        return write_multiview(
            parts["all"],
            Path(out_dir),
            ids,
            dataset=dataset,
            src=src,
            summary_extra=extra,
            overwrite=overwrite,
        )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SimViewError(f"output {out} exists and is not a directory; choose another --out")
    for name in ("train", "test"):
        write_multiview(
            parts[name],
            out / name,
            ids,
            dataset=dataset,
            src=src,
            summary_extra={**extra, "part": name},
            overwrite=overwrite,
        )
    log.info(
        "%s: %d train + %d test images of %d instances -> %s",
        dataset,
        len(parts["train"]),
        len(parts["test"]),
        len(names),
        out,
    )
    return out


def import_miro(
    src: str | Path,
    out_dir: str | Path,
    *,
    split: str = "views",
    seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Import MIRO (``SRC/<category>/<name>_<instance>_<view>.png``).

    Args:
        src: the unzipped ``MIRO`` folder.
        out_dir: output; ``train/`` and ``test/`` observation directories unless ``split="none"``.
        split: ``"views"``, ``"instances"`` or ``"none"`` (see :func:`split_images`).
        seed: seed of the split.
        overwrite: clear a previous run's outputs.

    Returns:
        ``out_dir``.
    """
    src = Path(src)
    return import_multiview(
        scan_miro(src), src, out_dir, dataset="miro", split=split, seed=seed, overwrite=overwrite
    )


def import_objectpi(
    src: str | Path,
    out_dir: str | Path,
    *,
    split: str = "views",
    seed: int = 0,
    overwrite: bool = False,
) -> Path:
    """Import ObjectPI (``SRC/{train,eval}/<category>/<instance>/<image>``).

    Args:
        src: the ObjectPI root holding ``train/`` and/or ``eval/``.
        out_dir: output; ``train/`` and ``test/`` observation directories unless ``split="none"``.
        split: ``"views"``, ``"instances"`` or ``"none"`` (see :func:`split_images`).
        seed: seed of the split.
        overwrite: clear a previous run's outputs.

    Returns:
        ``out_dir``.
    """
    src = Path(src)
    return import_multiview(
        scan_objectpi(src),
        src,
        out_dir,
        dataset="objectpi",
        split=split,
        seed=seed,
        overwrite=overwrite,
    )


__all__ = [
    "SPLITS",
    "ViewImage",
    "import_miro",
    "import_objectpi",
    "scan_miro",
    "scan_objectpi",
    "split_images",
]
