"""ScanNet scan (ply + segs.json + aggregation.json) → HM3D-layout scene."""

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from simview.data.scannet import SCANNET_TO_SIMVIEW, import_scannet, map_label, read_scannet
from simview.errors import SimViewError
from simview.render import Camera, Pose, Renderer
from simview.scene.hm3d_io import load_scene

SCAN = "scene0042_00"
# box faces over the 8 corners (i = 4*(z>0) + 2*(y>0) + (x>0))
BOX_FACES = [
    (0, 2, 3), (0, 3, 1), (4, 5, 7), (4, 7, 6), (0, 1, 5), (0, 5, 4),
    (2, 6, 7), (2, 7, 3), (0, 4, 6), (0, 6, 2), (1, 3, 7), (1, 7, 5),
]  # fmt: skip


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[(hi if i & 1 << k else lo)[k] for k in range(3)] for i in range(8)])
    return corners, np.array(BOX_FACES)


# ScanNet coordinates: metres, z up. (lo, hi, colour, segments of the bottom/top four corners)
OBJECTS = {
    "chair": ((1.0, 2.0, 0.0), (1.5, 2.5, 0.9), (200, 30, 30), (1207, 1300)),
    "sofa": ((3.0, 1.0, 0.0), (4.5, 1.8, 0.8), (30, 40, 220), (88, 89)),
    "floor": ((0.0, 0.0, -0.05), (5.0, 4.0, 0.0), (150, 150, 140), (5, 6)),
    None: ((0.2, 3.5, 0.0), (0.4, 3.7, 0.3), (20, 200, 20), (777, 778)),  # not in any segGroup
}


def scan_mesh():
    verts, faces, cols, segs = [], [], [], []
    for lo, hi, col, (s_bot, s_top) in OBJECTS.values():
        v, f = box(lo, hi)
        faces.append(f + sum(len(x) for x in verts))
        verts.append(v)
        cols.append(np.tile(col, (8, 1)))
        segs += [s_top if i & 4 else s_bot for i in range(8)]
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(cols).astype(np.uint8), segs


