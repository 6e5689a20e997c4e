import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from simview.eval.cache import StageCache, Timings
from simview.eval.homes import HomeSource
from simview.eval.stages import observation_halves, split

HOME = HomeSource("my home", Path("/h"), None, None, None)


def test_stage_cache_reuses_fresh_outputs_and_reruns_stale_ones(tmp_path):
    said: list[str] = []
    cache = StageCache(tmp_path / "work", Timings(), said.append)
    w = cache.home_dir(HOME)
    assert w == tmp_path / "work" / "my_home" and w.is_dir()
    out, stamp = w / "out.txt", w / "out.stamp.json"
    calls: list[int] = []

    def fn() -> None:
        calls.append(1)
        out.write_text("x")

    assert cache.run(HOME, "demo-stage", {"a": 1}, stamp, [out], fn) is False
    assert json.loads(stamp.read_text())["inputs"] == {"a": 1}
    assert cache.run(HOME, "demo-stage", {"a": 1}, stamp, [out], fn) is True
    assert len(calls) == 1
    assert cache.run(HOME, "demo-stage", {"a": 2}, stamp, [out], fn) is False  # new key
    out.unlink()
    assert cache.run(HOME, "demo-stage", {"a": 2}, stamp, [out], fn) is False  # output gone
    assert len(calls) == 3
    assert [r["cached"] for r in cache.timings.rows] == [False, True, False, False]
    assert any("reusing" in s for s in said)
    doc = cache.timings.to_json([("demo-stage", -1.0), ("other", 1.0)])
    assert doc["over_budget"] == ["demo-stage"] and doc["budget_s"]["other"] == 1.0
    assert len(doc["stages"]) == 4


def test_split_writes_the_train_half_of_each_instance(tmp_path):
    obs = tmp_path / "obs"
    obs.mkdir()
    iid = [1] * 6 + [2] * 4 + [3]
    n = len(iid)
    pq.write_table(
        pa.table(
            {"obs_id": list(range(10, 10 + n)), "instance_id": iid,
             "crop": [f"crops/{k}.png" for k in range(n)]}
        ),
        obs / "observations.parquet",
    )  # fmt: skip
    (obs / "instances.json").write_text("{}")
    (obs / "crops").mkdir()
    for k in range(n):
        (obs / "crops" / f"{k}.png").write_bytes(bytes([k]))
    halves = observation_halves(obs, seed=0)
    train, test = set(halves["train"].tolist()), set(halves["test"].tolist())
    assert not train & test and train | test == set(range(10, 10 + n))
    cache = StageCache(tmp_path / "work", Timings())
    d = split(HOME, cache, 0, obs)
    tab = pq.read_table(d / "observations.parquet").to_pydict()
    assert set(tab["obs_id"]) == train
    # the half's crops are inside its own directory, with the same bytes as the originals
    assert all(not Path(c).is_absolute() and c.startswith("crops/") for c in tab["crop"])
    for c in tab["crop"]:
        assert (d / c).read_bytes() == (obs / c).read_bytes()
    assert (d / "instances.json").is_file()
    # each instance's views are split in halves; a single view goes to train
    assert [tab["instance_id"].count(i) for i in (1, 2, 3)] == [3, 2, 1]
    split(HOME, cache, 0, obs)
    assert cache.timings.rows[-1]["cached"]


def test_ari_row_is_reused_until_its_memory_changes_and_keeps_nan(tmp_path):
    import math
    import os

    from simview.eval.config import AriSettings
    from simview.eval.stages import ari_row

    cache = StageCache(tmp_path / "work", Timings())
    mem, obs = tmp_path / "mem", tmp_path / "obs"
    mem.mkdir()
    obs.mkdir()
    for f in (mem / "header.json", mem / "vectors.npy", obs / "observations.parquet"):
        f.write_bytes(b"x")
    calls = []

    def compute():
        calls.append(1)
        return float("nan"), 0.5

    cfg = AriSettings()
    train, test = ari_row(HOME, cache, cfg, "m (pretrained)", mem, obs, compute)
    assert math.isnan(train) and test == 0.5 and len(calls) == 1
    rows = [f for f in (tmp_path / "work").glob("*/ari/*.json") if ".stamp" not in f.name]
    doc = json.loads(rows[0].read_text())
    assert doc["train"] is None and doc["test"] == 0.5  # NaN stored as null
    again = ari_row(HOME, cache, cfg, "m (pretrained)", mem, obs, compute)
    assert math.isnan(again[0]) and again[1] == 0.5 and len(calls) == 1  # reused
    st = (mem / "vectors.npy").stat()
    os.utime(mem / "vectors.npy", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    ari_row(HOME, cache, cfg, "m (pretrained)", mem, obs, compute)
    assert len(calls) == 2  # the memory changed: measured again
    ari_row(HOME, cache, AriSettings(n_init=3), "m (pretrained)", mem, obs, compute)
    assert len(calls) == 3  # other k-means settings too
