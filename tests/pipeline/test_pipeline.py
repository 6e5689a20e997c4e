"""``run_pipeline``: the streamed memory, the tail-only re-registration, resuming after a kill."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from pipeline_helpers import small_config

from simview.errors import SimViewError
from simview.memory.encoding import build_encoder
from simview.memory.store import Memory
from simview.observe.prune import PruneConfig
from simview.pipeline import read_trunk, run_pipeline, tail_features
from simview.pipeline.trunk import TrunkWriter, frozen_sha256
from simview.train.config import FinetuneConfig

HERE = Path(__file__).parent


@pytest.fixture(scope="module")
def run(room, tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "run"
    return run_pipeline(room, out, small_config())


def _same_memory(a: Memory, b: Memory, atol: float) -> None:
    assert np.array_equal(a.obs_id, b.obs_id)
    assert np.array_equal(a.instance_id, b.instance_id)
    rel = [[str(Path(c).relative_to(Path(c).parents[2])) for c in m.crop] for m in (a, b)]
    assert rel[0] == rel[1]  # explore/crops/NAME.png
    assert a.signature.mismatch(b.signature) is None
    assert a.instances == b.instances
    np.testing.assert_allclose(np.asarray(a.vectors), np.asarray(b.vectors), atol=atol, rtol=0)


def test_streamed_registration_equals_explore_then_register(run):
    streamed = Memory.load(run.memory)
    built = Memory.build(run.out / "explore", build_encoder("effnet-lite0"))
    assert len(built) > 10
    _same_memory(streamed, built, atol=1e-5)


def test_tail_reregistration_equals_full_reregistration(run):
    ckpt = run.out / "finetune" / "simview.pt"
    spec = f"simview:{ckpt}"
    full = Memory.build(run.out / "explore", build_encoder(spec), encoder_spec=spec)
    tail = Memory.load(run.simview_memory)
    assert tail.header.encoder == full.header.encoder
    # float16 trunk: features agree to ~5e-5 (docs/pipeline.md)
    _same_memory(tail, full, atol=5e-4)
    # the fine-tuned memory differs from the pretrained one (the tail did run)
    pre = Memory.load(run.memory)
    assert np.abs(np.asarray(pre.vectors) - np.asarray(tail.vectors)).max() > 1e-3


def test_float32_trunk_gives_the_full_forward(tmp_path):
    enc = build_encoder("effnet-lite0").eval()
    frozen, _ = enc.split("blocks5.2")
    w = TrunkWriter(
        tmp_path / "trunk",
        dtype="float32",
        freeze_until="blocks5.2",
        encoder="effnet-lite0",
        frozen_sha=frozen_sha256(frozen),
    )
    x = torch.randn(6, 3, 224, 224, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        w.add(np.array([5, 3, 9]), frozen(x[:3]).numpy())
        w.add(np.array([0, 1, 2]), frozen(x[3:]).numpy())
        want = enc(x)
    want = (want / want.norm(dim=1, keepdim=True)).numpy()
    info = w.finish()
    assert (info.count, info.shape, info.parts) == (6, (192, 7, 7), 2)
    assert info.nbytes() == 6 * 192 * 49 * 4
    ids, feats = tail_features(enc, info)
    assert ids.tolist() == [5, 3, 9, 0, 1, 2]
    np.testing.assert_allclose(feats, want, atol=1e-5, rtol=0)
    # an encoder whose frozen part moved is refused
    with torch.no_grad():
        next(frozen.parameters()).add_(0.01)
    with pytest.raises(SimViewError, match="differ"):
        tail_features(enc, info)


def test_timings_and_layout(run):
    t = json.loads((run.out / "timings.json").read_text())
    assert set(t["stages"]) == {"explore_register", "finetune", "reregister"}
    e = t["stages"]["explore_register"]
    assert e["embedded"] == e["crops"] > 0 and e["pruned"] == 0
    assert 0 < e["seconds_rendered"] <= e["seconds_explore"] <= e["seconds"]
    assert 0 < t["to_memory"] <= t["to_simview_memory"]
    info = read_trunk(run.out / "trunk")
    assert info.count == e["embedded"] and info.dtype == "float16"
    assert e["trunk_bytes"] == info.nbytes() == info.count * 192 * 49 * 2


def test_other_settings_in_the_same_directory_are_refused(run, room):
    with pytest.raises(SimViewError, match="other settings"):
        run_pipeline(room, run.out, small_config(batch_size=8))


def test_a_directory_of_something_else_is_refused(room, tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SimViewError, match="not empty"):
        run_pipeline(room, tmp_path, small_config())


@pytest.mark.slow
def test_pruning_drops_crops_from_the_memory_only(room, tmp_path):
    out = run_pipeline(room, tmp_path / "p", small_config(prune=PruneConfig(radius=0.6, iou=0.5)))
    e = out.timings["stages"]["explore_register"]
    mem = Memory.load(out.memory)
    assert 0 < e["pruned"] < e["crops"] and len(mem) == e["embedded"]
    assert len(Memory.load(out.simview_memory)) == len(mem)
    full = Memory.build(out.out / "explore", build_encoder("effnet-lite0"))
    assert len(full) == e["crops"]
    rows = np.isin(full.obs_id, mem.obs_id)
    np.testing.assert_allclose(np.asarray(mem.vectors), full.vectors[rows], atol=1e-5, rtol=0)


CHILD = r"""
import os, signal, sys
from pathlib import Path
sys.path.insert(0, {here!r})
from pipeline_helpers import make_room, small_config
import simview.pipeline.run as run
from simview.pipeline.stream import StreamEmbedder

