"""InstanceImageNav episode files (habitat InstanceImageNav-v1 layout) → query directory."""

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

from simview.data.iin import map_category, queries_from_iin, read_iin_goals
from simview.errors import SimViewError
from simview.observe.crops import crop_square, square_box
from simview.observe.table import read_table
from simview.render import Camera, Pose, Renderer


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def q_yaw_pitch(yaw_deg, pitch_deg=0.0):
    """Quaternion [x, y, z, w]: yaw about +y, then pitch about the camera x axis."""
    y, p = math.radians(yaw_deg) / 2, math.radians(pitch_deg) / 2
    return list(qmul((0.0, math.sin(y), 0.0, math.cos(y)), (math.sin(p), 0.0, 0.0, math.cos(p))))


def image_goal(position, rotation, hfov=90.0, dims=(48, 64)):
    return {
        "position": list(position),
        "rotation": list(rotation),
        "hfov": hfov,
        "image_dimensions": list(dims),  # habitat-sim resolution: [height, width]
        "frame_coverage": 0.1,
        "object_coverage": 0.9,
    }


def goal(scene, object_id, category, position, image_goals):
    return {
        "position": list(position),
        "radius": None,
        "object_id": object_id,
        "object_name": f"{category}_{object_id}",
        "object_name_id": None,
        "object_category": category,
        "room_id": None,
        "room_name": None,
        "view_points": [
            {
                "agent_state": {"position": [0.0, 0.0, 0.0], "rotation": [0.0, 0.0, 0.0, 1.0]},
                "iou": 0.5,
            }
        ],
        "image_goals": image_goals,
        "object_surface_area": 1.0,
    }


def episode_doc(goals):
    eps = []
    for i, (key, g) in enumerate(goals.items()):
        name = key.rsplit("_", 1)[0]
        eps.append(
            {
                "episode_id": str(i),
                "scene_id": f"hm3d_v0.2/val/00800-{name}/{name}.basis.glb",
                "scene_dataset_config": "./data/scene_datasets/hm3d_v0.2/"
                "hm3d_annotated_basis.scene_dataset_config.json",
                "start_position": [0.0, 0.0, 0.0],
                "start_rotation": [0.0, 0.0, 0.0, 1.0],
                "info": {"geodesic_distance": 2.0},
                "goals": [],
                "goal_object_id": str(g["object_id"]),
                "goal_image_id": 0,
                "object_category": g["object_category"],
            }
        )
    return {
        "episodes": eps,
        "goals": goals,
        "category_to_task_category_id": {"chair": 0, "sofa": 1},
    }


def write_gz(path: Path, doc) -> Path:
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))
    return path


# chair (id 3) at (1, 0.45, -1); couch (id 4) at (-1, 0.4, 1) in the test room
CHAIR_IMAGES = [
    image_goal((1.0, 0.8, 1.0), q_yaw_pitch(0.0, -8.0)),  # looks along -z, a little down
    image_goal((-1.2, 0.8, -1.0), q_yaw_pitch(-90.0), hfov=70.0),  # looks along +x
]
COUCH_IMAGES = [image_goal((1.5, 0.9, 1.0), q_yaw_pitch(90.0, -10.0), hfov=100.0)]  # along -x


@pytest.fixture()
def episodes(tmp_path: Path) -> Path:
    goals = {
        "tinyroom_3": goal("tinyroom", 3, "chair", (1.0, 0.0, -1.0), CHAIR_IMAGES),
        "tinyroom_4": goal("tinyroom", 4, "sofa", (-1.0, 0.0, 1.0), COUCH_IMAGES),
    }
    return write_gz(tmp_path / "tinyroom.json.gz", episode_doc(goals))


def test_category_map():
    assert map_category("tv_monitor") == "tv"
    assert map_category("sofa") == "couch"
    assert map_category("potted plant") == "plant"
    assert map_category("Chair") == "chair"
    assert map_category("lamp") == "lamp"


def test_read_goals(episodes: Path):
    goals = read_iin_goals(episodes)
    assert [g.key for g in goals] == ["tinyroom_3", "tinyroom_4"]
    assert [g.scene for g in goals] == ["tinyroom", "tinyroom"]
    assert [g.category for g in goals] == ["chair", "couch"]
    ig = goals[0].image_goals[0]
    assert (ig.width, ig.height) == (64, 48)  # [H, W] in the file
    assert ig.rotation == pytest.approx(tuple(CHAIR_IMAGES[0]["rotation"]))
    assert goals[0].n_view_points == 1


