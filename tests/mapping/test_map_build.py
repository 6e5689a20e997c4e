"""The built map in the HM3D layout: round trip, and what it refuses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rooms import record, room

from simview.errors import SimViewError
from simview.mapping.build import MAP_JSON, MapConfig, build_map
from simview.mapping.fusion import FusionConfig
from simview.scene.hm3d_io import load_scene

CFG = MapConfig(fusion=FusionConfig(voxel=0.05, keyframe_distance=0), name="built")


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> Path:
    gt = room([((0.0, 0.3, 0.0), (0.6, 0.6, 0.6), (200, 40, 40))])
    return record(gt, tmp_path_factory.mktemp("one") / "frames", spacing=1.5, headings=6)


def test_round_trip_built_map_to_hm3d_layout(frames: Path, tmp_path: Path) -> None:
    res = build_map(frames, tmp_path / "map", CFG)
    names = sorted(p.name for p in (tmp_path / "map").iterdir())
    assert names == sorted(["built.glb", "built.semantic.glb", "built.semantic.txt", MAP_JSON])
    back = load_scene(tmp_path / "map")
    s = res.scene
    assert back.name == "built"
    assert len(back.faces) == len(s.faces)
    assert {i: x.category for i, x in back.instances.items()} == {
        i: x.category for i, x in s.instances.items()
    }
    # each instance keeps its faces (same triangles, same areas)
    for iid in s.instances:
        area_s = _area(s.vertices, s.faces[s.face_instance == iid])
        area_b = _area(back.vertices, back.faces[back.face_instance == iid])
        assert area_b == pytest.approx(area_s, rel=1e-4)
    assert set(x.category for x in back.instances.values()) <= {
        "floor",
        "wall",
        "ceiling",
        "object",
    }
    doc = json.loads((tmp_path / "map" / MAP_JSON).read_text())
    assert doc["triangles"] == len(s.faces) and doc["frames_fused"] == doc["frames"]


def _area(v: np.ndarray, f: np.ndarray) -> float:
    t = v[f].astype(np.float64)
    return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())


@pytest.mark.slow
def test_refuses_a_non_empty_output_and_a_map_without_objects(frames: Path, tmp_path: Path) -> None:
    out = tmp_path / "map"
    out.mkdir()
    (out / "something").write_text("x")
    with pytest.raises(SimViewError, match="not empty"):
        build_map(frames, out, CFG)
    empty = record(room([]), tmp_path / "empty", spacing=1.5, headings=6)
    with pytest.raises(SimViewError, match="no object"):
        build_map(empty, tmp_path / "map2", CFG)
    assert not (tmp_path / "map2").exists() or not any((tmp_path / "map2").iterdir())
