import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from memory_helpers import FakeEncoder, distinct_copy

from simview import __version__
from simview.errors import SimViewError
from simview.memory import files
from simview.memory.store import FORMAT_VERSION, Memory


def _same(a: Memory, b: Memory) -> None:
    np.testing.assert_array_equal(np.asarray(a.vectors), np.asarray(b.vectors))
    np.testing.assert_array_equal(a.obs_id, b.obs_id)
    np.testing.assert_array_equal(a.instance_id, b.instance_id)
    assert list(a.crop) == list(b.crop)
    assert a.instances == b.instances
    assert a.header == b.header


def test_build_save_load_round_trip(tiny_obs, tmp_path, fake_models):
    scene, obs = tiny_obs
    enc = FakeEncoder()
    mem = Memory.build(obs, enc)
    table = pq.read_table(obs / "observations.parquet")
    n = table.num_rows
    assert len(mem) == n and mem.header.count == n
    # every vector is the encoder's feature of its own crop, unit length, sorted by instance
    np.testing.assert_allclose(mem.vectors, enc.features(list(mem.crop)), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(mem.vectors, axis=1), 1.0, atol=1e-5)
    assert np.all(np.diff(mem.instance_id) >= 0)
    # obs_id ↔ crop ↔ instance as in the observation table
    by_id = dict(zip(table.column("obs_id").to_pylist(), table.to_pylist(), strict=True))
    for oid, iid, crop in zip(mem.obs_id, mem.instance_id, mem.crop, strict=True):
        row = by_id[int(oid)]
        assert row["instance_id"] == iid
        assert crop == str((obs / row["crop"]).resolve()) and os.path.isabs(crop)
    # instance records come from instances.json
    for iid in np.unique(mem.instance_id):
        rec, ins = mem.instances[int(iid)], scene.instances[int(iid)]
        assert rec.category == ins.category and rec.region == ins.region
        np.testing.assert_allclose(rec.centroid, ins.centroid, atol=1e-6)
        np.testing.assert_allclose(rec.bounds_min, ins.bounds_min, atol=1e-6)
        assert rec.n_obs == int((mem.instance_id == iid).sum())

    out = mem.save(tmp_path / "mem")
    assert sorted(p.name for p in out.iterdir()) == [
        "header.json",
        "instances.parquet",
        "observations.parquet",
        "vectors.npy",
    ]
    np.load(out / "vectors.npy", allow_pickle=False)  # no pickle anywhere
    h = json.loads((out / "header.json").read_text())
    assert h["format_version"] == FORMAT_VERSION == 1
    assert h["encoder"] == "fake-pool8" and h["weights_sha256"] == enc.weights_sha256
    assert h["preprocess"] == {
        "resize": 32,
        "crop": 32,
        "mean": [0.485, 0.456, 0.406],
        "std": [0.229, 0.224, 0.225],
    }
    assert h["dim"] == 192 and h["dtype"] == "float32" and h["count"] == n
    assert h["simview_version"] == __version__ and h["created"]
    assert h["sources"][0]["path"] == str(obs) and h["sources"][0]["scene"] == "tiny-home"
    _same(mem, Memory.load(out))
    _same(mem, Memory.load(out, mmap=False))
    # nothing left next to it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mem"]