def _project(pose: Pose, cam: Camera, p: np.ndarray) -> tuple[float, float]:
    m = pose.matrix()
    pc = m[:3, :3].T @ (p - m[:3, 3])
    f = cam.focal
    return f * pc[0] / -pc[2] + cam.width / 2, -f * pc[1] / -pc[2] + cam.height / 2


def test_queries_render_goal_images(room_dir: Path, room, episodes: Path, tmp_path: Path):
    out = queries_from_iin(room_dir, episodes, tmp_path / "q")
    t = read_table(out, check_crops=True).to_pylist()
    assert [r["instance_id"] for r in t] == [3, 3, 4]
    assert [r["category"] for r in t] == ["chair", "chair", "couch"]
    assert [r["query_id"] for r in t] == [0, 1, 2]
    assert pq.read_table(out / "queries.parquet").num_rows == 3
    renderer = Renderer(room)
    for r, ig in zip(t, CHAIR_IMAGES + COUCH_IMAGES, strict=True):
        assert (r["width"], r["height"]) == (64, 48)
        assert r["hfov"] == pytest.approx(ig["hfov"])
        assert (r["qx"], r["qy"], r["qz"], r["qw"]) == pytest.approx(
            tuple(ig["rotation"]), abs=1e-6
        )
        cam = Camera(64, 48, ig["hfov"])
        pose = Pose(tuple(ig["position"]), tuple(ig["rotation"]))
        frame = renderer.render(cam, pose)
        img = np.asarray(Image.open(out / r["image"]))
        np.testing.assert_array_equal(
            img, frame.rgb
        )  # re-rendered at the goal's pose, FOV and size
        mask = frame.instance == r["instance_id"]
        ys, xs = np.nonzero(mask)
        assert (r["x0"], r["y0"], r["x1"], r["y1"]) == (
            xs.min(),
            ys.min(),
            xs.max() + 1,
            ys.max() + 1,
        )
        assert r["mask_area"] == mask.sum()
        # the goal image shows its object: the object's centre projects inside the box
        u, v = _project(pose, cam, np.array(room.instances[r["instance_id"]].centroid))
        assert r["x0"] <= u <= r["x1"] and r["y0"] <= v <= r["y1"]
        crop = np.asarray(Image.open(out / r["crop"]))
        box = (r["x0"], r["y0"], r["x1"], r["y1"])
        assert crop.shape[0] == crop.shape[1] == max(box[2] - box[0], box[3] - box[1])
        np.testing.assert_array_equal(crop, crop_square(frame.rgb, square_box(box)))
        assert r["visibility"] == pytest.approx(1.0)  # nothing occludes the objects here
    src = json.loads((out / "sources.json").read_text())
    assert [(s["goal_key"], s["goal_image_id"]) for s in src] == [
        ("tinyroom_3", 0),
        ("tinyroom_3", 1),
        ("tinyroom_4", 0),
    ]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["goals"] == 2 and summary["image_goals"] == 3 and summary["queries"] == 3
    assert summary["category_mismatches"] == []


def test_goal_not_visible_is_listed(room_dir: Path, tmp_path: Path):
    images = [CHAIR_IMAGES[0], image_goal((1.0, 0.8, 1.0), q_yaw_pitch(180.0))]  # 2nd looks away
    goals = {"tinyroom_3": goal("tinyroom", 3, "chair", (1.0, 0.0, -1.0), images)}
    ep = write_gz(tmp_path / "e.json.gz", episode_doc(goals))
    out = queries_from_iin(room_dir, ep, tmp_path / "q")
    assert read_table(out).num_rows == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_not_visible"] == [
        {"key": "tinyroom_3", "image_goal": 1, "visible_px": 0}
    ]


def test_plain_json_is_read(room_dir: Path, tmp_path: Path):
    goals = {"tinyroom_4": goal("tinyroom", 4, "sofa", (-1.0, 0.0, 1.0), COUCH_IMAGES)}
    ep = tmp_path / "e.json"
    ep.write_text(json.dumps(episode_doc(goals)))
    assert read_table(queries_from_iin(room_dir, ep, tmp_path / "q")).num_rows == 1


