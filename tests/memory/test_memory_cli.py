import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from simview.cli.main import main
from simview.memory.store import FORMAT_VERSION, Memory
from simview.nav.goal import instance_samples
from simview.observe.freespace import FreeSpace
from simview.render import Renderer


def one_crop_per_instance(obs):
    t = pq.read_table(obs / "observations.parquet").to_pylist()
    first = {}
    for r in t:
        first.setdefault(r["instance_id"], r)
    return [(r["instance_id"], obs / r["crop"]) for r in first.values()]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_register_query_end_to_end(tiny_obs, tmp_path, fake_models, capsys):
    scene, obs = tiny_obs
    mem_dir = tmp_path / "mem"
    rc, out, err = run(capsys, "register", obs, "--out", mem_dir)
    assert rc == 0, err
    n = pq.read_table(obs / "observations.parquet").num_rows
    assert f"{n} vectors of 3 instances" in out
    assert fake_models == [("effnet-lite0", None)]  # the default encoder

    crops = one_crop_per_instance(obs)
    rc, out, err = run(capsys, "query", mem_dir, *[c for _, c in crops], "--json", "--top-k", "2")
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == len(crops)
    fs = FreeSpace.load(obs)
    ren = Renderer(scene, shading=False)
    for (iid, crop), line in zip(crops, lines, strict=True):
        a = json.loads(line)
        assert set(a) == {
            "image",
            "instance_id",
            "category",
            "score",
            "position",
            "goal",
            "seconds",
            "found",
            "confidence",
            "calibrated",
            "region",
            "ranking",
        }
        # a crop of the memory's own instance is in this home
        assert a["found"] is True and a["calibrated"] is True and 0 <= a["confidence"] <= 1
        assert a["seconds"] > 0  # per-query latency
        assert a["image"] == str(crop)
        assert a["instance_id"] == iid  # a crop retrieves its own instance
        assert a["category"] == scene.instances[iid].category
        assert a["score"] == pytest.approx(1.0, abs=1e-5)
        np.testing.assert_allclose(a["position"], scene.instances[iid].centroid, atol=1e-6)
        assert len(a["ranking"]) == 2 and a["ranking"][0]["instance_id"] == iid
        assert set(a["ranking"][0]) == {"instance_id", "category", "score", "obs_id", "crop"}
        assert a["ranking"][0]["score"] >= a["ranking"][1]["score"]
        # the goal is a free cell on the floor from which the instance is visible
        gx, gy, gz = a["goal"]
        assert gy == pytest.approx(fs.floor_y) and fs.is_free(gx, gz)
        eye = np.array([gx, fs.floor_y + 1.31, gz])
        pts = instance_samples(scene, iid, 64)
        d = pts - eye
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        hits = ren.cast(np.repeat(eye[None], len(d), 0), d)
        assert (scene.face_instance[hits.face[hits.face >= 0]] == iid).any()

    rc, out, err = run(capsys, "query", mem_dir, crops[0][1], "--no-goal")
    assert rc == 0 and err == ""
    assert f"instance {crops[0][0]} ({scene.instances[crops[0][0]].category})" in out
    assert "goal -" in out and out.count("\n") == 3  # best + the 2 other instances


def test_goal_skipped_when_scene_missing(tiny_obs, tmp_path, fake_models, capsys):
    _, obs = tiny_obs
    mem_dir = tmp_path / "mem"
    assert run(capsys, "register", obs, "--out", mem_dir)[0] == 0
    h = json.loads((mem_dir / "header.json").read_text())
    h["sources"][0]["scene_dir"] = str(tmp_path / "gone")
    (mem_dir / "header.json").write_text(json.dumps(h))
    rc, out, err = run(capsys, "query", mem_dir, one_crop_per_instance(obs)[0][1], "--json")
    assert rc == 0
    assert json.loads(out)["goal"] is None
    assert "not available; goals skipped" in err


