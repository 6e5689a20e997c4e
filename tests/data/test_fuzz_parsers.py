"""Bad and random input to the importers' parsers: each parses or raises SimViewError, nothing else.

Parsers covered: InstanceImageNav episode files (:func:`simview.data.iin.read_iin_goals`),
``intrinsics.json``, TUM ``poses.txt`` and ``poses.json`` (:mod:`simview.data.frames`), and the
three ScanNet files (:func:`simview.data.scannet.read_scannet`). Targeted cases first (each a
file that gave a traceback before), then hypothesis mutations of valid files.
"""

import copy
import gzip
import json
import math
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simview.data.frames import FramesConfig, read_frames, read_intrinsics, read_tum_poses
from simview.data.iin import read_iin_goals
from simview.data.scannet import read_scannet
from simview.errors import SimViewError

FUZZ = settings(
    max_examples=120,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# values a careless or hostile file writes where a number, a list or a string belongs
ODD = st.sampled_from(
    [None, True, False, "wide", "", "90", 0, -1, 1e308, -1e308, 10**30, 0.5, [], {}, [None]]
)
LEAF = ODD | st.floats() | st.integers(-(10**6), 10**6) | st.text(max_size=4)
ANY_JSON = st.recursive(
    LEAF,
    lambda kids: (
        st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=4), kids, max_size=3)
    ),
    max_leaves=10,
)


def one_line(e: pytest.ExceptionInfo[SimViewError], *needles: str) -> str:
    msg = str(e.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, (n, msg)
    return msg


def mutate(doc: Any, data: st.DataObject) -> Any:
    """A copy of ``doc`` with one node replaced by odd JSON, or one key deleted."""
    doc = copy.deepcopy(doc)
    holder: Any = None
    key: Any = None
    node = doc
    while isinstance(node, dict | list) and node and data.draw(st.integers(0, 3)) > 0:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        holder, key = node, data.draw(st.sampled_from(keys))
        node = node[key]
    if holder is None:
        return data.draw(ANY_JSON)
    if isinstance(holder, dict) and data.draw(st.booleans()):
        del holder[key]
    else:
        holder[key] = data.draw(ANY_JSON)
    return doc


def dumps(doc: Any) -> bytes:
    return json.dumps(doc, allow_nan=True).encode()


# ---- InstanceImageNav episode files -------------------------------------------------------------


def iin_doc() -> dict[str, Any]:
    img = {
        "position": [1.0, 0.8, 1.0],
        "rotation": [0.0, 0.0, 0.0, 1.0],
        "hfov": 90.0,
        "image_dimensions": [48, 64],
        "frame_coverage": 0.1,
        "object_coverage": 0.9,
    }
    goal = {
        "position": [1.0, 0.0, -1.0],
        "object_id": 3,
        "object_category": "chair",
        "view_points": [{"agent_state": {"position": [0, 0, 0], "rotation": [0, 0, 0, 1]}}],
        "image_goals": [img, dict(img, hfov=70.0)],
    }
    return {"episodes": [], "goals": {"tinyroom_3": goal}}


def write_iin(path: Path, doc: Any) -> Path:
    path.write_bytes(gzip.compress(dumps(doc)))
    return path


def test_valid_episode_file_parses(tmp_path: Path):
    goals = read_iin_goals(write_iin(tmp_path / "e.json.gz", iin_doc()))
    assert [len(g.image_goals) for g in goals] == [2]
    assert goals[0].image_goals[1].hfov == 70.0


def test_truncated_gzip_episode_file(tmp_path: Path):
    raw = gzip.compress(dumps(iin_doc()))
    p = tmp_path / "cut.json.gz"
    p.write_bytes(raw[: len(raw) // 2])  # EOFError from gzip before
    with pytest.raises(SimViewError) as e:
        read_iin_goals(p)
    one_line(e, "cut.json.gz", "truncated")


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("hfov", "wide", "hfov must be a number"),
        ("hfov", None, "hfov must be a number"),
        ("hfov", math.nan, "hfov must be a finite number"),
        ("hfov", 180.0, "hfov must be in (0, 180) degrees"),
        ("image_dimensions", [100_000, 100_000], "over the limit"),
        ("image_dimensions", [48.5, 64], "whole number"),
        ("image_dimensions", "48x64", "two whole numbers"),
        ("position", [1.0, "x", 0.0], "position must be 3 finite numbers"),
        ("rotation", [0, 0, 0, math.inf], "rotation must be 4 finite numbers"),
        ("object_coverage", "most", "object_coverage must be a number"),
    ],
)
def test_bad_image_goal_fields(tmp_path: Path, field, value, needle):
    doc = iin_doc()
    doc["goals"]["tinyroom_3"]["image_goals"][1][field] = value
    with pytest.raises(SimViewError) as e:
        read_iin_goals(write_iin(tmp_path / "e.json.gz", doc))
    one_line(e, "e.json.gz", "'tinyroom_3'", "image_goals[1]", needle)


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("object_id", 3.5, "object_id must be a whole number"),
        ("object_id", "3", "object_id must be a whole number"),
        ("object_category", None, "object_category must be a string"),
        ("view_points", 5, "view_points must be a list"),
        ("image_goals", {"0": {}}, "image_goals must be a list"),
        ("position", None, "position must be 3 finite numbers"),
    ],
)
def test_bad_goal_fields(tmp_path: Path, field, value, needle):
    doc = iin_doc()
    doc["goals"]["tinyroom_3"][field] = value
    with pytest.raises(SimViewError) as e:
        read_iin_goals(write_iin(tmp_path / "e.json.gz", doc))
    one_line(e, "'tinyroom_3'", needle)


