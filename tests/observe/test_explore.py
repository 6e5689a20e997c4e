import importlib
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from simview.errors import SimViewError
from simview.observe.crops import CropConfig, crop_square, square_box
from simview.observe.explore import (
    ExploreConfig,
    exploration_points,
    explore,
    explore_renderer,
    frame_seed,
    frame_tasks,
)
from simview.observe.freespace import FreeSpace, compute_free_space
from simview.observe.table import OBS_SCHEMA, read_table
from simview.render import Camera, Pose

explore_mod = importlib.import_module("simview.observe.explore")

SMALL = dict(width=160, height=120, crops=CropConfig(min_area=60, min_side=8))


@pytest.fixture(scope="module")
def fs(room):
    return compute_free_space(room)


@pytest.fixture(scope="module")
def run(room, fs, tmp_path_factory):
    out = tmp_path_factory.mktemp("obs")
    cfg = ExploreConfig(spacing=0.6, headings=6, workers=1, **SMALL)
    res = explore(room, out, cfg, free_space=fs)
    return out, res, cfg


@pytest.mark.parametrize("spacing", [0.3, 0.45, 0.7])
def test_points_lie_on_a_lattice_and_cover_every_free_node(fs, spacing):
    pts = exploration_points(fs, spacing)
    assert len(pts) > 0 and fs.is_free(pts[:, 0], pts[:, 1]).all()
    # every pairwise offset is a whole number of spacings on both axes
    off = (pts - pts[0]) / spacing
    assert np.allclose(off, np.round(off), atol=1e-6)
    # nearest neighbours are exactly one spacing apart
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert math.isclose(d.min(), spacing, rel_tol=1e-9)
    # brute force: all free nodes of the same lattice within the region's box are included
    x0, z0 = pts[0]
    cells = fs.free_cells_world()
    ii = np.arange(
        math.floor((cells[:, 0].min() - x0) / spacing) - 1,
        math.ceil((cells[:, 0].max() - x0) / spacing) + 2,
    )
    jj = np.arange(
        math.floor((cells[:, 1].min() - z0) / spacing) - 1,
        math.ceil((cells[:, 1].max() - z0) / spacing) + 2,
    )
    gz, gx = np.meshgrid(z0 + jj * spacing, x0 + ii * spacing, indexing="ij")
    nodes = np.stack([gx.ravel(), gz.ravel()], 1)
    nodes = nodes[fs.is_free(nodes[:, 0], nodes[:, 1])]
    assert len(nodes) == len(pts)
    # row-major order: z ascending, then x
    order = np.lexsort((pts[:, 0], pts[:, 1]))
    assert (order == np.arange(len(pts))).all()


def test_bad_spacing_is_a_clear_error(fs):
    for s in (0.0, -0.3):
        with pytest.raises(SimViewError, match="spacing"):
            ExploreConfig(spacing=s)
        with pytest.raises(SimViewError, match="spacing"):
            exploration_points(fs, s)


def test_frame_poses(fs):
    cfg = ExploreConfig(headings=4, pitches=(0.0, -20.0))
    pts = exploration_points(fs, 0.3)
    tasks = frame_tasks(pts, [0, 5], fs.floor_y, cfg)
    assert [t.frame_id for t in tasks] == list(range(16))
    assert [t.point_id for t in tasks] == [0] * 8 + [5] * 8
    for t in tasks:
        assert math.isclose(t.pose.position[1], fs.floor_y + 1.31)
    f = tasks[2].pose.forward  # heading 1 (90°), pitch 0 → looks along -x
    assert np.allclose(f, [-1, 0, 0], atol=1e-9)
    f = tasks[1].pose.forward  # heading 0, pitch -20 → down along -z
    assert np.allclose(f, [0, -math.sin(math.radians(20)), -math.cos(math.radians(20))], atol=1e-9)


def test_every_instance_seen_from_at_least_two_points(run, room):
    out, res, _ = run
    t = read_table(out)
    for iid in room.ids_of(["chair", "couch", "plant", "tv"]):
        pts = set(
            np.asarray(t.column("point_id"))[np.asarray(t.column("instance_id")) == iid].tolist()
        )
        assert len(pts) >= 2, iid
    cats = set(t.column("category").to_pylist())
    assert not cats & {"wall", "floor", "ceiling", "door", "unknown"}


def test_directory_layout_and_table_schema(run, room):
    out, res, cfg = run
    assert pq.read_schema(out / "observations.parquet").equals(OBS_SCHEMA)
    for f in (
        "free_space.npy",
        "free_space.json",
        "free_space.png",
        "instances.json",
        "summary.json",
    ):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    t = read_table(out, check_crops=True)
    assert s["crops"] == t.num_rows == res.crops
    assert s["frames"] == res.frames == res.points * 6
    assert sum(s["crops_per_category"].values()) == t.num_rows
    assert s["instances_seen"] == len(set(t.column("instance_id").to_pylist()))
    assert s["frames_per_s"] > 0 and s["seconds"] > 0 and "config" in s
    inst = json.loads((out / "instances.json").read_text())
    assert {i["id"] for i in inst["instances"]} == set(room.instances)
    assert list(t.column("obs_id").to_pylist()) == list(range(t.num_rows))


