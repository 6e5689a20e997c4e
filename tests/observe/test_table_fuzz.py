"""Property tests over the observation table reader: any table reads or raises SimViewError."""

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simview.errors import SimViewError
from simview.observe.table import OBS_SCHEMA, QUERY_SCHEMA, read_observations, read_queries

SETTINGS = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

cells = st.one_of(
    st.none(),
    st.integers(-(2**31), 2**31 - 1),
    st.floats(),
    st.booleans(),
    st.sampled_from(["crops/a.png", "../../etc/passwd", "/etc/passwd", "", "crops/../../x.png"]),
    st.text(max_size=6),
)


@st.composite
def tables(draw, schema):
    names = draw(st.lists(st.sampled_from(schema.names + ["extra"]), unique=True, max_size=12))
    if draw(st.booleans()):
        names = list(dict.fromkeys(schema.names + names))  # every column, some damaged
    n = draw(st.integers(0, 4))
    cols = {}
    for name in names:
        values = draw(st.lists(cells, min_size=n, max_size=n))
        kinds = {type(v) for v in values if v is not None}
        if len(kinds) > 1:  # one type per column, as any real writer gives
            values = [str(v) if v is not None else None for v in values]
        cols[name] = pa.array(values)
    return pa.table(cols) if cols else pa.table({"x": pa.array([], pa.int32())})


@pytest.mark.parametrize("kind", ["observations", "queries"])
@SETTINGS
@given(data=st.data())
def test_any_table_reads_or_is_refused(tmp_path, kind, data):
    schema = OBS_SCHEMA if kind == "observations" else QUERY_SCHEMA
    d = tmp_path / kind
    d.mkdir(exist_ok=True)
    (d / "crops").mkdir(exist_ok=True)
    (d / "crops" / "a.png").write_bytes(b"png")
    pq.write_table(data.draw(tables(schema)), d / f"{kind}.parquet")
    reader = read_observations if kind == "observations" else read_queries
    try:
        t = reader(d, check_crops=True)
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    # what reads is safe to open: every path inside the directory
    for name in ("crop", "image"):
        if name in t.column_names:
            for p in t.files(name):
                assert p.resolve().is_relative_to(d.resolve())


@SETTINGS
@given(raw=st.binary(max_size=200))
def test_garbage_bytes_are_refused(tmp_path, raw):
    (tmp_path / "observations.parquet").write_bytes(raw)
    with pytest.raises(SimViewError):
        read_observations(tmp_path)