def test_missing_goal_key_and_deep_nesting(tmp_path: Path):
    doc = iin_doc()
    del doc["goals"]["tinyroom_3"]["image_goals"][0]["hfov"]
    with pytest.raises(SimViewError) as e:
        read_iin_goals(write_iin(tmp_path / "e.json.gz", doc))
    one_line(e, "has no 'hfov'")
    p = tmp_path / "deep.json"
    p.write_bytes(b"[" * 100_000 + b"]" * 100_000)  # RecursionError in json before
    with pytest.raises(SimViewError) as e:
        read_iin_goals(p)
    one_line(e, "deep.json")


@FUZZ
@given(data=st.data())
def test_mutated_episode_files_parse_or_raise(tmp_path: Path, data):
    p = write_iin(tmp_path / "e.json.gz", mutate(iin_doc(), data))
    try:
        read_iin_goals(p)
    except SimViewError as e:
        assert "\n" not in str(e)


@FUZZ
@given(cut=st.integers(0, 400), flips=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255))))
def test_damaged_episode_bytes_parse_or_raise(tmp_path: Path, cut, flips):
    raw = bytearray(gzip.compress(dumps(iin_doc())))
    for i, b in flips:
        raw[i % len(raw)] = b
    p = tmp_path / "e.json.gz"
    p.write_bytes(bytes(raw[: max(cut, 1)]))
    try:
        read_iin_goals(p)
    except SimViewError as e:
        assert "\n" not in str(e)


# ---- intrinsics and poses of recorded frames ----------------------------------------------

INTRINSICS = {"fx": 40.0, "fy": 40.0, "cx": 31.5, "cy": 23.5, "width": 64, "height": 48}


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("fx", math.inf, "fx must be a finite number"),  # exited 0 with no crops before
        ("fy", math.nan, "fy must be a finite number"),
        ("cx", math.nan, "cx must be a finite number"),
        ("fx", -40.0, "fx must be > 0"),
        ("fx", 1e-300, "field of view"),
        ("fx", "40", "fx must be a number"),
        ("width", 64.5, "width must be a whole number"),
        ("width", 100_000, "over the limit"),
        ("height", True, "height must be a whole number"),
    ],
)
def test_bad_intrinsics(tmp_path: Path, field, value, needle):
    p = tmp_path / "intrinsics.json"
    p.write_bytes(dumps(dict(INTRINSICS, **{field: value})))
    with pytest.raises(SimViewError) as e:
        read_intrinsics(p)
    one_line(e, "intrinsics.json", needle)


@FUZZ
@given(data=st.data())
def test_mutated_intrinsics_parse_or_raise(tmp_path: Path, data):
    p = tmp_path / "intrinsics.json"
    p.write_bytes(dumps(mutate(INTRINSICS, data)))
    try:
        k = read_intrinsics(p)
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    assert all(math.isfinite(v) for v in (k.fx, k.fy, k.cx, k.cy)) and k.fx > 0 and k.fy > 0
    dirs, zfac = k.rays()
    assert np.all(np.isfinite(dirs)) and np.all(np.isfinite(zfac))


def frames_dir(root: Path, n: int = 2) -> Path:
    (root / "rgb").mkdir(parents=True, exist_ok=True)
    for i in range(n):
        (root / "rgb" / f"{i:03d}.png").write_bytes(b"")  # read_frames pairs names only
    return root


def rotation_z(angle: float) -> list[list[float]]:
    c, s = math.cos(angle), math.sin(angle)
    return [[c, -s, 0, 1.0], [s, c, 0, 2.0], [0, 0, 1, 3.0], [0, 0, 0, 1]]


