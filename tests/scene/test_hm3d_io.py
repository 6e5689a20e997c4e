"""HM3D-layout scene I/O: annotation parser, colour decoding, writer/loader round trips."""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.scene import glb_read
from simview.scene import hm3d_io as io
from simview.scene.builder import MeshBuilder, instance_color
from simview.scene.types import Material, Scene

FILES = ("{n}.glb", "{n}.semantic.glb", "{n}.semantic.txt")


# --------------------------------------------------------------------------- helpers


def _texture(rng: np.random.Generator, h: int = 8, w: int = 16) -> np.ndarray:
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def make_scene(seed: int = 0, *, vertex_colors: bool = False, name: str = "tiny") -> Scene:
    """A few boxes/cylinders/spheres: textured and flat materials, regions, a comma category."""
    rng = np.random.default_rng(seed)
    b = MeshBuilder(name)
    tex_a = b.add_material(
        Material(np.array([10, 20, 30], np.uint8), texture=_texture(rng), name="wood")
    )
    flat = b.add_material(Material(np.array([200, 40, 30], np.uint8), name="red"))
    tex_b = b.add_material(
        Material(np.array([1, 2, 3], np.uint8), texture=_texture(rng, 4, 4), name="tile")
    )
    if vertex_colors:
        tex_a = tex_b = flat
    floor = b.add_instance("floor", region=0)
    chair = b.add_instance("chair", region=1)
    table = b.add_instance('table, "dining"', region=1)
    plant = b.add_instance("plant", region=2, instance_id=17)
    b.add_box((0, -0.05, 0), (6, 0.1, 5), floor, tex_b, uv_scale=0.5)
    b.add_box(
        rng.uniform(-2, 2, 3), (0.5, 0.9, 0.5), chair, flat, yaw_deg=float(rng.uniform(0, 90))
    )
    b.add_cylinder(rng.uniform(-2, 2, 3), 0.4, 0.7, table, tex_a, segments=7)
    b.add_box(rng.uniform(-2, 2, 3), (1.2, 0.05, 0.8), table, tex_a, uv_scale=0.3)
    b.add_sphere(rng.uniform(-2, 2, 3), (0.2, 0.4, 0.2), plant, flat, rings=4, segments=6)
    scene = b.build()
    if vertex_colors:
        scene.vertex_colors = rng.integers(0, 256, (len(scene.vertices), 3), dtype=np.uint8)
        scene.uvs = None
    return scene


def canonical(scene: Scene) -> np.ndarray:
    """The face order the writer uses: stable sort by material."""
    return np.argsort(scene.face_material, kind="stable")


def file_hashes(d: Path, name: str) -> list[str]:
    return [hashlib.sha256((d / f.format(n=name)).read_bytes()).hexdigest() for f in FILES]


def test_vertex_colour_majority_then_first_vertex() -> None:
    a, b, c = (255, 0, 0), (0, 255, 0), (0, 0, 255)
    cols = np.array([a, a, b, b, a, a, c, a, c, a, b, c], np.uint8)
    faces = np.arange(12).reshape(4, 3)  # (a,a,b) (b,a,a) (c,a,c) (a,b,c)
    mesh = glb_read.MeshData(
        vertices=np.zeros((12, 3), np.float32),
        faces=faces.astype(np.int32),
        face_material=np.zeros(4, np.int32),
        materials=[Material(np.zeros(3, np.uint8))],
        uvs=None,
        vertex_colors=cols,
    )
    packed = glb_read.face_colors(mesh)
    assert [f"{int(x):06X}" for x in packed] == ["FF0000", "FF0000", "0000FF", "FF0000"]


