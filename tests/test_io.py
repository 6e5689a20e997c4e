"""simview.io: atomic writes keep the old file on failure and leave no temporary files;
prepare_out_dir creates, checks and clears output directories."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.errors import SimViewError
from simview.io import (
    atomic_path,
    atomic_write,
    prepare_out_dir,
    resolve_paths,
    write_json,
    write_png,
)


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


def _dead_pid() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid  # exited and reaped: no such process now


def test_stale_temporaries_of_dead_runs_are_removed(tmp_path):
    from simview.io import StagedDir, remove_stale_temps

    dead = _dead_pid()
    target = tmp_path / "out.json"
    stale_file = tmp_path / f".out.json.{dead}.abcd1234.tmp"
    stale_file.write_text("half")
    stale_dir = tmp_path / f".out.json.tmp-{dead}-0a1b2c3d"
    stale_dir.mkdir()
    live = tmp_path / f".out.json.{os.getpid()}.abcd1234.tmp"
    live.write_text("mine")
    other = tmp_path / ".out.json.notes.txt"
    other.write_text("not a temporary")
    write_json(target, {"a": 1})  # a writer cleans its own target's dead temporaries first
    assert not stale_file.exists() and not stale_dir.exists()
    assert live.exists() and other.exists() and json.loads(target.read_text()) == {"a": 1}
    # a staged directory does the same for its target
    d = tmp_path / "run"
    (tmp_path / f".run.tmp-{dead}-0a1b2c3d").mkdir()
    with StagedDir(d, marker="done") as tmp:
        (tmp / "done").write_text("1")
    assert sorted(p.name for p in tmp_path.glob(".run*")) == []
    assert remove_stale_temps(target) == []


def test_staged_dir_replaces_only_when_complete_and_locks(tmp_path):
    from simview.io import StagedDir, lock_path, output_lock

    out = tmp_path / "out"
    with StagedDir(out, marker="done") as tmp:
        (tmp / "done").write_text("old")
    with pytest.raises(RuntimeError), StagedDir(out, overwrite=True, marker="done") as tmp:
        (tmp / "done").write_text("new")
        raise RuntimeError("killed half-way")
    assert (out / "done").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    with pytest.raises(SimViewError, match="not empty"):
        StagedDir(out, marker="done").open()
    with output_lock(out):  # the same process may nest its own lock
        with StagedDir(out, overwrite=True, marker="done") as tmp:
            (tmp / "done").write_text("new")
        assert lock_path(out).exists()
    assert (out / "done").read_text() == "new" and not lock_path(out).exists()
    lock_path(out).write_text(f"{_dead_pid()}\n")  # stale: taken over
    with output_lock(out):
        pass
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("x")
    with pytest.raises(SimViewError, match="refusing to overwrite"):
        StagedDir(tmp_path / "mine", overwrite=True, marker="done").open()


def test_resolve_paths_is_path_resolve(tmp_path, monkeypatch):
    """Folders resolved once give what Path.resolve gives: links, .., missing files, cwd."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "x.png").write_bytes(b"x")
    (tmp_path / "to_a").symlink_to(a)
    (b / "y.png").symlink_to(a / "x.png")  # a leaf that is a link
    (a / "out.png").symlink_to("/etc/passwd")
    (a / "loop.png").symlink_to(a / "loop.png")
    monkeypatch.chdir(b)
    cases = [
        a / "x.png", tmp_path / "to_a" / "x.png", b / "y.png", a / "out.png", a / "missing.png",
        a / ".." / "a" / "x.png", tmp_path / "to_a" / ".." / "b", a / ".", a / "..",
        "y.png", "x/../y.png", str(a / "x.png"),
    ]  # fmt: skip
    assert resolve_paths(cases) == [str(Path(c).resolve()) for c in cases]
    loop = tmp_path / "to_a" / "loop.png"  # Path.resolve raises on a loop; realpath does not
    assert resolve_paths([loop]) == [os.path.realpath(loop)]
    assert resolve_paths([]) == []