stage = {stage!r}
die = lambda: os.kill(os.getpid(), signal.SIGKILL)
if stage == "explore_register":
    real = StreamEmbedder._embed
    calls = []
    def embed(self, batch):
        real(self, batch)
        calls.append(1)
        if len(calls) == 1:
            die()
    StreamEmbedder._embed = embed
elif stage == "finetune":
    real_ft = run.finetune
    run.finetune = lambda *a, **k: real_ft(*a, **k, on_epoch_end=lambda e: die())
else:
    real_tail = run.tail_features
    def tail(*a):
        real_tail(*a)
        die()
    run.tail_features = tail
run.run_pipeline(make_room(), Path({out!r}), small_config())
"""


@pytest.mark.slow
@pytest.mark.parametrize("stage", ["explore_register", "finetune", "reregister"])
def test_resume_after_a_kill_at_any_stage(run, room, tmp_path, stage):
    out = tmp_path / "run"
    code = CHILD.format(here=str(HERE), stage=stage, out=str(out))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, timeout=600)
    assert p.returncode == -9, p.stderr.decode()[-2000:]
    done = (
        json.loads((out / "timings.json").read_text())["stages"]
        if (out / "timings.json").exists()
        else {}
    )
    order = ["explore_register", "finetune", "reregister"]
    assert list(done) == order[: order.index(stage)]
    res = run_pipeline(room, out, small_config())
    t = res.timings["stages"]
    assert list(t) == order
    for s in order:  # stages done before the kill are kept, the others ran on resuming
        assert t[s] == done[s] if s in done else t[s]["resumed_run"] == bool(done)
    _same_memory(Memory.load(res.memory), Memory.load(run.memory), atol=0)
    tail, ref = Memory.load(res.simview_memory), Memory.load(run.simview_memory)
    # fine-tuning resumes bit-identically, so the features are those of the uninterrupted run
    np.testing.assert_array_equal(np.asarray(tail.vectors), np.asarray(ref.vectors))


def test_from_vectors_refuses_rows_not_in_the_table(run):
    mem = Memory.load(run.memory)
    vec = np.asarray(mem.vectors)[:2]
    obs = run.out / "explore"
    with pytest.raises(SimViewError, match="not unique rows"):
        Memory.from_vectors(obs, mem.signature, vec, obs_ids=np.array([0, 10**6]))
    with pytest.raises(SimViewError, match="not unique rows"):
        Memory.from_vectors(obs, mem.signature, vec, obs_ids=np.array([0, 0]))
    with pytest.raises(SimViewError, match="shape"):
        Memory.from_vectors(obs, mem.signature, vec, obs_ids=np.array([0, 1, 2]))
    # any order of obs_ids gives the same memory
    ids = mem.obs_id[:3]
    a = Memory.from_vectors(obs, mem.signature, np.asarray(mem.vectors)[:3], obs_ids=ids)
    b = Memory.from_vectors(
        obs, mem.signature, np.asarray(mem.vectors)[:3][::-1], obs_ids=ids[::-1]
    )
    np.testing.assert_array_equal(np.asarray(a.vectors), np.asarray(b.vectors))


@pytest.mark.parametrize(
    "kw",
    [
        {"finetune": FinetuneConfig(preset="a")},
        {"trunk_dtype": "int8"},
        {"batch_size": 0},
    ],
)
def test_settings_the_trunk_reuse_cannot_serve_are_refused(kw):
    with pytest.raises(SimViewError):
        small_config(**kw)


def test_a_stage_done_without_its_timing_is_run_again(run, room, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(run.out, out)
    tj = out / "timings.json"
    t = json.loads(tj.read_text())
    del t["stages"]["reregister"]
    tj.write_text(json.dumps(t))
    res = run_pipeline(room, out, small_config())
    assert set(res.timings["stages"]) == {"explore_register", "finetune", "reregister"}
    assert res.timings["stages"]["reregister"]["resumed_run"] is True
    np.testing.assert_array_equal(
        np.asarray(Memory.load(res.simview_memory).vectors),
        np.asarray(Memory.load(run.simview_memory).vectors),
    )