def test_crops_are_the_square_box_of_the_mask_in_a_re_rendered_frame(run, room):
    out, _, cfg = run
    rows = read_table(out).to_pylist()
    r = explore_renderer(room, cfg)
    cam = Camera(cfg.width, cfg.height, cfg.hfov)
    rng = np.random.default_rng(0)
    for row in rng.choice(rows, size=8, replace=False):
        pose = Pose(
            (row["pos_x"], row["pos_y"], row["pos_z"]), (row["qx"], row["qy"], row["qz"], row["qw"])
        )
        fr = r.render(cam, pose, seed=frame_seed(cfg, row["frame_id"]))
        mask = fr.instance == row["instance_id"]
        ys, xs = np.nonzero(mask)
        assert (row["x0"], row["y0"], row["x1"], row["y1"]) == (
            xs.min(),
            ys.min(),
            xs.max() + 1,
            ys.max() + 1,
        )
        assert row["mask_area"] == mask.sum()
        box = (row["x0"], row["y0"], row["x1"], row["y1"])
        crop = np.asarray(Image.open(out / row["crop"]).convert("RGB"))
        assert crop.shape[0] == crop.shape[1] == max(box[2] - box[0], box[3] - box[1])
        assert np.abs(crop.astype(int) - crop_square(fr.rgb, square_box(box))).max() <= 1
        w, h = cfg.width, cfg.height
        assert row["truncated"] == (box[0] == 0 or box[1] == 0 or box[2] == w or box[3] == h)


def test_same_seed_same_table_whatever_the_workers(room, fs, tmp_path):
    tables = []
    for k, workers in enumerate((1, 2, 1)):
        cfg = ExploreConfig(
            spacing=0.3, headings=4, max_points=6, seed=3 if k < 2 else 4, workers=workers, **SMALL
        )
        explore(room, tmp_path / f"o{k}", cfg, free_space=fs)
        tables.append(pq.read_table(tmp_path / f"o{k}" / "observations.parquet"))
    assert tables[0].equals(tables[1])
    assert not tables[0].equals(tables[2])


@pytest.mark.parametrize("workers", [1, 2])
def test_on_frame_gets_each_crops_pixels_and_on_rendered_fires_once(room, fs, tmp_path, workers):
    seen: list[tuple[Path, str, np.ndarray]] = []
    rendered: list[int] = []
    cfg = ExploreConfig(spacing=0.3, headings=4, max_points=6, workers=workers, **SMALL)
    res = explore(
        room,
        tmp_path / "o",
        cfg,
        free_space=fs,
        on_frame=lambda where, recs, px: seen.extend(
            (where, r.crop, a) for r, a in zip(recs, px, strict=True)
        ),
        on_rendered=lambda: rendered.append(len(seen)),
    )
    assert rendered and len(rendered) == 1 and len(seen) == res.crops > 0
    for _, rel, pixels in seen:
        np.testing.assert_array_equal(pixels, np.asarray(Image.open(res.out_dir / rel)))


def test_refuses_non_empty_or_unusable_out(room, fs, tmp_path, run):
    out, _, _ = run
    cfg = ExploreConfig(spacing=0.6, headings=2, max_points=2, workers=1, **SMALL)
    with pytest.raises(SimViewError, match="not empty"):
        explore(room, out, cfg, free_space=fs)
    (tmp_path / "file").write_text("x")
    with pytest.raises(SimViewError, match="not a directory"):
        explore(room, tmp_path / "file", cfg, free_space=fs)
    with pytest.raises(SimViewError, match="cannot write"):
        explore(room, tmp_path / "file" / "sub", cfg, free_space=fs)
    with pytest.raises(SimViewError, match="empty"):
        explore(room, "", cfg, free_space=fs)
    # --overwrite replaces a previous run
    o = tmp_path / "again"
    explore(room, o, cfg, free_space=fs)
    n = read_table(o).num_rows
    explore(room, o, cfg, free_space=fs, overwrite=True)
    assert read_table(o, check_crops=True).num_rows == n


