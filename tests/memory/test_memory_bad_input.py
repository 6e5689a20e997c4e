"""Bad input to the memory stage: crops outside the table's directory, instance ids <= 0,
corrupt memory files, an unwritable or locked --out, image bombs and 16-bit query images."""

import json
import os
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from memory_helpers import FakeEncoder
from PIL import Image

from simview.cli.main import main
from simview.errors import SimViewError
from simview.io import lock_path
from simview.memory.query import answer_queries, check_images
from simview.memory.store import Memory


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _edit_table(obs, dst, column, value):
    shutil.copytree(obs, dst)
    t = pq.read_table(dst / "observations.parquet")
    col = t.column(column).to_pylist()
    col[0] = value
    t = t.set_column(
        t.column_names.index(column),
        t.schema.field(column),
        pa.array(col, t.schema.field(column).type),
    )
    pq.write_table(t, dst / "observations.parquet")
    return dst


@pytest.mark.parametrize("crop", ["../../../../etc/passwd", "/etc/passwd", "out/leak.png"])
def test_register_refuses_crops_outside(tiny_obs, tmp_path, fake_models, capsys, crop):
    _, obs = tiny_obs
    d = _edit_table(obs, tmp_path / "o", "crop", crop)
    (d / "out").symlink_to(tmp_path)  # a symlink pointing outside the directory
    shutil.copy(next((obs / "crops").glob("*.png")), tmp_path / "leak.png")
    rc, out, err = run(capsys, "register", d, "--out", tmp_path / "mem")
    assert rc == 2 and out == "" and err.count("\n") == 1 and "row 0" in err, err
    assert not (tmp_path / "mem").exists()


def test_finetune_loader_refuses_crops_outside(tiny_obs, tmp_path):
    from simview.train.data import read_observations

    _, obs = tiny_obs
    d = _edit_table(obs, tmp_path / "o", "crop", "../x.png")
    with pytest.raises(SimViewError, match="points outside") as e:
        read_observations(d)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("iid", [0, -3])
def test_register_refuses_instance_ids_not_positive(tiny_obs, tmp_path, fake_models, capsys, iid):
    _, obs = tiny_obs
    d = _edit_table(obs, tmp_path / "o", "instance_id", iid)
    rc, _, err = run(capsys, "register", d, "--out", tmp_path / "mem")
    assert rc == 2 and err.count("\n") == 1 and f"instance_id {iid}" in err, err


