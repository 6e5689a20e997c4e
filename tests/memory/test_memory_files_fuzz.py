"""Property tests over a memory directory's files: any damage loads or raises SimViewError."""

import json
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from memory_helpers import make_memory, unit_rows

from simview.errors import SimViewError
from simview.memory.store import Memory

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**40), 2**40) | st.floats() | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=6,
)

SETTINGS = settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def good_memory(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz-memory")
    m = make_memory(unit_rows(np.random.default_rng(0), 6, 4), np.array([1, 1, 2, 2, 3, 3]))
    m.crop[:] = [f"/nowhere/crops/{k}.png" for k in range(len(m.crop))]
    m.save(root / "mem")
    Memory.load(root / "mem")  # the undamaged memory loads
    return root / "mem"


def _load_or_refuse(d) -> None:
    try:
        Memory.load(d)
    except SimViewError as e:
        assert "\n" not in str(e)


def _header_paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _header_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _header_paths(v, (*prefix, i))


@SETTINGS
@given(data=st.data())
def test_damaged_header_loads_or_is_refused(good_memory, tmp_path, data):
    d = tmp_path / "m"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(good_memory, d)
    header = json.loads((d / "header.json").read_text())
    paths = [p for p in _header_paths(header) if p]
    path = data.draw(st.sampled_from(paths))
    node = header
    for k in path[:-1]:
        node = node[k]
    if data.draw(st.booleans()) and isinstance(node, dict):
        del node[path[-1]]
    else:
        node[path[-1]] = data.draw(json_values)
    (d / "header.json").write_text(json.dumps(header))
    _load_or_refuse(d)


@SETTINGS
@given(
    name=st.sampled_from(
        ["header.json", "vectors.npy", "observations.parquet", "instances.parquet"]
    ),
    cut=st.floats(0, 1),
    flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), max_size=4),
)
# found by this test: a flipped byte in a column name (pyarrow raised UnicodeDecodeError)
@example(name="observations.parquet", cut=1.0, flips=[(0.375, 128)])
def test_damaged_bytes_load_or_are_refused(good_memory, tmp_path, name, cut, flips):
    d = tmp_path / "m"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(good_memory, d)
    raw = bytearray((d / name).read_bytes())
    for where, byte in flips:
        raw[int(where * (len(raw) - 1))] = byte
    (d / name).write_bytes(bytes(raw[: int(cut * len(raw))] if cut < 0.5 else raw))
    _load_or_refuse(d)