@pytest.mark.parametrize(
    ("key", "object_id", "rotation", "needle"),
    [
        ("otherscene_3", 3, None, "is for scene 'otherscene'"),
        ("tinyroom_99", 99, None, "object_id 99 is not an instance"),
        ("tinyroom_3", 3, [0.0, 0.5, 0.0, 0.5], "not a unit quaternion"),
        ("tinyroom_4", 3, None, "key must be"),
    ],
)
def test_bad_goals(room_dir: Path, tmp_path: Path, key, object_id, rotation, needle):
    img = dict(CHAIR_IMAGES[0])
    if rotation is not None:
        img["rotation"] = rotation
    goals = {"tinyroom_4": goal("tinyroom", 4, "sofa", (-1.0, 0.0, 1.0), COUCH_IMAGES)}
    goals[key] = goal("x", object_id, "chair", (1.0, 0.0, -1.0), [img])
    ep = write_gz(tmp_path / "bad.json.gz", episode_doc(goals))
    with pytest.raises(SimViewError) as e:
        queries_from_iin(room_dir, ep, tmp_path / "q")
    msg = str(e.value)
    assert needle in msg and str(ep) in msg and key in msg and "\n" not in msg
    assert not (tmp_path / "q" / "queries.parquet").exists()


def test_index_file_without_goals(room_dir: Path, tmp_path: Path):
    ep = write_gz(tmp_path / "val.json.gz", {"episodes": [], "goals": {}})
    with pytest.raises(SimViewError, match="content file"):
        queries_from_iin(room_dir, ep, tmp_path / "q")
    (tmp_path / "junk.json.gz").write_bytes(b"\x1f\x8bnot gzip")
    with pytest.raises(SimViewError, match="junk.json.gz"):
        read_iin_goals(tmp_path / "junk.json.gz")


def test_cli_handler(room_dir: Path, episodes: Path, tmp_path: Path, capsys):
    import argparse

    from simview.cli.data import add_iin_argument, run_iin

    p = argparse.ArgumentParser()
    p.add_argument("scene")
    p.add_argument("--out", required=True)
    add_iin_argument(p)
    args = p.parse_args([str(room_dir), "--from-iin", str(episodes), "--out", str(tmp_path / "q")])
    assert run_iin(args) == 0
    assert "3 queries" in capsys.readouterr().out


def test_visibility_of_an_occluded_goal(room_dir: Path, room, tmp_path: Path):
    from simview.render import Pose as P
    from simview.scene.types import Scene

    pose = P.look_at((-1.0, 0.9, 1.8), (1.0, 0.45, -1.0))  # the couch hides part of the chair
    img = image_goal(pose.position, pose.rotation, hfov=60.0)
    ep = write_gz(
        tmp_path / "e.json.gz",
        episode_doc({"tinyroom_3": goal("tinyroom", 3, "chair", (1, 0, -1), [img])}),
    )
    r = read_table(queries_from_iin(room_dir, ep, tmp_path / "q")).to_pylist()[0]
    cam = Camera(64, 48, 60.0)
    sel = room.face_instance == 3
    alone = Scene(
        "alone",
        room.vertices,
        room.faces[sel],
        room.face_instance[sel],
        {3: room.instances[3]},
        room.face_material[sel],
        room.materials,
    )
    n_alone = int((Renderer(alone).render_ids(cam, pose) == 3).sum())
    n_full = int((Renderer(room).render_ids(cam, pose) == 3).sum())
    assert 0 < n_full < n_alone
    assert r["mask_area"] == n_full
    assert r["visibility"] == pytest.approx(n_full / n_alone)


def test_z_up_scene_files(room, episodes: Path, room_dir: Path, tmp_path: Path):
    """Real HM3D glbs are z-up; habitat's goal poses are y-up: up='z' lines them up."""
    import dataclasses

    from simview.data.iin import IINQueryConfig
    from simview.data.scannet import SCANNET_TO_SIMVIEW  # the same z-up → y-up rotation
    from simview.scene.hm3d_io import write_scene

    zup = dataclasses.replace(
        room, vertices=(room.vertices @ SCANNET_TO_SIMVIEW).astype(np.float32)
    )
    zdir = write_scene(zup, tmp_path / "zup")
    a = read_table(queries_from_iin(room_dir, episodes, tmp_path / "a")).to_pylist()
    b = read_table(
        queries_from_iin(zdir, episodes, tmp_path / "b", IINQueryConfig(up="z"))
    ).to_pylist()
    key = ("instance_id", "x0", "y0", "x1", "y1", "mask_area")
    assert [tuple(r[k] for k in key) for r in a] == [tuple(r[k] for k in key) for r in b]