@pytest.mark.parametrize(
    ("matrix", "needle"),
    [
        ([[math.nan] * 4] * 4, "finite numbers only"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], "4x4"),
        ([["1", 0, 0, 0]] * 4, "must be numbers"),
        ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]], "last row"),
        ([[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]], "not orthonormal"),
    ],
)
def test_bad_pose_matrices(tmp_path: Path, matrix, needle):
    root = frames_dir(tmp_path / "f")
    (root / "poses.json").write_bytes(dumps([rotation_z(0.1), matrix]))
    with pytest.raises(SimViewError) as e:
        read_frames(root)
    one_line(e, "poses.json: pose [1]", needle)


@FUZZ
@given(data=st.data())
def test_mutated_pose_json_parses_or_raises(tmp_path: Path, data):
    root = frames_dir(tmp_path / "f")
    doc: Any = [rotation_z(0.1), rotation_z(-0.4)]
    if data.draw(st.booleans()):
        doc = {"000.png": doc[0], "001": doc[1]}
    (root / "poses.json").write_bytes(dumps(mutate(doc, data)))
    try:
        frames = read_frames(root, FramesConfig(world=data.draw(st.sampled_from(["yup", "zup"]))))
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    for fr in frames:
        r = fr.matrix[:3, :3]
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-2)


TUM_NUMBER = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-3, 3)


@FUZZ
@given(
    lines=st.lists(
        st.one_of(
            st.lists(TUM_NUMBER, min_size=0, max_size=9).map(lambda v: " ".join(map(str, v))),
            st.text(max_size=20),
            st.just("# comment"),
        ),
        max_size=5,
    )
)
def test_random_tum_files_parse_or_raise(tmp_path: Path, lines):
    p = tmp_path / "poses.txt"
    p.write_text("\n".join(lines), encoding="utf-8", errors="surrogatepass")
    try:
        poses = read_tum_poses(p)
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    for _, m, _ in poses:
        assert np.all(np.isfinite(m))


def test_tum_file_that_is_not_text(tmp_path: Path):
    p = tmp_path / "poses.txt"
    p.write_bytes(b"\xff\xfe\x00 1 2 3")
    with pytest.raises(SimViewError) as e:
        read_tum_poses(p)
    one_line(e, "poses.txt")


# ---- ScanNet ------------------------------------------------------------------------------

SCAN = "scene0001_00"
# two quads (4 triangles) over 6 vertices, z up
VERTS = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 2, 1], [1, 2, 1]]
FACES = [[0, 1, 3], [0, 3, 2], [2, 3, 5], [2, 5, 4]]
SEGS = {"sceneId": SCAN, "segIndices": [10, 10, 10, 20, 20, 20]}
AGG = {
    "sceneId": f"scannet.{SCAN}",
    "segGroups": [
        {"id": 0, "objectId": 0, "segments": [10], "label": "chair"},
        {"id": 1, "objectId": 1, "segments": [20], "label": "wall"},
    ],
}


def write_scan(root: Path, *, verts=VERTS, faces=FACES, segs: Any = SEGS, agg: Any = AGG) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    header = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(verts)}",
        "property float x",
        "property float y",
        "property float z",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    body = [f"{x} {y} {z} 200 100 50" for x, y, z in verts]
    body += [f"{len(f)} " + " ".join(str(i) for i in f) for f in faces]
    (root / f"{SCAN}_vh_clean_2.ply").write_text("\n".join(header + body) + "\n")
    (root / f"{SCAN}_vh_clean_2.0.010000.segs.json").write_bytes(dumps(segs))
    (root / f"{SCAN}.aggregation.json").write_bytes(dumps(agg))
    return root


def test_valid_scan_parses(tmp_path: Path):
    scene = read_scannet(write_scan(tmp_path / SCAN))
    assert sorted(scene.instances) == [1, 2]
    assert scene.face_instance.tolist() == [1, 1, 2, 2]


@pytest.mark.parametrize(
    ("segs", "needle"),
    [
        ([10, 10, 10.5, 20, 20, 20], "segIndices[2] must be a whole number"),
        ([10, 10, "a", 20, 20, 20], "segIndices must be whole numbers"),
        ([10, 10, None, 20, 20, 20], "segIndices must be whole numbers"),
        ([[10, 10, 10], [20, 20, 20]], "flat list"),
        ([10, 10, 10, 20, 20, 10**30], "segIndices must be whole numbers"),
        ("10 10 10 20 20 20", "segIndices must be whole numbers"),
    ],
)
def test_non_integer_seg_indices(tmp_path: Path, segs, needle):
    root = write_scan(tmp_path / SCAN, segs={"segIndices": segs})
    with pytest.raises(SimViewError) as e:
        read_scannet(root)
    one_line(e, "segs.json", needle)


