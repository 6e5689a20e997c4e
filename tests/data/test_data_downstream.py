"""What the importers write is what register (memory) and finetune (train) read."""

from pathlib import Path

import pytest
from test_frames import CFG, write_frames
from test_multiview import write_miro, write_objectpi


@pytest.fixture()
def dirs(tmp_path: Path, room_dir: Path, room) -> list[Path]:
    from simview.data.frames import observe_frames
    from simview.data.multiview import import_miro, import_objectpi

    miro = import_miro(write_miro(tmp_path / "MIRO", views=2, instances=2), tmp_path / "m")
    opi = import_objectpi(write_objectpi(tmp_path / "opi"), tmp_path / "p", split="instances")
    fr = observe_frames(write_frames(tmp_path / "fr", room), room_dir, tmp_path / "f", cfg=CFG)
    return [miro / "train", miro / "test", opi / "train", opi / "test", fr]


def test_memory_reads_them(dirs: list[Path]):
    from simview.memory.store import read_observations

    for d in dirs:
        obs = read_observations(d)
        assert len(obs.obs_id) > 0
        assert set(obs.instance_id.tolist()) <= set(obs.instances)


@pytest.mark.slow
def test_finetune_reads_them(dirs: list[Path]):
    from simview.train.data import read_observations

    for d in dirs:
        rows = read_observations(d)
        assert rows and all(r.crop.is_file() for r in rows)
