"""simview.io: atomic writes keep the old file on failure and leave no temporary files;
prepare_out_dir creates, checks and clears output directories."""

from __future__ import annotations

import os

import numpy as np
import pytest
from PIL import Image

from simview.errors import SimViewError
from simview.io import atomic_path, atomic_write, prepare_out_dir, write_json, write_png


def test_atomic_write_replaces_with_usual_permissions(tmp_path):
    p = tmp_path / "a.txt"
    atomic_write(p, "old")
    atomic_write(p, b"new")
    assert p.read_text() == "new"
    mask = os.umask(0)
    os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_path_failure_keeps_the_old_file_and_no_temp(tmp_path):
    p = tmp_path / "b.bin"
    p.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(p) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer died")
    assert p.read_bytes() == b"old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["b.bin"]


def test_atomic_path_suffix_and_json_failure(tmp_path):
    with atomic_path(tmp_path / "f.png", suffix=".png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"x")
    assert (tmp_path / "f.png").read_bytes() == b"x"
    js = tmp_path / "d.json"
    write_json(js, {"a": 1})
    with pytest.raises(TypeError):
        write_json(js, {"a": object()})  # not serialisable: old file stays, no temp left
    assert js.read_text().startswith("{") and '"a": 1' in js.read_text()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["d.json", "f.png"]


def test_prepare_out_dir_refuses_what_it_must(tmp_path):
    d = prepare_out_dir(tmp_path / "new" / "out")
    assert d.is_dir() and not any(d.iterdir())  # created, write probe removed
    (d / "keep.txt").write_text("x")
    with pytest.raises(SimViewError, match="not empty"):
        prepare_out_dir(d)
    assert prepare_out_dir(d, reuse=True) == d and (d / "keep.txt").is_file()
    with pytest.raises(SimViewError, match="not a directory"):
        prepare_out_dir(d / "keep.txt")
    with pytest.raises(SimViewError, match="empty; pass --out"):
        prepare_out_dir(" ")
    with pytest.raises(SimViewError, match="holds no run.json; refusing"):
        prepare_out_dir(d, overwrite=True, marker="run.json")
    assert (d / "keep.txt").is_file()


def test_prepare_out_dir_overwrite_removes_only_owned_files(tmp_path):
    d = tmp_path / "out"
    (d / "crops").mkdir(parents=True)
    for name in ("table.parquet", "crops/a.png", "crops/b.png", "crops/notes.txt", "mine.txt"):
        (d / name).write_text("x")
    prepare_out_dir(d, overwrite=True, owned=("table.parquet", "crops/*.png"))
    left = sorted(str(p.relative_to(d)) for p in d.rglob("*"))
    assert left == ["crops", "crops/notes.txt", "mine.txt"]


def test_prepare_out_dir_unwritable(tmp_path):
    (tmp_path / "file").write_text("x")  # a directory cannot be made below a file
    with pytest.raises(SimViewError, match="cannot write to run directory"):
        prepare_out_dir(tmp_path / "file" / "run", what="run directory")


def test_write_png_round_trip(tmp_path):
    img = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    p = write_png(tmp_path / "a.png", img)
    with Image.open(p) as im:
        np.testing.assert_array_equal(np.asarray(im), img)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.png"]