@pytest.mark.parametrize(
    ("faces", "needle"),
    [
        ([[0, 1, 3], [0, 3, -2], [2, 3, 5], [2, 5, 4]], "face 1 has vertex indices [0, 3, -2]"),
        ([[0, 1, 3], [0, 3, 2], [2, 3, 6], [2, 5, 4]], "_vh_clean_2.ply"),
    ],
)
def test_face_indices_out_of_range(tmp_path: Path, faces, needle):
    with pytest.raises(SimViewError) as e:
        read_scannet(write_scan(tmp_path / SCAN, faces=faces))
    one_line(e, needle)


def test_non_finite_vertex(tmp_path: Path):
    verts = [list(v) for v in VERTS]
    verts[4][2] = math.nan
    with pytest.raises(SimViewError) as e:
        read_scannet(write_scan(tmp_path / SCAN, verts=verts))
    one_line(e, "vertex 4 is NaN/inf")


@pytest.mark.parametrize(
    ("group", "needle"),
    [
        ({"objectId": 0.5, "segments": [10], "label": "chair"}, "objectId must be a whole number"),
        ({"objectId": 2**40, "segments": [10], "label": "chair"}, "objectId must be <="),
        ({"objectId": 0, "segments": [10], "label": None}, "label must be a string"),
        ({"objectId": 0, "segments": ["10"], "label": "chair"}, "segments must be whole numbers"),
        ({"objectId": 0, "label": "chair"}, "needs objectId, label and segments"),
        ("chair", "needs objectId, label and segments"),
    ],
)
def test_bad_seg_groups(tmp_path: Path, group, needle):
    root = write_scan(tmp_path / SCAN, agg={"segGroups": [group]})
    with pytest.raises(SimViewError) as e:
        read_scannet(root)
    one_line(e, "aggregation.json: segGroups[0]", needle)


@settings(FUZZ, max_examples=60)
@given(data=st.data())
def test_mutated_scannet_files_parse_or_raise(tmp_path: Path, data):
    which = data.draw(st.sampled_from(["segs", "agg", "faces", "verts"]))
    kw: dict[str, Any] = {}
    if which == "segs":
        kw["segs"] = mutate(SEGS, data)
    elif which == "agg":
        kw["agg"] = mutate(AGG, data)
    elif which == "faces":
        ints = st.integers(-8, 8)
        kw["faces"] = data.draw(st.lists(st.lists(ints, min_size=3, max_size=4), min_size=1))
    else:
        coord = st.floats(allow_nan=True, allow_infinity=True, width=32)
        kw["verts"] = data.draw(st.lists(st.lists(coord, min_size=3, max_size=3), min_size=6))
    root = write_scan(tmp_path / SCAN, **kw)
    try:
        scene = read_scannet(root)
    except SimViewError as e:
        assert "\n" not in str(e)
        return
    assert np.all(np.isfinite(scene.vertices))
    assert scene.faces.min() >= 0 and scene.faces.max() < len(scene.vertices)
    assert set(np.unique(scene.face_instance).tolist()) <= {0, *scene.instances}


# ---- images opened by the importers -----------------------------------------------------------


def bomb_png(width: int = 30000, height: int = 30000) -> bytes:
    """69 bytes whose PNG header claims ``width x height`` RGB pixels."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + data))
        return struct.pack(">I", len(data)) + kind + data + crc

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(bytes(4))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_decompression_bomb_in_a_multiview_set(tmp_path: Path):
    from simview.data.multiview import import_miro

    (tmp_path / "miro" / "car").mkdir(parents=True)
    for v in (1, 2):
        (tmp_path / "miro" / "car" / f"car_1_{v:03d}.png").write_bytes(bomb_png())
    with pytest.raises(SimViewError) as e:
        import_miro(tmp_path / "miro", tmp_path / "out")
    one_line(e, "car_1_00", "over the limit")


def test_decompression_bomb_among_recorded_frames(tmp_path: Path):
    from simview.data.frames import check_inputs

    root = frames_dir(tmp_path / "f", n=1)
    (root / "rgb" / "000.png").write_bytes(bomb_png())
    (root / "poses.json").write_bytes(dumps([rotation_z(0.0)]))
    (root / "intrinsics.json").write_bytes(dumps(INTRINSICS))
    with pytest.raises(SimViewError) as e:
        check_inputs(read_frames(root), read_intrinsics(root / "intrinsics.json"), None, None)
    one_line(e, "000.png", "rgb image", "900.0 MP")