def _paint_semantic_as_texture(scene: Scene, rng: np.random.Generator) -> Scene:
    """The same triangles, appearance = one texture with each instance's colour in its own cell.

    Cells are laid out so a flipped v or a swapped u/v samples another instance's cell.
    """
    ids = sorted(scene.instances)
    n = 4  # 4 x 4 cells of 4 x 4 texels; unused cells hold noise
    cell = 4
    tex = rng.integers(0, 256, (n * cell, n * cell, 3), dtype=np.uint8)
    cell_of: dict[int, tuple[int, int]] = {}
    for k, iid in enumerate(ids):
        r, c = divmod(3 * k + 1, n)  # rows differ from the v-flipped rows for every k
        cell_of[iid] = (r, c)
        col = scene.instances[iid].color
        tex[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell] = [
            int(col[0:2], 16),
            int(col[2:4], 16),
            int(col[4:6], 16),
        ]
    # unshare vertices so each triangle can take UVs inside its instance's cell
    verts = scene.vertices[scene.faces.reshape(-1)]
    faces = np.arange(len(verts), dtype=np.int32).reshape(-1, 3)
    uvs = np.zeros((len(verts), 2), np.float32)
    for f, iid in enumerate(scene.face_instance):
        r, c = cell_of[int(iid)]
        jitter = rng.uniform(0.1, 0.9, (3, 2))  # inside the cell, in cell units
        uvs[3 * f : 3 * f + 3, 0] = (c + jitter[:, 0]) / n
        uvs[3 * f : 3 * f + 3, 1] = (r + jitter[:, 1]) / n  # glTF: v down from the top row
    return Scene(
        name=scene.name,
        vertices=verts,
        faces=faces,
        face_instance=scene.face_instance.copy(),
        instances=scene.instances,
        face_material=np.zeros(len(faces), np.int32),
        materials=[Material(np.zeros(3, np.uint8), texture=tex, name="semantic")],
        uvs=uvs,
    )


@pytest.mark.parametrize("with_appearance", [True, False])
def test_texture_painted_semantic_mesh(tmp_path: Path, with_appearance: bool) -> None:
    rng = np.random.default_rng(3)
    scene = make_scene(1)
    # one material: the canonical face order is the builder's order
    scene = replace(
        scene, face_material=np.zeros(len(scene.faces), np.int32), materials=[scene.materials[0]]
    )
    painted = _paint_semantic_as_texture(scene, rng)
    # write the painted mesh as NAME.semantic.glb and the real appearance as NAME.glb
    io.write_scene(painted, tmp_path / "p")
    io.write_scene(scene, tmp_path / "a")
    d = tmp_path / "scene"
    d.mkdir()
    shutil.copy(tmp_path / "p" / "tiny.glb", d / "tiny.semantic.glb")
    shutil.copy(tmp_path / "a" / "tiny.semantic.txt", d / "tiny.semantic.txt")
    if with_appearance:
        shutil.copy(tmp_path / "a" / "tiny.glb", d / "tiny.glb")
    sem = glb_read.read_glb(d / "tiny.semantic.glb", "y")
    assert sem.vertex_colors is None and sem.materials[0].texture is not None
    loaded = io.load_scene(d)
    np.testing.assert_array_equal(loaded.face_instance, scene.face_instance)
    assert loaded.meta["semantic_pairing"] == "index"
    assert loaded.meta["appearance"] == ("glb" if with_appearance else "semantic")
    assert {i: x.category for i, x in loaded.instances.items()} == {
        i: x.category for i, x in scene.instances.items()
    }
    if not with_appearance:  # appearance is the painted texture itself
        np.testing.assert_array_equal(loaded.materials[0].texture, painted.materials[0].texture)


def test_different_triangulation_pairs_by_nearest_centroid(tmp_path: Path) -> None:
    scene = make_scene(2)
    io.write_scene(scene, tmp_path)
    # semantic mesh: the same triangles plus a far-away extra triangle of an unlisted colour,
    # shuffled, so neither count nor order match the appearance mesh
    rng = np.random.default_rng(0)
    order = canonical(scene)
    perm = rng.permutation(len(scene.faces))
    faces = scene.faces[order][perm]
    verts = np.concatenate([scene.vertices, [[50, 50, 50], [51, 50, 50], [50, 51, 50]]]).astype(
        np.float32
    )
    faces = np.concatenate([faces, [[len(verts) - 3, len(verts) - 2, len(verts) - 1]]]).astype(
        np.int32
    )
    ids = np.append(scene.face_instance[order][perm], 0).astype(np.int32)
    sem = Scene(
        name="tiny",
        vertices=verts,
        faces=faces,
        face_instance=ids,
        instances=scene.instances,
        face_material=np.zeros(len(faces), np.int32),
        materials=[Material(np.zeros(3, np.uint8))],
    )
    io.write_scene(sem, tmp_path / "sem")
    shutil.copy(tmp_path / "sem" / "tiny.semantic.glb", tmp_path / "tiny.semantic.glb")
    loaded = io.load_scene(tmp_path)
    assert loaded.meta["semantic_pairing"] == "nearest"
    np.testing.assert_array_equal(loaded.face_instance, scene.face_instance[order])


