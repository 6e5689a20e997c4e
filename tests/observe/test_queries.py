import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from observe_helpers import make_room
from PIL import Image

from simview.observe.crops import CropConfig, crop_square, square_box
from simview.observe.explore import exploration_points
from simview.observe.freespace import compute_free_space
from simview.observe.queries import (
    QueryConfig,
    make_queries,
    object_centre,
    query_renderer,
    query_seed,
)
from simview.observe.table import QUERY_SCHEMA, read_table
from simview.render import Camera, Pose
from simview.scene.builder import MeshBuilder
from simview.scene.types import Material

CROPS = CropConfig(min_area=100, min_side=10)


def room_with_hidden_plant():
    """The test room plus a plant shut in a closed cabinet and a bed behind a low partition."""
    base = make_room()
    b = MeshBuilder("room+cabinet")
    grey = b.add_material(Material(np.array([150, 150, 150], np.uint8)))
    green = b.add_material(Material(np.array([30, 170, 30], np.uint8)))
    for iid, ins in sorted(base.instances.items()):
        b.add_instance(ins.category, ins.region, instance_id=iid)
        sel = base.face_instance == iid
        f = base.faces[sel]
        used, inv = np.unique(f.ravel(), return_inverse=True)
        b.add_triangles(base.vertices[used], inv.reshape(-1, 3), base.uvs[used], iid, grey)
    cab = b.add_instance("cabinet")
    b.add_box((-2.5, 0.5, -1.5), (0.6, 1.0, 0.6), cab, grey)
    hidden = b.add_instance("plant")
    b.add_cylinder((-2.5, 0.4, -1.5), 0.15, 0.6, hidden, green)
    bed = b.add_instance("bed")
    b.add_box((0.5, 0.25, 1.5), (1.0, 0.5, 0.8), bed, green)
    part = b.add_instance("partition")
    b.add_box((0.5, 0.3, 0.95), (1.4, 0.6, 0.06), part, grey)  # hides the bed from most of the room
    return b.build(), hidden


@pytest.fixture(scope="module")
def scene_and_hidden():
    return room_with_hidden_plant()


@pytest.fixture(scope="module")
def qrun(scene_and_hidden, tmp_path_factory):
    scene, _ = scene_and_hidden
    out = tmp_path_factory.mktemp("q")
    cfg = QueryConfig(per_instance=3, size=128, max_attempts=60, workers=1, crops=CROPS)
    summary = make_queries(scene, out, cfg)
    return scene, out, cfg, summary


def _alone_count(scene, iid, cam, pose):
    """Object pixels with only its triangles in the scene (straight Embree, no Renderer)."""
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh

    emb = rtcs.EmbreeScene()
    tri = scene.vertices[scene.faces[scene.face_instance == iid]].astype(np.float32)
    TriangleMesh(emb, tri)
    from simview.render.camera import quat_to_matrix

    d = cam.ray_directions().reshape(-1, 3) @ quat_to_matrix(pose.rotation).T
    o = np.repeat(np.asarray(pose.position, np.float32)[None], len(d), 0)
    return int((emb.run(o, d.astype(np.float32)) >= 0).sum())


def test_every_query_satisfies_every_constraint(qrun):
    scene, out, cfg, summary = qrun
    t = read_table(out, check_crops=True)
    assert pq.read_schema(out / "queries.parquet").equals(QUERY_SCHEMA)
    assert t.num_rows > 0
    fs = compute_free_space(scene)
    pts = exploration_points(fs, cfg.spacing)
    full = query_renderer(scene, cfg)
    cats = set(t.column("category").to_pylist())
    assert cats <= set(cfg.categories)
    for row in t.to_pylist():
        iid = row["instance_id"]
        assert 60 <= row["hfov"] <= 120
        assert row["width"] == row["height"] == 128
        assert 0.8 - 1e-5 <= row["pos_y"] - fs.floor_y <= 1.5 + 1e-5
        c = object_centre(scene, iid)
        horiz = math.hypot(row["pos_x"] - c[0], row["pos_z"] - c[2])
        assert 0.5 - 1e-5 <= horiz <= 2.4 + 1e-5
        assert fs.is_free(row["pos_x"], row["pos_z"])
        assert np.hypot(pts[:, 0] - row["pos_x"], pts[:, 1] - row["pos_z"]).min() >= 0.05
        # looks at the centre up to the yaw / pitch offset
        pose = Pose(
            (row["pos_x"], row["pos_y"], row["pos_z"]), (row["qx"], row["qy"], row["qz"], row["qw"])
        )
        f = pose.forward
        v = c - np.asarray(pose.position)
        yaw_f, yaw_v = math.atan2(-f[0], -f[2]), math.atan2(-v[0], -v[2])
        dyaw = math.degrees((yaw_f - yaw_v + math.pi) % (2 * math.pi) - math.pi)
        dpitch = math.degrees(
            math.atan2(f[1], math.hypot(f[0], f[2])) - math.atan2(v[1], math.hypot(v[0], v[2]))
        )
        assert abs(dyaw) <= cfg.offset_deg + 1e-3 and abs(dpitch) <= cfg.offset_deg + 1e-3
        # visibility recomputed independently; mask area and crop as for observations
        cam = Camera(128, 128, row["hfov"])
        k = int(Path(row["image"]).stem.split("_")[1])
        fr = full.render(cam, pose, seed=query_seed(cfg, iid, k))
        n_full = int((fr.instance == iid).sum())
        vis = n_full / _alone_count(scene, iid, cam, pose)
        assert vis >= 0.7 and abs(vis - row["visibility"]) < 1e-5
        assert row["mask_area"] == n_full >= CROPS.min_area
        box = (row["x0"], row["y0"], row["x1"], row["y1"])
        assert min(box[2] - box[0], box[3] - box[1]) >= CROPS.min_side
        img = np.asarray(Image.open(out / row["image"]).convert("RGB"))
        assert img.shape == (128, 128, 3) and np.abs(img.astype(int) - fr.rgb).max() <= 1
        crop = np.asarray(Image.open(out / row["crop"]).convert("RGB"))
        assert np.array_equal(crop, crop_square(img, square_box(box)))


def test_hidden_instance_is_listed_with_its_count(qrun, scene_and_hidden):
    scene, out, cfg, summary = qrun
    _, hidden = scene_and_hidden
    s = json.loads((out / "summary.json").read_text())
    short = {d["instance_id"]: d["got"] for d in s["shortfall"]}
    assert short.get(hidden) == 0
    assert s["rejected"]["occluded"] > 0  # the bed behind its partition
    t = read_table(out)
    counts = {int(k): v for k, v in s["queries_per_instance"].items()}
    ids = t.column("instance_id").to_pylist()
    for iid in scene.ids_of(list(cfg.categories)):
        assert counts[iid] == ids.count(iid) <= cfg.per_instance
        assert (iid in short) == (counts[iid] < cfg.per_instance)
    assert t.column("query_id").to_pylist() == list(range(t.num_rows))


def test_same_seed_same_table(room, tmp_path):
    cfg = dict(per_instance=2, size=96, max_attempts=40, crops=CropConfig(min_area=60, min_side=8))
    tabs = []
    for k, (seed, workers) in enumerate(((5, 1), (5, 2), (6, 1))):
        make_queries(room, tmp_path / str(k), QueryConfig(seed=seed, workers=workers, **cfg))
        tabs.append(pq.read_table(tmp_path / str(k) / "queries.parquet"))
    assert tabs[0].equals(tabs[1])
    assert not tabs[0].equals(tabs[2])