def test_register_append_and_refusals(tiny_obs, tmp_path, fake_models, capsys):
    _, obs = tiny_obs
    obs2 = tmp_path / "obs2"
    shutil.copytree(obs, obs2)
    mem_dir = tmp_path / "mem"
    assert run(capsys, "register", obs, "--out", mem_dir, "--dtype", "float16")[0] == 0
    n = Memory.load(mem_dir).header.count
    rc, _, err = run(capsys, "register", obs2, "--out", mem_dir)
    assert rc == 2 and "already holds a memory" in err
    rc, _, err = run(capsys, "register", obs2, "--out", mem_dir, "--append", "--encoder", "other")
    assert rc == 2 and "does not match the memory" in err and "encoder name" in err
    wfile = tmp_path / "w.bin"
    wfile.write_text("7")  # the fake encoder's weights: a different seed
    rc, _, err = run(capsys, "register", obs2, "--out", mem_dir, "--append", "--weights", wfile)
    assert rc == 2 and "weights sha256" in err
    # a byte-identical copy of a registered directory is refused (it would duplicate every vector)
    rc, out, err = run(capsys, "register", obs2, "--out", mem_dir, "--append")
    assert rc == 2 and "holds the same observations as" in err and err.count("\n") == 1
    assert Memory.load(mem_dir).header.count == n
    # a directory with other observations (here: one row fewer) is appended
    t = pq.read_table(obs2 / "observations.parquet")
    pq.write_table(t.slice(0, n - 1), obs2 / "observations.parquet")
    rc, out, err = run(capsys, "register", obs2, "--out", mem_dir, "--append")
    assert rc == 0, err
    mem = Memory.load(mem_dir)
    assert mem.header.count == 2 * n - 1 and mem.header.dtype == "float16"
    assert len(np.unique(mem.obs_id)) == 2 * n - 1
    assert len({s.fingerprint for s in mem.header.sources}) == 2
    rc, out, err = run(capsys, "register", obs, "--out", mem_dir, "--overwrite")
    assert rc == 0 and Memory.load(mem_dir).header.count == n


def test_bad_inputs_one_line_no_output(tiny_obs, tmp_path, fake_models, capsys):
    _, obs = tiny_obs
    mem_dir = tmp_path / "mem"
    assert run(capsys, "register", obs, "--out", mem_dir)[0] == 0
    good = one_crop_per_instance(obs)[0][1]
    txt = tmp_path / "notes.png"
    txt.write_text("not an image")

    def refused(*argv, match):
        rc, out, err = run(capsys, *argv)
        assert rc == 2 and out == ""
        assert err.count("\n") == 1 and match in err, err

    refused("query", mem_dir, good, txt, match="not a readable image")
    refused("query", mem_dir, good, tmp_path / "missing.jpg", match="does not exist")
    refused("query", tmp_path, good, match="not a memory directory")
    refused("query", mem_dir, good, "--weights", tmp_path / "none.pth", match="does not exist")

    empty = tmp_path / "empty"
    shutil.copytree(obs, empty)
    t = pq.read_table(empty / "observations.parquet")
    pq.write_table(t.slice(0, 0), empty / "observations.parquet")
    refused("register", empty, "--out", tmp_path / "m2", match="observation table is empty")
    assert not (tmp_path / "m2").exists()

    h = json.loads((mem_dir / "header.json").read_text())
    h["format_version"] = FORMAT_VERSION + 1
    (mem_dir / "header.json").write_text(json.dumps(h))
    refused("query", mem_dir, good, match="newer than this simview")


@pytest.mark.slow
def test_missing_weights_file_real_models(tiny_obs, tmp_path, capsys):
    pytest.importorskip("simview.models")
    _, obs = tiny_obs
    rc, out, err = run(
        capsys, "register", obs, "--out", tmp_path / "m", "--weights", tmp_path / "nope.pth"
    )
    assert rc == 2 and out == "" and err.count("\n") == 1 and "nope.pth" in err
    assert not (tmp_path / "m").exists()


@pytest.mark.slow
def test_end_to_end_real_effnet(tiny_obs, tmp_path, capsys):
    """register → query with the shipped effnet-lite0 weights: crops find their own instance."""
    pytest.importorskip("simview.models")
    scene, obs = tiny_obs
    mem_dir = tmp_path / "mem"
    rc, out, err = run(capsys, "register", obs, "--out", mem_dir, "--precision", "fp32")
    assert rc == 0, err
    h = json.loads((mem_dir / "header.json").read_text())
    assert h["encoder"] == "effnet-lite0" and h["dim"] == 1280
    assert h["preprocess"]["resize"] == 256 and h["preprocess"]["crop"] == 224
    crops = one_crop_per_instance(obs)
    rc, out, err = run(
        capsys, "query", mem_dir, *[c for _, c in crops], "--json", "--no-goal",
        "--precision", "fp32",
    )  # fmt: skip
    assert rc == 0, err
    for (iid, _), line in zip(crops, out.strip().splitlines(), strict=True):
        a = json.loads(line)
        assert a["instance_id"] == iid and a["score"] == pytest.approx(1.0, abs=1e-4)
