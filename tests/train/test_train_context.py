"""Fine-tuning with context crops: extra crops labelled with their instance (train.data)."""

import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from simview.errors import SimViewError
from simview.train import FinetuneConfig, finetune
from simview.train.data import load_crops, read_observations, with_context


def _add_context(obs_dir):
    """Give every row a context crop (the crop flipped and darkened) and a factor."""
    t = pq.read_table(obs_dir / "observations.parquet")
    (obs_dir / "context").mkdir()
    rels = []
    for rel in t.column("crop").to_pylist():
        a = np.asarray(Image.open(obs_dir / rel))[::-1] // 2
        out = "context/" + rel.split("/")[-1]
        Image.fromarray(np.ascontiguousarray(a)).save(obs_dir / out)
        rels.append(out)
    t = t.append_column("context", pa.array(rels, pa.string()))
    t = t.append_column("context_factor", pa.array([2.0] * len(rels), pa.float32()))
    pq.write_table(t, obs_dir / "observations.parquet")
    return obs_dir


def test_context_rows_keep_labels(obs_dir):
    rows = with_context(read_observations(_add_context(obs_dir)), obs_dir)
    assert len(rows) == 48
    first, extra = rows[:24], rows[24:]
    assert [r.instance_id for r in extra] == [r.instance_id for r in first]
    assert all(e.crop == f.context for e, f in zip(extra, first, strict=True))
    crops = load_crops(rows, 16)
    assert crops.labels[:24].tolist() == crops.labels[24:].tolist()


def test_without_context_crops_is_refused(obs_dir):
    with pytest.raises(SimViewError, match="no context crops"):
        with_context(read_observations(obs_dir), obs_dir)


def test_finetune_with_context_trains_on_both(encoder_cls, obs_dir, tmp_path):
    _add_context(obs_dir)
    cfg = FinetuneConfig(
        encoder="tiny", epochs=1, batch_size=8, lr=0.05, seed=0, device="cpu", context=True
    )
    finetune(obs_dir, cfg, tmp_path / "run", encoder=encoder_cls())
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["crops"] == 48 and summary["config"]["context"] is True
    # the paper's setting: the config has no context key (old runs keep their keys)
    plain = FinetuneConfig(encoder="tiny")
    assert "context" not in plain.to_dict()
    assert FinetuneConfig.from_dict(plain.to_dict()) == plain
    assert FinetuneConfig.from_dict(cfg.to_dict()) == cfg
    shutil.rmtree(obs_dir / "context")
    with pytest.raises(SimViewError):
        finetune(obs_dir, cfg, tmp_path / "run2", encoder=encoder_cls())
