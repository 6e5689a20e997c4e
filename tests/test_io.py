"""simview.io: atomic writes keep the old file on failure and leave no temporary files."""

from __future__ import annotations

import os

import pytest

from simview.io import atomic_path, atomic_write, write_json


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
