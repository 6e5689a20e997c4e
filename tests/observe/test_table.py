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
    ObservationWriter,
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