def write_ply(path: Path, verts, faces, cols, binary=True):
    header = [
        "ply",
        "format binary_little_endian 1.0" if binary else "format ascii 1.0",
        "comment VCGLIB generated",
        f"element vertex {len(verts)}",
        "property float x",
        "property float y",
        "property float z",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
        "property uchar alpha",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    if binary:
        body = b"".join(
            struct.pack("<fffBBBB", *v, *c, 255) for v, c in zip(verts, cols, strict=True)
        )
        body += b"".join(struct.pack("<Biii", 3, *f) for f in faces)
        path.write_bytes(("\n".join(header) + "\n").encode() + body)
    else:
        lines = [
            f"{v[0]:.6f} {v[1]:.6f} {v[2]:.6f} {c[0]} {c[1]} {c[2]} 255"
            for v, c in zip(verts, cols, strict=True)
        ]
        lines += [f"3 {f[0]} {f[1]} {f[2]}" for f in faces]
        path.write_text("\n".join(header + lines) + "\n")


def write_scan(d: Path, *, binary=True, groups=None, segs=None) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    verts, faces, cols, seg_idx = scan_mesh()
    write_ply(d / f"{SCAN}_vh_clean_2.ply", verts, faces, cols, binary)
    params = {"kThresh": "0.0001", "segMinVerts": "20", "minPoints": "750", "maxPoints": "30000"}
    params |= {"thinThresh": "0.05", "flatThresh": "0.001", "minLength": "0.02", "maxLength": "1"}
    segs_doc = {"params": params, "sceneId": SCAN, "segIndices": seg_idx if segs is None else segs}
    (d / f"{SCAN}_vh_clean_2.0.010000.segs.json").write_text(json.dumps(segs_doc))
    if groups is None:
        groups = [
            {"id": oid, "objectId": oid, "segments": list(OBJECTS[label][3]), "label": label}
            for oid, label in enumerate(["chair", "sofa", "floor"])
        ]
    agg = {
        "sceneId": f"scannet.{SCAN}",
        "appId": "Aggregator.v2",
        "segGroups": groups,
        "segmentsFile": f"scannet.{SCAN}_vh_clean_2.0.010000.segs.json",
    }
    (d / f"{SCAN}.aggregation.json").write_text(json.dumps(agg))
    return d


def test_axes_matrix_is_a_rotation_taking_z_up_to_y_up():
    a = SCANNET_TO_SIMVIEW
    np.testing.assert_allclose(a @ a.T, np.eye(3))
    assert np.linalg.det(a) == pytest.approx(1.0)
    np.testing.assert_allclose(a @ [0, 0, 1], [0, 1, 0])


def test_labels():
    assert map_label("sofa") == "couch"
    assert map_label("TV") == "tv" and map_label("monitor") == "tv"
    assert map_label("potted plant") == "plant" and map_label("plant") == "plant"
    assert map_label("walls") == "wall" and map_label("floor") == "floor"
    assert map_label("kitchen cabinets") == "kitchen cabinets"


@pytest.mark.parametrize("binary", [True, False])
def test_read_scan(tmp_path: Path, binary: bool):
    src = write_scan(tmp_path / SCAN, binary=binary)
    scene = read_scannet(src)
    verts, faces, cols, _ = scan_mesh()
    assert scene.name == SCAN
    np.testing.assert_allclose(
        scene.vertices, np.stack([verts[:, 0], verts[:, 2], -verts[:, 1]], 1), atol=1e-5
    )
    np.testing.assert_array_equal(scene.faces, faces)
    np.testing.assert_array_equal(scene.vertex_colors, cols)
    assert {i: ins.category for i, ins in scene.instances.items()} == {
        1: "chair",
        2: "couch",
        3: "floor",
    }
    np.testing.assert_array_equal(scene.face_instance, np.repeat([1, 2, 3, 0], 12))
    lo, hi = OBJECTS["chair"][0], OBJECTS["chair"][1]
    ins = scene.instances[1]
    assert ins.bounds_min == pytest.approx((lo[0], lo[2], -hi[1]), abs=1e-5)
    assert ins.bounds_max == pytest.approx((hi[0], hi[2], -lo[1]), abs=1e-5)


def test_import_round_trip_and_render(tmp_path: Path):
    src = write_scan(tmp_path / SCAN)
    out = import_scannet(src, tmp_path / "scene")
    assert sorted(p.name for p in out.iterdir()) == [
        f"{SCAN}.glb",
        f"{SCAN}.semantic.glb",
        f"{SCAN}.semantic.txt",
    ]
    ref = read_scannet(src)
    scene = load_scene(out)
    assert {i: s.category for i, s in scene.instances.items()} == {
        i: s.category for i, s in ref.instances.items()
    }
    for i, ins in ref.instances.items():
        assert scene.instances[i].bounds_min == pytest.approx(ins.bounds_min, abs=1e-5)
        assert scene.instances[i].bounds_max == pytest.approx(ins.bounds_max, abs=1e-5)
    # look at the chair (ScanNet centre (1.25, 2.25, 0.45) → ours (1.25, 0.45, -2.25)) from +z
    cam = Camera(32, 24, 60.0)
    pose = Pose.look_at((1.25, 0.6, 0.0), (1.25, 0.45, -2.25))
    frame = Renderer(scene, shading=False).render(cam, pose)
    assert frame.instance[12, 16] == 1
    np.testing.assert_array_equal(frame.rgb[12, 16], OBJECTS["chair"][2])


def test_segments_missing_from_segs_file(tmp_path: Path):
    groups = [{"id": 0, "objectId": 0, "segments": [1207, 999999], "label": "chair"}]
    src = write_scan(tmp_path / SCAN, groups=groups)
    with pytest.raises(SimViewError) as e:
        import_scannet(src, tmp_path / "scene")
    msg = str(e.value)
    assert f"{SCAN}.aggregation.json" in msg and "objectId 0" in msg and "999999" in msg
    assert not (tmp_path / "scene").exists()


def test_segs_not_one_per_vertex(tmp_path: Path):
    src = write_scan(tmp_path / SCAN, segs=[1, 2, 3])
    with pytest.raises(SimViewError, match="segIndices has 3 entries"):
        read_scannet(src)


def test_missing_files(tmp_path: Path):
    with pytest.raises(SimViewError, match="_vh_clean_2.ply"):
        read_scannet(tmp_path)
    src = write_scan(tmp_path / SCAN)
    (src / f"{SCAN}.aggregation.json").unlink()
    with pytest.raises(SimViewError, match="aggregation file not found"):
        read_scannet(src)


def test_cli_handler(tmp_path: Path, capsys):
    import argparse

    from simview.cli.data import add_scannet_parser

    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    add_scannet_parser(sub)
    src = write_scan(tmp_path / SCAN)
    args = p.parse_args(["scannet", str(src), "--out", str(tmp_path / "s")])
    assert args.func(args) == 0
    assert load_scene(tmp_path / "s").name == SCAN