def test_unlisted_colour_maps_to_zero_and_empty_instances_are_recorded(tmp_path: Path) -> None:
    scene = make_scene(4)
    io.write_scene(scene, tmp_path)
    txt = tmp_path / "tiny.semantic.txt"
    lines = txt.read_text().splitlines()
    chair = next(i for i, x in scene.instances.items() if x.category == "chair")
    lines = [ln for ln in lines if not ln.startswith(f"{chair},")]
    lines.append('99,ABCDEF,"ghost",4')  # listed, owns no triangles
    txt.write_text("\n".join(lines) + "\n")
    loaded = io.load_scene(tmp_path / "tiny.glb")
    order = canonical(scene)
    expect = scene.face_instance[order].copy()
    expect[expect == chair] = 0
    np.testing.assert_array_equal(loaded.face_instance, expect)
    assert chair not in loaded.instances and 99 not in loaded.instances
    assert loaded.meta["empty_instances"] == [99]
    assert loaded.meta["unknown_color_faces"] == int((scene.face_instance == chair).sum())


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("vertex_colors", [False, True])
def test_write_load_round_trip_is_lossless(tmp_path: Path, vertex_colors: bool) -> None:
    scene = make_scene(5, vertex_colors=vertex_colors)
    assert io.write_scene(scene, tmp_path / "out") == tmp_path / "out"
    loaded = io.load_scene(tmp_path / "out")
    order = canonical(scene)
    assert loaded.name == scene.name
    # geometry: the same triangles, exactly, in the canonical (material-grouped) order
    np.testing.assert_array_equal(loaded.vertices[loaded.faces], scene.vertices[scene.faces[order]])
    np.testing.assert_array_equal(loaded.face_instance, scene.face_instance[order])
    assert loaded.instances.keys() == scene.instances.keys()
    for iid, ins in scene.instances.items():
        got = loaded.instances[iid]
        assert (got.category, got.region, got.color) == (ins.category, ins.region, ins.color)
        np.testing.assert_allclose(got.bounds_min, ins.bounds_min, atol=1e-6)
        np.testing.assert_allclose(got.bounds_max, ins.bounds_max, atol=1e-6)
        np.testing.assert_allclose(got.centroid, ins.centroid, atol=1e-5)
    # appearance
    used = sorted(set(scene.face_material.tolist()))
    assert len(loaded.materials) == len(used)
    for new, old in enumerate(used):
        a, b = loaded.materials[new], scene.materials[old]
        assert a.name == b.name
        if b.texture is None:
            assert a.texture is None
        else:
            np.testing.assert_array_equal(a.texture, b.texture)
    np.testing.assert_array_equal(
        loaded.face_material, np.searchsorted(used, scene.face_material[order])
    )
    if vertex_colors:
        assert loaded.uvs is None
        np.testing.assert_array_equal(
            loaded.vertex_colors[loaded.faces], scene.vertex_colors[scene.faces[order]]
        )
    else:
        assert loaded.vertex_colors is None
        tex = np.array([m.texture is not None for m in scene.materials])[scene.face_material[order]]
        np.testing.assert_array_equal(
            loaded.uvs[loaded.faces][tex], scene.uvs[scene.faces[order]][tex]
        )
        flat = [m for m in loaded.materials if m.texture is None]
        assert [m.color.tolist() for m in flat] == [[200, 40, 30]]


def test_same_scene_gives_byte_identical_files_and_rewrite_is_identical(tmp_path: Path) -> None:
    io.write_scene(make_scene(6), tmp_path / "a")
    io.write_scene(make_scene(6), tmp_path / "b")
    assert file_hashes(tmp_path / "a", "tiny") == file_hashes(tmp_path / "b", "tiny")
    io.write_scene(io.load_scene(tmp_path / "a"), tmp_path / "c")
    assert file_hashes(tmp_path / "c", "tiny") == file_hashes(tmp_path / "a", "tiny")
    io.write_scene(make_scene(7), tmp_path / "d")  # other geometry: other glb bytes (same txt)
    ha, hd = file_hashes(tmp_path / "a", "tiny"), file_hashes(tmp_path / "d", "tiny")
    assert ha[0] != hd[0] and ha[1] != hd[1] and ha[2] == hd[2]
    assert not list((tmp_path / "a").glob("*.tmp"))  # atomic writes leave no temp files


