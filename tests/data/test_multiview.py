"""MIRO and ObjectPI multi-view trees → observation directories (train / test)."""

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.cli.main import main
from simview.data.multiview import import_miro, import_objectpi, scan_miro, split_images
from simview.errors import SimViewError
from simview.observe.table import read_table

MIRO_CATS = ("bus", "cup")


def colour(*key) -> tuple[int, int, int]:
    h = abs(hash(key)) % (1 << 24)
    return (h >> 16 & 255 | 1, h >> 8 & 255 | 1, h & 255 | 1)  # never black


def write_image(path: Path, size, col, fmt="PNG"):
    path.parent.mkdir(parents=True, exist_ok=True)
    a = np.zeros((size[1], size[0], 3), np.uint8)
    a[...] = col
    a[0, 0] = (255, 255, 255)  # mark the top-left corner
    Image.fromarray(a).save(path, format=fmt)


def write_miro(root: Path, views=6, instances=4) -> Path:
    """MIRO layout: <category>/<category>_<instance>_<view:03d>.png, instances from 1."""
    for c in MIRO_CATS:
        for i in range(1, instances + 1):
            for v in range(1, views + 1):
                size = (20, 12) if v % 2 else (9, 16)  # landscape and portrait
                write_image(root / c / f"{c}_{i}_{v:03d}.png", size, colour(c, i, v))
    return root


def write_objectpi(root: Path) -> Path:
    """ObjectPI layout: {train,eval}/<category>/<instance>/<8 images>."""
    for part, insts in (("train", ("a1", "a2")), ("eval", ("b1",))):
        for c in ("mug", "shoe"):
            for inst in insts:
                for v in range(8):
                    write_image(
                        root / part / c / f"{c}_{inst}" / f"{v:02d}.jpg",
                        (16, 10),
                        colour(part, c, inst, v),
                        "JPEG",
                    )
    return root


def table(d: Path):
    return read_table(d, check_crops=True).to_pylist()


def labels(d: Path):
    src = json.loads((d / "sources.json").read_text())
    return [s["label"] for s in src], [s["source"] for s in src]


def test_miro_views_split(tmp_path: Path):
    src = write_miro(tmp_path / "MIRO")
    out = import_miro(src, tmp_path / "obs", split="views", seed=3)
    tr, te = table(out / "train"), table(out / "test")
    assert len(tr) + len(te) == 2 * 4 * 6
    (ltr, str_), (lte, ste) = labels(out / "train"), labels(out / "test")
    assert not set(str_) & set(ste)  # every image in exactly one part
    for lab in set(ltr) | set(lte):
        assert ltr.count(lab) == 3 and lte.count(lab) == 3  # half of each instance's views
    # one id per instance label, shared by both parts; labels are instances, not categories
    ids = {}
    for rows, labs in ((tr, ltr), (te, lte)):
        for r, lab in zip(rows, labs, strict=True):
            assert ids.setdefault(lab, r["instance_id"]) == r["instance_id"]
            assert r["category"] == lab.rsplit("_", 1)[0]
    assert len(ids) == 8 and len(set(ids.values())) == 8
    inst = json.loads((out / "train" / "instances.json").read_text())
    assert all(i["centroid"] is None for i in inst["instances"]) and len(inst["instances"]) == 8
    # same seed, same split; another seed, another one
    again = import_miro(src, tmp_path / "obs2", split="views", seed=3)
    assert labels(again / "test") == labels(out / "test")
    other = import_miro(src, tmp_path / "obs3", split="views", seed=4)
    assert labels(other / "test")[1] != labels(out / "test")[1]


def test_crops_are_the_images_squared_with_black(tmp_path: Path):
    src = write_miro(tmp_path / "MIRO", views=2, instances=2)
    out = import_miro(src, tmp_path / "obs", split="none")
    rows = table(out)
    _, sources = labels(out)
    assert len(rows) == 8
    for r, s in zip(rows, sources, strict=True):
        img = np.asarray(Image.open(src / s).convert("RGB"))
        crop = np.asarray(Image.open(out / r["crop"]))
        h, w = img.shape[:2]
        side = max(h, w)
        assert crop.shape == (side, side, 3)
        assert (r["x0"], r["y0"], r["x1"], r["y1"], r["width"], r["height"]) == (0, 0, w, h, w, h)
        assert (
            r["mask_area"] == w * h
            and not r["truncated"]
            and np.isnan(r["pos_x"])
            and np.isnan(r["hfov"])
        )
        oy, ox = (side - h) // 2, (side - w) // 2
        np.testing.assert_array_equal(crop[oy : oy + h, ox : ox + w], img)
        pad = np.ones((side, side), bool)
        pad[oy : oy + h, ox : ox + w] = False
        assert (crop[pad] == 0).all() and pad.sum() == side * side - w * h


def test_miro_instances_split(tmp_path: Path):
    src = write_miro(tmp_path / "MIRO", views=2)
    out = import_miro(src, tmp_path / "obs", split="instances", seed=0)
    ltr, lte = labels(out / "train")[0], labels(out / "test")[0]
    assert not set(ltr) & set(lte)
    for c in MIRO_CATS:  # half of each category's instances on each side
        assert (
            len({x for x in ltr if x.startswith(c)}) == 2
            and len({x for x in lte if x.startswith(c)}) == 2
        )


def test_objectpi(tmp_path: Path):
    src = write_objectpi(tmp_path / "objectpi")
    out = import_objectpi(src, tmp_path / "inst", split="instances")
    ltr, lte = labels(out / "train")[0], labels(out / "test")[0]
    assert {x.split("/")[0] for x in ltr} == {"train"} and {x.split("/")[0] for x in lte} == {
        "eval"
    }
    assert len(ltr) == 2 * 2 * 8 and len(lte) == 2 * 1 * 8
    out = import_objectpi(src, tmp_path / "views", split="views")
    tr, te = table(out / "train"), table(out / "test")
    assert len(tr) == len(te) == 6 * 4
    assert {r["instance_id"] for r in tr} == {r["instance_id"] for r in te} == set(range(1, 7))
    assert {r["category"] for r in tr} == {"mug", "shoe"}


def test_bad_trees(tmp_path: Path):
    src = write_miro(tmp_path / "MIRO", views=2, instances=1)
    write_image(src / "bus" / "bus-7-001.png", (4, 4), (9, 9, 9))
    with pytest.raises(SimViewError, match="bus-7-001.png"):
        scan_miro(src)
    with pytest.raises(SimViewError, match="not found"):
        import_miro(tmp_path / "nope", tmp_path / "o")
    with pytest.raises(SimViewError, match="no train/ or eval/"):
        import_objectpi(tmp_path, tmp_path / "o")
    one = write_miro(tmp_path / "M1", views=2, instances=1)
    with pytest.raises(SimViewError, match="instances split needs 2"):
        split_images(scan_miro(one), "instances")
    with pytest.raises(SimViewError, match="split must be"):
        split_images(scan_miro(one), "halves")


def test_cli(tmp_path: Path, capsys):
    src = write_miro(tmp_path / "MIRO", views=2, instances=2)
    assert main(["import", "miro", str(src), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert "miro: 4 crops" in out and str(tmp_path / "o" / "train") in out
    assert main(["import", "miro", str(src), "--out", str(tmp_path / "o")]) == 2  # not empty
    assert "not empty" in capsys.readouterr().err
    assert main(["import", "miro", str(src), "--out", str(tmp_path / "o"), "--overwrite"]) == 0
