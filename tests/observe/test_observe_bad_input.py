"""Bad input to the observe stage: paths leaving a table's directory, broken free-space maps,
non-finite settings, and a run killed mid-way (it leaves the old output or none)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from observe_helpers import make_room

from simview.errors import SimViewError
from simview.observe.explore import ExploreConfig, explore
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_free_space
from simview.observe.table import read_observations, read_queries

SMALL = {"width": 160, "height": 120, "workers": 1}


@pytest.fixture(scope="module")
def obs(tmp_path_factory):
    room = make_room()
    fs = compute_free_space(room, FreeSpaceConfig(cell=0.1))
    out = tmp_path_factory.mktemp("obs") / "o"
    explore(room, out, ExploreConfig(spacing=0.6, headings=2, max_points=2, **SMALL), free_space=fs)
    return out


def _with_crop(src: Path, dst: Path, crop: str) -> Path:
    dst.mkdir()
    t = pq.read_table(src / "observations.parquet")
    col = t.column("crop").to_pylist()
    col[0] = crop
    t = t.set_column(t.column_names.index("crop"), "crop", [col])
    pq.write_table(t, dst / "observations.parquet")
    return dst


@pytest.mark.parametrize(
    "crop",
    [
        "../../etc/passwd",
        "/etc/passwd",
        "link/secret.png",
        "crops/leaf.png",
        "crops/../..",
        None,
        "",
    ],
)
def test_table_paths_must_stay_inside_the_directory(obs, tmp_path, crop):
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"x")
    d = _with_crop(obs, tmp_path / "t", crop)
    (d / "link").symlink_to(tmp_path)  # a symlink pointing out of the directory
    (d / "crops").mkdir()
    (d / "crops" / "leaf.png").symlink_to(secret)  # a crop that is a link to a file outside
    with pytest.raises(SimViewError) as e:
        read_observations(d)
    assert "\n" not in str(e.value) and "row 0" in str(e.value)
    assert read_observations(obs).num_rows > 0  # the good table reads


def test_query_image_paths_are_checked_too(tmp_path):
    from simview.observe.table import QUERY_SCHEMA

    d = tmp_path / "q"
    d.mkdir()
    rows = {f.name: [None] for f in QUERY_SCHEMA}
    rows.update(crop=["crops/a.png"], image=["../b.png"])
    pq.write_table(__import__("pyarrow").table(rows, schema=QUERY_SCHEMA), d / "queries.parquet")
    with pytest.raises(SimViewError, match="image path '../b.png' points outside"):
        read_queries(d)


def test_free_space_load_refuses_broken_files(obs, tmp_path):
    good = FreeSpace.load(obs)
    meta = json.loads((obs / "free_space.json").read_text())

    def broken(js=None, npy=None, match=""):
        d = tmp_path / f"fs{len(list(tmp_path.iterdir()))}"
        d.mkdir()
        (d / "free_space.json").write_text(js if js is not None else json.dumps(meta))
        if isinstance(npy, bytes):
            (d / "free_space.npy").write_bytes(npy)
        else:
            np.save(d / "free_space.npy", good.grid if npy is None else npy, allow_pickle=True)
        with pytest.raises(SimViewError, match=match) as e:
            FreeSpace.load(d)
        assert "\n" not in str(e.value)

    broken(js="{not json", match="not valid JSON")
    broken(js="[1, 2]", match="not a JSON object")
    broken(js=json.dumps({k: v for k, v in meta.items() if k != "cell"}), match="lacks")
    broken(js=json.dumps({**meta, "cell": "0.1"}), match="cell must be a number")
    broken(js=json.dumps({**meta, "origin_x": float("inf")}), match="finite")
    broken(js=json.dumps({**meta, "cell": -1}), match="cell must be > 0")
    broken(npy=good.grid[:-1], match="disagree")
    broken(npy=good.grid[0], match="2-D")
    broken(npy=np.array([{"a": 1}], dtype=object), match="not a readable")  # pickle refused
    broken(npy=b"", match="not a readable")


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"spacing": float("inf")}, "--spacing"),
        ({"spacing": float("nan")}, "--spacing"),
        ({"camera_height": float("inf")}, "--camera-height"),
        ({"pitches": (float("nan"),)}, "--pitch"),
        ({"hfov": float("inf")}, "--hfov"),
        ({"width": 100000, "height": 100000}, "over the limit"),
    ],
)
def test_non_finite_settings_are_one_line(kw, match):
    with pytest.raises(SimViewError, match=match) as e:
        ExploreConfig(**kw)
    assert "\n" not in str(e.value)


def test_cli_size_and_spacing_limits(tmp_path, capsys):
    from simview.cli.main import main

    for argv, match in (
        (["explore", "x", "--out", str(tmp_path / "o"), "--spacing", "inf"], "--spacing"),
        (["explore", "x", "--out", str(tmp_path / "o"), "--size", "100000x100000"], "limit"),
    ):
        rc = None
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse refuses a bad --size with exit 2
            rc = e.code
        err = capsys.readouterr().err
        assert rc == 2 and match in err, err
    assert not (tmp_path / "o").exists()


_CHILD = """
import sys, time
sys.path.insert(0, {tests!r})
from observe_helpers import make_room
import importlib
ex = importlib.import_module("simview.observe.explore")
from simview.observe.freespace import FreeSpaceConfig, compute_free_space
real = ex._do_frame
def slow(task):
    time.sleep(0.05)
    return real(task)
ex._do_frame = slow
room = make_room()
fs = compute_free_space(room, FreeSpaceConfig(cell=0.1))
cfg = ex.ExploreConfig(spacing=0.5, headings=6, width=160, height=120, workers=1)
ex.explore(room, {out!r}, cfg, free_space=fs, overwrite={overwrite})
"""


def _kill_mid_run(out: Path, overwrite: bool) -> None:
    code = _CHILD.format(tests=str(Path(__file__).parent), out=str(out), overwrite=overwrite)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    p = subprocess.Popen([sys.executable, "-c", code], env=env)
    deadline = time.time() + 60
    while time.time() < deadline:  # wait until it has written crops into its staging directory
        tmps = list(out.parent.glob(f".{out.name}.tmp-{p.pid}-*"))
        if tmps and len(list((tmps[0] / "crops").glob("*.png"))) >= 3:
            break
        assert p.poll() is None, "the run ended before it could be killed"
        time.sleep(0.02)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()


def test_kill_mid_run_leaves_old_output_or_none_and_a_rerun_works(tmp_path):
    from simview.observe.table import read_table

    out = tmp_path / "o"
    _kill_mid_run(out, overwrite=False)
    assert not out.exists()  # nothing, not a half-written directory
    room = make_room()
    fs = compute_free_space(room, FreeSpaceConfig(cell=0.1))
    small = ExploreConfig(spacing=0.6, headings=2, max_points=2, **SMALL)
    explore(room, out, small, free_space=fs)  # a rerun without --overwrite works
    before = read_table(out, check_crops=True)
    assert not [p for p in tmp_path.iterdir() if p.name != "o"]  # the dead run's temp removed
    _kill_mid_run(out, overwrite=True)
    assert read_table(out, check_crops=True).equals(before)  # the old output is intact
    explore(room, out, small, free_space=fs, overwrite=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]