def test_written_glb_is_valid_gltf(tmp_path: Path) -> None:
    io.write_scene(make_scene(8), tmp_path)
    data = (tmp_path / "tiny.glb").read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20 : 20 + jlen])
    assert jtype == b"JSON" and jlen % 4 == 0
    for view in doc["bufferViews"]:
        assert view["byteOffset"] % 4 == 0
    for acc in doc["accessors"]:
        if "min" in acc:  # POSITION bounds are required by the spec
            assert len(acc["min"]) == 3
    assert doc["images"] and all(im["mimeType"] == "image/png" for im in doc["images"])


def test_native_reader_agrees_with_trimesh(tmp_path: Path) -> None:
    io.write_scene(make_scene(9), tmp_path)
    for f in ("tiny.glb", "tiny.semantic.glb"):
        a = glb_read.read_glb(tmp_path / f, "y", reader="native")
        b = glb_read.read_glb(tmp_path / f, "y", reader="trimesh")
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
        np.testing.assert_array_equal(a.face_material, b.face_material)
        np.testing.assert_array_equal(glb_read.face_colors(a), glb_read.face_colors(b))
        if a.uvs is not None:
            np.testing.assert_allclose(a.uvs, b.uvs, atol=1e-6)  # trimesh flips v twice


def test_up_z_rotates_into_y_up(tmp_path: Path) -> None:
    scene = make_scene(10)
    io.write_scene(scene, tmp_path)
    y = io.load_scene(tmp_path)
    z = io.load_scene(tmp_path, up="z")
    # a z-up file's (x, y, z) is (x, -z, y) in y-up coordinates
    np.testing.assert_allclose(
        z.vertices, np.stack([y.vertices[:, 0], y.vertices[:, 2], -y.vertices[:, 1]], 1)
    )


# --------------------------------------------------------------------------- bad input


def test_path_resolution(tmp_path: Path) -> None:
    io.write_scene(make_scene(11), tmp_path)
    for f in FILES:
        assert io.find_scene_files(tmp_path / f.format(n="tiny")).name == "tiny"
    io.write_scene(make_scene(11, name="other"), tmp_path)
    with pytest.raises(SimViewError, match="exactly one"):
        io.load_scene(tmp_path)
    with pytest.raises(SimViewError, match="not found"):
        io.load_scene(tmp_path / "missing")
    (tmp_path / "other.semantic.glb").unlink()
    with pytest.raises(SimViewError, match="missing .*other.semantic.glb"):
        io.load_scene(tmp_path / "other.glb")
    (tmp_path / "notes.md").write_text("x")
    with pytest.raises(SimViewError, match="not a scene file"):
        io.load_scene(tmp_path / "notes.md")


