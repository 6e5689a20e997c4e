import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from simview.errors import SimViewError
from simview.observe.table import (
    OBS_SCHEMA,
    QUERY_SCHEMA,
    ObservationRecord,
    ObservationTable,
    ObservationWriter,
    QueryTable,
    read_observations,
    read_queries,
    read_table,
    write_table,
)


def rec(i, crop, **kw):
    return ObservationRecord(
        instance_id=10 + i,
        category="chair",
        frame_id=i,
        point_id=-1,
        position=(1.0, 1.31, -2.0),
        rotation=(0.0, 0.0, 0.0, 1.0),
        hfov=79.0,
        width=64,
        height=48,
        bbox=(1, 2, 30, 40),
        mask_area=500,
        truncated=False,
        crop=crop,
        **kw,
    )


def test_writer_round_trip_for_an_importer(tmp_path):
    w = ObservationWriter(tmp_path / "obs")
    for i in range(3):
        rel = w.write_crop(f"img{i}", np.full((38, 38, 3), i + 1, np.uint8))
        assert w.add(rec(i, rel)) == i
    path = w.finish(
        instances={"scene": "x", "scene_dir": None, "instances": []}, summary={"crops": 3}
    )
    t = read_table(tmp_path / "obs", check_crops=True)
    assert t.schema.equals(OBS_SCHEMA) and path.name == "observations.parquet"
    assert t.column("obs_id").to_pylist() == [0, 1, 2]
    assert t.column("instance_id").to_pylist() == [10, 11, 12]
    assert t.slice(1, 1).to_pylist()[0]["crop"] == "crops/img1.png"
    assert json.loads((tmp_path / "obs" / "summary.json").read_text()) == {"crops": 3}
    assert not [p for p in (tmp_path / "obs").iterdir() if p.name.startswith(".")]  # no temp files


def test_query_writer_needs_visibility_and_image(tmp_path):
    w = ObservationWriter(tmp_path / "q", queries=True)
    c = w.write_crop("a", np.ones((8, 8, 3), np.uint8))
    im = w.write_crop("a", np.ones((16, 16, 3), np.uint8), folder="images")
    w.add(rec(0, c, visibility=0.9, image=im))
    w.finish(instances={}, summary={})
    t = read_table(tmp_path / "q")
    assert t.schema.equals(QUERY_SCHEMA) and t.column("visibility").to_pylist() == [
        pytest.approx(0.9)
    ]


def test_a_table_never_names_a_missing_crop(tmp_path):
    w = ObservationWriter(tmp_path / "obs")
    w.add(rec(0, "crops/never-written.png"))
    with pytest.raises(SimViewError, match="missing"):
        w.finish(instances={}, summary={})
    assert not (tmp_path / "obs" / "observations.parquet").exists()


def test_read_table_rejects_foreign_tables(tmp_path):
    write_table(pa.table({"a": [1, 2]}), tmp_path / "observations.parquet")
    with pytest.raises(SimViewError, match="lacks columns"):
        read_table(tmp_path)
    with pytest.raises(SimViewError, match="does not exist"):
        read_table(tmp_path / "nothing.parquet")
    assert pq.read_table(tmp_path / "observations.parquet").num_rows == 2


def _obs_and_queries(tmp_path):
    w = ObservationWriter(tmp_path / "obs")
    w.add(rec(0, w.write_crop("a", np.ones((8, 8, 3), np.uint8))))
    w.finish(instances={}, summary={})
    q = ObservationWriter(tmp_path / "q", queries=True)
    c = q.write_crop("a", np.ones((8, 8, 3), np.uint8))
    im = q.write_crop("a", np.ones((16, 16, 3), np.uint8), folder="images")
    q.add(rec(0, c, visibility=0.5, image=im))
    q.finish(instances={}, summary={})
    return tmp_path / "obs", tmp_path / "q"


def test_typed_readers(tmp_path):
    obs, qdir = _obs_and_queries(tmp_path)
    t = read_observations(obs, check_crops=True)
    assert isinstance(t, ObservationTable) and not isinstance(t, QueryTable)
    assert t.dir == obs and t.path == obs / "observations.parquet" and len(t) == t.num_rows == 1
    assert t.array("instance_id", np.int64).tolist() == [10] and t.values("category") == ["chair"]
    assert t.files() == [obs / "crops" / "a.png"]
    q = read_queries(qdir)
    assert isinstance(q, QueryTable) and q.files("image") == [qdir / "images" / "a.png"]
    assert q.array("visibility").tolist() == [pytest.approx(0.5)]
    # the parquet file itself works too; each reader wants its own table
    assert read_queries(qdir / "queries.parquet").dir == qdir
    with pytest.raises(SimViewError, match="no observations.parquet"):
        read_observations(qdir)
    with pytest.raises(SimViewError, match="no queries.parquet"):
        read_queries(obs)


def test_typed_readers_columns_and_crops(tmp_path):
    obs, _ = _obs_and_queries(tmp_path)
    t = read_observations(obs, columns=("obs_id", "crop"), optional=("category", "nothing"))
    assert t.column_names == ["obs_id", "crop", "category"]
    with pytest.raises(SimViewError, match=r"lacks columns \['nothing'\]"):
        read_observations(obs, columns=("obs_id", "nothing"))
    (obs / "crops" / "a.png").unlink()
    assert len(read_observations(obs)) == 1
    with pytest.raises(SimViewError, match="missing crops: .*a.png does not exist"):
        read_observations(obs, check_crops=True)