@pytest.fixture
def mem_dir(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    return Memory.build(obs, FakeEncoder()).save(tmp_path / "mem")


def _corrupt(mem_dir, tmp_path, name, fn):
    d = tmp_path / f"bad{len(list(tmp_path.iterdir()))}"
    shutil.copytree(mem_dir, d)
    fn(d / name)
    return d


def _set_col(column, value):
    def fn(p):
        t = pq.read_table(p)
        col = t.column(column).to_pylist()
        col[0] = value
        t = t.set_column(
            t.column_names.index(column),
            t.schema.field(column),
            pa.array(col, t.schema.field(column).type),
        )
        pq.write_table(t, p)

    return fn


def _header(**kw):
    def fn(p):
        h = json.loads(p.read_text())
        h.update(kw)
        p.write_text(json.dumps(h))

    return fn


def test_memory_load_trusts_no_file(mem_dir, tmp_path):
    n, dim = Memory.load(mem_dir).vectors.shape
    cases = [
        ("vectors.npy", lambda p: p.write_bytes(b""), "vectors.npy"),
        ("vectors.npy", lambda p: p.write_bytes(p.read_bytes()[:200]), "vectors.npy"),
        ("vectors.npy", lambda p: np.save(p, np.zeros((n, dim), np.float64)), "float64"),
        ("vectors.npy", lambda p: np.save(p, np.zeros((n, dim + 1), np.float32)), "header says"),
        ("vectors.npy", lambda p: np.save(p, np.full((n, dim), np.nan, np.float32)), "NaN"),
        (
            "vectors.npy",
            lambda p: np.save(p, np.array([{}] * n, dtype=object), allow_pickle=True),
            "vectors.npy",
        ),
        (
            "observations.parquet",
            lambda p: pq.write_table(pq.read_table(p).drop(["source"]), p),
            "lacks columns",
        ),  # fmt: skip
        ("observations.parquet", _set_col("crop", None), "null"),
        ("observations.parquet", _set_col("crop", "/etc/passwd"), "not inside its source"),
        ("observations.parquet", lambda p: pq.write_table(pq.read_table(p).slice(1), p), "rows"),
        ("observations.parquet", lambda p: p.write_bytes(b"PAR1"), "not a readable parquet"),
        (
            "instances.parquet",
            lambda p: pq.write_table(pq.read_table(p).drop(["category"]), p),
            "lacks columns",
        ),  # fmt: skip
        ("header.json", lambda p: p.write_text("{"), "not valid JSON"),
        ("header.json", lambda p: p.write_text("[]"), "not a JSON object"),
        ("header.json", _header(dim="wide"), "dim"),
        ("header.json", _header(dtype="int8"), "dtype"),
        ("header.json", _header(sources=[{"path": 3}]), "header.json"),
    ]
    for name, fn, match in cases:
        d = _corrupt(mem_dir, tmp_path, name, fn)
        with pytest.raises(SimViewError, match=match) as e:
            Memory.load(d)
        msg = str(e.value)
        assert "\n" not in msg and str(d) in msg, (name, match, msg)


def test_register_checks_out_before_embedding(tiny_obs, tmp_path, fake_models, capsys, monkeypatch):
    from simview.memory import encoding

    def no_embedding(*a, **k):
        raise AssertionError("embedded before the output was checked")

    monkeypatch.setattr(encoding, "embed", no_embedding)
    _, obs = tiny_obs
    (tmp_path / "file").write_text("x")  # --out under a file: its directory cannot be made
    rc, _, err = run(capsys, "register", obs, "--out", tmp_path / "file" / "mem")
    assert rc == 2 and err.count("\n") == 1 and "choose a writable --out" in err, err
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("mine")
    rc, _, err = run(capsys, "register", obs, "--out", tmp_path / "junk")
    assert rc == 2 and "refusing to overwrite" in err


def test_register_refuses_a_locked_out_and_takes_over_a_stale_lock(
    tiny_obs, tmp_path, fake_models, capsys
):
    _, obs = tiny_obs
    out = tmp_path / "mem"
    lock = lock_path(out)
    lock.write_text(f"{os.getppid()}\n")  # a live process (our parent) holds it
    rc, _, err = run(capsys, "register", obs, "--out", out)
    assert rc == 2 and "being written by another simview run" in err and err.count("\n") == 1
    assert not out.exists()
    lock.write_text("999999999\n")  # a pid that is not alive: stale
    rc, _, err = run(capsys, "register", obs, "--out", out)
    assert rc == 0, err
    assert not lock.exists() and Memory.load(out).header.count > 0


def test_query_images_through_the_one_image_opener(mem_dir, tmp_path):
    mem = Memory.load(mem_dir)
    bomb = tmp_path / "bomb.png"
    Image.new("1", (30000, 30000)).save(bomb, optimize=True)
    with pytest.raises(SimViewError, match="over the limit") as e:
        check_images([bomb])
    assert "\n" not in str(e.value)
    # a 16-bit PNG is scaled to 8 bits, not clipped to white
    grey = np.linspace(0, 65535, 64 * 64).reshape(64, 64).astype(np.uint16)
    p16, p8 = tmp_path / "q16.png", tmp_path / "q8.png"
    Image.fromarray(grey).save(p16)
    Image.fromarray(np.round(grey / 257.0).astype(np.uint8)).convert("RGB").save(p8)
    a16, a8 = answer_queries(mem, [p16, p8], encoder=FakeEncoder())
    assert a16.ranking.best.instance_id == a8.ranking.best.instance_id
    assert a16.ranking.best.score == pytest.approx(a8.ranking.best.score, abs=1e-5)