@pytest.mark.parametrize(
    "garble",
    [
        lambda b: b"not a glb at all",
        lambda b: b[: len(b) // 2],  # truncated
        lambda b: b[:20] + b"\xff" * 40 + b[60:],  # broken JSON
        lambda b: b"",
    ],
)
def test_garbled_glb_is_one_clear_error(tmp_path: Path, garble) -> None:
    io.write_scene(make_scene(12), tmp_path)
    p = tmp_path / "tiny.semantic.glb"
    p.write_bytes(garble(p.read_bytes()))
    with pytest.raises(SimViewError, match=r"cannot read .*tiny\.semantic\.glb"):
        io.load_scene(tmp_path)


def test_writer_rejects_inconsistent_scenes(tmp_path: Path) -> None:
    scene = make_scene(13)
    a, b = sorted(scene.instances)[:2]
    clash = dict(scene.instances)
    clash[b] = replace(clash[b], color=clash[a].color)
    with pytest.raises(SimViewError, match="share the colour"):
        io.write_scene(replace(scene, instances=clash), tmp_path)
    missing = {k: v for k, v in scene.instances.items() if k != a}
    with pytest.raises(ValueError, match="without an Instance"):
        io.write_scene(replace(scene, instances=missing), tmp_path)
    with pytest.raises(SimViewError, match="file name"):
        io.write_scene(replace(scene, name="../x"), tmp_path)
    assert not list(tmp_path.iterdir())  # nothing half-written


# --------------------------------------------------------------------------- summary + CLI


def test_floor_area_counts_up_facing_floor_only() -> None:
    scene = make_scene(14)
    s = io.summarize_scene(scene)
    assert s.floor_area_m2 == pytest.approx(30.0)  # the 6 m x 5 m slab's top
    assert s.instances_per_category == {"floor": 1, "chair": 1, 'table, "dining"': 1, "plant": 1}
    assert s.triangles == len(scene.faces)


def test_instance_colours_are_distinct() -> None:
    cols = {instance_color(i) for i in range(1, 5000)}
    assert len(cols) == 4999 and "000000" not in cols


def _room(tmp_path: Path) -> Path:
    b = MeshBuilder("room")
    m = b.add_material(Material(np.array([180, 180, 170], np.uint8)))
    red = b.add_material(Material(np.array([200, 20, 30], np.uint8)))
    f, w, c, ch = (b.add_instance(x) for x in ("floor", "wall", "ceiling", "chair"))
    b.add_box((0, -0.05, 0), (6, 0.1, 5), f, m)
    b.add_box((0, 2.55, 0), (6, 0.1, 5), c, m)
    for cx, cz, sx, sz in [
        (3.05, 0, 0.1, 5),
        (-3.05, 0, 0.1, 5),
        (0, 2.55, 6, 0.1),
        (0, -2.55, 6, 0.1),
    ]:
        b.add_box((cx, 1.25, cz), (sx, 2.5, sz), w, m)
    b.add_box((0, 0.45, -1.5), (0.5, 0.9, 0.5), ch, red)
    return io.write_scene(b.build(), tmp_path / "room")


def test_cli_info_and_render(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    from simview.cli.main import main

    d = _room(tmp_path)
    assert main(["scene", "info", str(d)]) == 0
    out = capsys.readouterr().out
    assert "floor area 30.0 m^2" in out and "chair" in out
    rgb, dep, ins = tmp_path / "v.png", tmp_path / "d.png", tmp_path / "i.png"
    args = ["scene", "render", str(d), "--position", "0,1.2,1.5", "--yaw", "0", "--size", "64x48"]
    assert main([*args, "--out", str(rgb), "--depth", str(dep), "--instances", str(ins)]) == 0
    assert Image.open(rgb).size == (64, 48)
    depth = np.asarray(Image.open(dep))
    assert depth.dtype == np.uint16
    # the centre rays hit the far wall's inner face at z = -2.5: 4.0 m from z = 1.5
    assert np.all(np.abs(depth[23:25, 31:33].astype(int) - 4000) <= 1)
    colours = {tuple(c) for c in np.asarray(Image.open(ins)).reshape(-1, 3)}
    scene = io.load_scene(d)
    chair = scene.instances[scene.ids_of(["chair"])[0]].color
    assert (int(chair[:2], 16), int(chair[2:4], 16), int(chair[4:], 16)) in colours


@pytest.mark.parametrize(
    ("position", "message"),
    [
        ("0,9,0", "outside the scene bounds"),
        ("0,0.45,-1.5", "inside geometry"),
        ("3.05,1,0", "inside"),
    ],
)
def test_cli_render_refuses_bad_poses(tmp_path: Path, capsys, position: str, message: str) -> None:
    from simview.cli.main import main

    d = _room(tmp_path)
    rc = main(
        [
            "scene",
            "render",
            str(d),
            "--position",
            position,
            "--yaw",
            "90",
            "--size",
            "32x24",
            "--out",
            str(tmp_path / "x.png"),
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_txt_that_matches_no_glb_colour_is_one_clear_error(tmp_path: Path) -> None:
    scene = make_scene(4)
    io.write_scene(scene, tmp_path)
    txt = tmp_path / "tiny.semantic.txt"
    lines = txt.read_text().splitlines()
    # every colour of the txt replaced by one that no triangle has
    rewritten = [lines[0]] + [
        f"{ln.split(',')[0]},{i + 1:06X}," + ",".join(ln.split(",")[2:])
        for i, ln in enumerate(lines[1:])
    ]
    txt.write_text("\n".join(rewritten) + "\n")
    with pytest.raises(SimViewError, match="do not belong together"):
        io.load_scene(tmp_path)