def test_float16(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    m32 = Memory.build(obs, FakeEncoder())
    m16 = Memory.build(obs, FakeEncoder(), dtype="float16")
    back = Memory.load(m16.save(tmp_path / "m16"))
    assert back.vectors.dtype == np.float16 and back.header.dtype == "float16"
    np.testing.assert_allclose(back.vectors.astype(np.float32), m32.vectors, atol=1e-3)
    with pytest.raises(SimViewError, match="dtype"):
        Memory.build(obs, FakeEncoder(), dtype="int8")


def test_append_keeps_obs_ids_unique(tiny_obs, tmp_path, fake_models):
    scene, obs = tiny_obs
    obs2 = tmp_path / "obs2"
    distinct_copy(obs, obs2)  # same scene, same obs_ids 0..n-1
    enc = FakeEncoder()
    mem = Memory.build(obs, enc)
    both = mem.append(obs2, enc)
    n = len(mem)
    assert len(both) == 2 * n
    assert len(np.unique(both.obs_id)) == 2 * n
    assert [s.obs_id_offset for s in both.header.sources] == [0, n]
    # the first source keeps its obs_ids; the second is shifted by its offset
    for src in (0, 1):
        sel = both.source == src
        np.testing.assert_array_equal(
            both.obs_id[sel], both.source_obs_id[sel] + both.header.sources[src].obs_id_offset
        )
        assert all(c.startswith(str([obs, obs2][src])) for c in both.crop[sel])
    # appending equals building from both at once
    at_once = Memory.build([obs, obs2], enc)
    np.testing.assert_array_equal(at_once.obs_id, both.obs_id)
    np.testing.assert_array_equal(at_once.vectors, both.vectors)
    assert all(r.n_obs == 2 * mem.instances[i].n_obs for i, r in both.instances.items())
    # round trip
    again = Memory.load(both.save(tmp_path / "mem"))
    np.testing.assert_array_equal(again.source_obs_id, both.source_obs_id)


def test_append_refuses_other_encoder_same_dir_other_scene(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    mem = Memory.build(obs, FakeEncoder())
    obs2 = distinct_copy(obs, tmp_path / "obs2")
    with pytest.raises(SimViewError, match="encoder name"):
        mem.append(obs2, FakeEncoder(name="other"))
    with pytest.raises(SimViewError, match="weights"):
        mem.append(obs2, FakeEncoder(seed=1))
    with pytest.raises(SimViewError, match="already registered"):
        mem.append(obs, FakeEncoder())
    meta = json.loads((obs2 / "instances.json").read_text())
    meta["scene"] = "another-home"
    (obs2 / "instances.json").write_text(json.dumps(meta))
    with pytest.raises(SimViewError, match="different scenes"):
        mem.append(obs2, FakeEncoder())


def test_crash_mid_write_keeps_old_memory(tiny_obs, tmp_path, fake_models, monkeypatch):
    _, obs = tiny_obs
    out = tmp_path / "mem"
    old = Memory.build(obs, FakeEncoder())
    old.save(out)
    new = Memory.build(obs, FakeEncoder(), dtype="float16")
    calls = {"n": 0}
    real = files._write_parquet

    def crash(table, path):
        calls["n"] += 1
        if calls["n"] == 2:  # vectors and observations written, instances not
            raise OSError("disk on fire")
        real(table, path)

    monkeypatch.setattr(files, "_write_parquet", crash)
    with pytest.raises(OSError, match="disk on fire"):
        new.save(out)
    assert calls["n"] == 2
    _same(old, Memory.load(out))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mem"]  # temp dir cleaned up


def test_crash_between_renames_is_recovered(tiny_obs, tmp_path, fake_models, monkeypatch):
    _, obs = tiny_obs
    out = tmp_path / "mem"
    old = Memory.build(obs, FakeEncoder())
    old.save(out)
    new = Memory.build(obs, FakeEncoder(), dtype="float16")
    real = os.rename

    def crash(src, dst):
        if Path(src).name.startswith(".mem.tmp-"):
            raise KeyboardInterrupt  # the process dies after renaming the old one away
        real(src, dst)

    monkeypatch.setattr(files.os, "rename", crash)
    with pytest.raises(KeyboardInterrupt):
        new.save(out)
    monkeypatch.setattr(files.os, "rename", real)
    _same(old, Memory.load(out))

    # A hard kill leaves no handler to run: only .mem.old-* is there. load() restores it.
    real(out, tmp_path / ".mem.old-123-abcd")
    (tmp_path / ".mem.tmp-123-abcd").mkdir()  # a half-written temp from the killed run
    _same(old, Memory.load(out))
    assert not list(tmp_path.glob(".mem.old-*"))
    # and a later save replaces it cleanly
    new.save(out)
    assert Memory.load(out).header.dtype == "float16"


def test_newer_format_version_refused(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    out = Memory.build(obs, FakeEncoder()).save(tmp_path / "mem")
    h = json.loads((out / "header.json").read_text())
    h["format_version"] = FORMAT_VERSION + 1
    (out / "header.json").write_text(json.dumps(h))
    with pytest.raises(SimViewError, match="format version 2 is newer"):
        Memory.load(out)


def test_corrupt_memory_refused(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    out = Memory.build(obs, FakeEncoder()).save(tmp_path / "mem")
    np.save(out / "vectors.npy", np.zeros((3, 192), np.float32))
    with pytest.raises(SimViewError, match="corrupt"):
        Memory.load(out)
    with pytest.raises(SimViewError, match="not a memory"):
        Memory.load(tmp_path)


def test_bad_observation_dirs(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    with pytest.raises(SimViewError, match="no observations.parquet"):
        Memory.build(tmp_path, FakeEncoder())
    empty = tmp_path / "empty"
    shutil.copytree(obs, empty)
    t = pq.read_table(empty / "observations.parquet")
    pq.write_table(t.slice(0, 0), empty / "observations.parquet")
    with pytest.raises(SimViewError, match="empty"):
        Memory.build(empty, FakeEncoder())
    gone = tmp_path / "gone"
    shutil.copytree(obs, gone)
    os.remove(gone / t.column("crop")[0].as_py())
    with pytest.raises(SimViewError, match="does not exist"):
        Memory.build(gone, FakeEncoder())
    dup = tmp_path / "dup"
    shutil.copytree(obs, dup)
    ids = np.zeros(t.num_rows, np.int64)
    pq.write_table(t.set_column(0, "obs_id", pa.array(ids)), dup / "observations.parquet")
    with pytest.raises(SimViewError, match="not unique"):
        Memory.build(dup, FakeEncoder())


def test_instance_missing_from_instances_json(tiny_obs, tmp_path, fake_models):
    _, obs = tiny_obs
    d = tmp_path / "o"
    shutil.copytree(obs, d)
    meta = json.loads((d / "instances.json").read_text())
    meta["instances"] = [e for e in meta["instances"] if e["id"] != 2]
    (d / "instances.json").write_text(json.dumps(meta))
    mem = Memory.load(Memory.build(d, FakeEncoder()).save(tmp_path / "m"))
    rec = mem.instances[2]
    assert rec.category == "chair" and rec.centroid is None and rec.n_obs > 0