def test_interrupted_run_leaves_old_output_or_nothing(room, fs, tmp_path, monkeypatch):
    calls = {"n": 0}
    real = explore_mod._do_frame

    def flaky(task):
        calls["n"] += 1
        if calls["n"] > 30:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(explore_mod, "_do_frame", flaky)
    cfg = ExploreConfig(spacing=0.6, headings=6, workers=1, **SMALL)
    with pytest.raises(KeyboardInterrupt):
        explore(room, tmp_path / "o", cfg, free_space=fs)
    assert calls["n"] > 30  # it had written crops when interrupted
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no output, no temporary, no lock
    # an interrupted --overwrite keeps the old output whole
    monkeypatch.setattr(explore_mod, "_do_frame", real)
    small = ExploreConfig(spacing=0.6, headings=2, max_points=2, workers=1, **SMALL)
    explore(room, tmp_path / "o", small, free_space=fs)
    before = read_table(tmp_path / "o", check_crops=True)
    calls["n"] = 0
    monkeypatch.setattr(explore_mod, "_do_frame", flaky)
    with pytest.raises(KeyboardInterrupt):
        explore(room, tmp_path / "o", cfg, free_space=fs, overwrite=True)
    assert read_table(tmp_path / "o", check_crops=True).equals(before)
    assert [p.name for p in tmp_path.iterdir()] == ["o"]


def test_no_crop_at_all_is_an_error(room, fs, tmp_path):
    cfg = ExploreConfig(spacing=0.6, headings=2, max_points=2, workers=1, width=160, height=120)
    with pytest.raises(SimViewError, match="no crop"):
        explore(
            room,
            tmp_path / "o",
            ExploreConfig(**{**cfg.__dict__, "crops": CropConfig(min_area=10**6)}),
            free_space=fs,
        )
    assert not (Path(tmp_path) / "o" / "observations.parquet").exists()


def _ring(width_cells: int = 5) -> FreeSpace:
    """A 4 x 4 m free square with a 3 x 3 m block in its middle: a strip around it."""
    n = 80  # 0.05 m cells
    grid = np.ones((n, n), bool)
    grid[width_cells : n - width_cells, width_cells : n - width_cells] = False
    return FreeSpace(grid, 0.0, 0.0, 0.05, 0.0)


def _farthest(fs: FreeSpace, pts: np.ndarray) -> float:
    cells = fs.free_cells_world()
    return float(np.min(np.hypot(*(cells[:, None, :] - pts[None]).transpose(2, 0, 1)), 1).max())


def test_fill_points_cover_the_strip_the_lattice_misses():
    fs, spacing = _ring(), 1.0
    lattice = exploration_points(fs, spacing)
    filled = exploration_points(fs, spacing, fill=True)
    r = spacing
    assert _farthest(fs, lattice) > 1.4 * r  # the lattice leaves much of the strip far away
    assert len(filled) > len(lattice) and _farthest(fs, filled) <= r + 1e-9
    # lattice points first, unchanged; fill points on free cell centres, none twice
    assert np.array_equal(filled[: len(lattice)], lattice)
    added = filled[len(lattice) :]
    assert fs.is_free(added[:, 0], added[:, 1]).all()
    on_centre = (added / fs.cell - 0.5) % 1.0
    assert np.allclose(np.minimum(on_centre, 1 - on_centre), 0, atol=1e-6)
    assert len(np.unique(added, axis=0)) == len(added)
    assert np.array_equal(exploration_points(fs, spacing, fill=True), filled)  # deterministic


def test_fill_adds_nothing_where_the_lattice_covers_the_free_space():
    fs = FreeSpace(np.ones((60, 60), bool), 0.0, 0.0, 0.05, 0.0)  # 3 x 3 m, all free
    for spacing in (0.45, 0.7, 0.8):  # the lattice centred, margins under a spacing
        lattice = exploration_points(fs, spacing)
        assert np.array_equal(exploration_points(fs, spacing, fill=True), lattice)


def test_fill_points_with_no_lattice_point_at_all():
    fs = _ring(width_cells=3)  # a 0.15 m strip: no lattice point of 1.7 m falls in it
    assert len(exploration_points(fs, 1.7)) == 0
    filled = exploration_points(fs, 1.7, fill=True)
    assert len(filled) > 0 and _farthest(fs, filled) <= 1.7 + 1e-9


def test_explore_with_fill_visits_the_fill_points_and_records_it(room, fs, tmp_path):
    lattice = exploration_points(fs, 1.2)
    filled = exploration_points(fs, 1.2, fill=True)
    assert len(filled) > len(lattice)
    cfg = ExploreConfig(spacing=1.2, headings=2, workers=1, fill=True, **SMALL)
    res = explore(room, tmp_path / "o", cfg, free_space=fs)
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["config"]["fill"] is True and s["points"] == len(filled)
    assert res.frames == 2 * len(filled)
    # the query generator keeps goal images away from the fill points too
    from simview.observe.queries import exploration_points_for

    pts, src = exploration_points_for(fs, tmp_path / "o", 1.2)
    near = np.min(np.hypot(*(filled[:, None, :] - pts[None]).transpose(2, 0, 1)), 1)
    assert near.max() < 1e-9 and "with fill points" in src
