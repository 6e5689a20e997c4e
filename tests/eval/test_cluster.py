"""The evaluation on Ray: the same numbers as the sequential run, every stage a task."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from eval_helpers import TINY

from simview.errors import SimViewError
from simview.eval.cluster import check_address
from simview.eval.config import EvalConfig
from simview.eval.run import evaluate

TIMEY = ("latency", "seconds", "_s")


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed when the socket is


@pytest.mark.parametrize("address", ["nohost", "host:", ":6379", "host:99999", "a:b"])
def test_malformed_address_is_refused(address):
    with pytest.raises(SimViewError, match="HOST:PORT"):
        check_address(address)


def test_unreachable_address_is_refused():
    with pytest.raises(SimViewError, match="cannot reach"):
        check_address(f"127.0.0.1:{_closed_port()}")


def _strip(x):
    """results.json without wall-clock numbers (latencies, timings) and report paths."""
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if not any(t in k for t in TIMEY)}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


@pytest.mark.slow
def test_ray_run_equals_the_sequential_run(tmp_path, monkeypatch, tiny_scene_dir):
    ray = pytest.importorskip("ray")
    from simview.eval.cluster import RayRunner, _get, shutdown

    monkeypatch.setenv("SIMVIEW_WEIGHTS", str(tmp_path / "no-weights"))
    cfg = EvalConfig().replace(**TINY)
    seq = evaluate([tiny_scene_dir], tmp_path / "seq", cfg).results
    try:
        runner = RayRunner.connect(None)
        with pytest.raises(SimViewError, match="no node"):
            RayRunner.connect(None, cpus_per_task=10_000)
        par = evaluate([tiny_scene_dir], tmp_path / "ray", cfg, runner=runner).results
        # a task's SimViewError reaches the driver as its one line
        with pytest.raises(SimViewError, match="^--ray 'nohost': expected HOST:PORT"):
            _get(ray, ray.remote(check_address).remote("nohost"))
    finally:
        shutdown()
    assert not ray.is_initialized()
    # every stage was a task; the home pass (same code as the sequential run) reused them all
    assert {n.split(":")[1] for n in runner.submitted} >= {
        "explore", "queries", "split", "register", "finetune", "register-simview", "home",
    }  # fmt: skip
    t = json.loads((tmp_path / "ray" / "timings.json").read_text())
    computed = [s["stage"] for s in t["stages"] if not s["cached"]]
    # the query conditions and the open set run in the driver once every home is done (they
    # need all homes' pools), as in the sequential run; the home pass finds the identical sets
    driver = ("score", "identical-sets", "ari", "figures", "queries-phone", "conditions")
    stage_rows = [s for s in computed if s not in driver]
    # each stage task computed its stage once; the home pass computed none again
    assert len(stage_rows) == len([n for n in runner.submitted if not n.endswith(":home")])
    # the same numbers, and bit-identical memories (fine-tuned model included)
    assert _strip(seq["methods"]) == _strip(par["methods"])
    assert _strip(seq.get("ari")) == _strip(par.get("ari"))
    assert _strip(seq.get("query_conditions")) == _strip(par.get("query_conditions"))
    vecs = sorted((tmp_path / "seq" / "work").glob("*/memory/*/vectors.npy"))
    assert len(vecs) >= 2
    for v in vecs:
        other = tmp_path / "ray" / v.relative_to(tmp_path / "seq")
        assert np.array_equal(np.load(v), np.load(other)), v
