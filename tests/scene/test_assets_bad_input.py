"""Bad furniture libraries, made by hand: skipped with one warning naming the entry, no crash.

Also the pieces that need no real library: the properties parser, the OBJ / MTL reader, the
Sweet Home 3D normalisation, the ``.deb`` reader and the fetch errors.
"""

from __future__ import annotations

import io
import logging
import os
import subprocess
import sys
import tarfile
import zipfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from simview.errors import SimViewError
from simview.scene.assets import fetch
from simview.scene.assets.catalog import CatalogEntry, load_catalog, parse_properties, read_library
from simview.scene.assets.library import FurnitureLibrary
from simview.scene.assets.models import normalized_vertices
from simview.scene.assets.obj import ObjError, parse_mtl, parse_obj
from simview.scene.generate import HomeConfig, generate_home
from simview.scene.hm3d_io import write_scene

CUBE = """mtllib m.mtl
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
usemtl wood
f 1/1 2/2 3/3 4/4
f 5/1 6/2 7/3 8/4
f 1/1 2/2 6/3 5/4
usemtl fabric
f 4/1 3/2 7/3 8/4
f 1/1 4/2 8/3 5/4
f 2/1 3/2 7/3 6/4
"""
MTL = "newmtl wood\nKd 0.5 0.3 0.1\nnewmtl fabric\nKd 0.2 0.2 0.8\nmap_Kd tex.png\n"


def _png() -> bytes:
    buf = io.BytesIO()
    Image.fromarray(np.full((8, 8, 3), 200, np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _entry(n: int, cid: str, folder: str, w: float = 50, d: float = 50, h: float = 80) -> str:
    return (
        f"id#{n}={cid}\nname#{n}=Piece {n}\ncategory#{n}=Living room\n"
        f"model#{n}=/{folder}/m.obj\nwidth#{n}={w}\ndepth#{n}={d}\nheight#{n}={h}\n"
        f"creator#{n}=Someone\n"
    )


def _library(path: Path, entries: list[tuple[str, str, dict[str, bytes]]], extra: str = "") -> Path:
    """A .sh3f with one model folder per entry: (catalog id, folder, files of that folder)."""
    props = "name=Test library\nlicense=Public domain\n"
    with zipfile.ZipFile(path, "w") as z:
        for n, (cid, folder, files) in enumerate(entries, start=1):
            props += _entry(n, cid, folder)
            for name, data in files.items():
                z.writestr(f"{folder}/{name}", data)
        z.writestr("PluginFurnitureCatalog.properties", props + extra)  # later keys win
    return path


GOOD = {"m.obj": CUBE.encode(), "m.mtl": MTL.encode(), "tex.png": _png()}


def test_properties_escapes_unicode_and_continuations() -> None:
    text = (
        "# comment\n! also a comment\n"
        "name#1 = Caf\\u00e9 table\n"
        "tags#1:one, two\n"
        "long#1=first \\\n    second\n"
        "path\\ with\\ spaces=a\\tb\\\\c\n"
        "empty=\n"
        "bare key\n"
    )
    p = parse_properties(text)
    assert p["name#1"] == "Café table"
    assert p["tags#1"] == "one, two"
    assert p["long#1"] == "first second"
    assert p["path with spaces"] == "a\tb\\c"
    assert p["empty"] == "" and p["bare"] == "key"


def test_obj_and_mtl_are_read() -> None:
    m = parse_obj(CUBE)
    assert m.faces.shape == (12, 3) and m.material_names == ("wood", "fabric")
    assert Counter(m.face_material.tolist()) == {0: 6, 1: 6}
    mtl = parse_mtl(MTL + "newmtl glass\nd 0.1\nnewmtl opts\nmap_Kd -s 1 1 1 wood 2.jpg\n")
    assert mtl["fabric"].texture == "tex.png" and mtl["wood"].kd == (0.5, 0.3, 0.1)
    assert mtl["glass"].opacity == 0.1 and mtl["opts"].texture == "wood 2.jpg"
    with pytest.raises(ObjError):
        parse_obj("v 0 0 0\nf 1 2 3\n")
    with pytest.raises(ObjError):
        parse_obj("v 0 0 0\n")
    # negative indices count back from the last vertex
    assert parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n").faces.shape == (1, 3)


def test_normalisation_rotates_then_scales_to_the_catalog_box() -> None:
    pts = np.array([[0, 0, 0], [2, 0, 0], [2, 4, 0], [0, 4, 6]], float) + 10
    e = CatalogEntry(
        "L", 1, "L#x", "x", "c", (), "x.obj", 50.0, 30.0, 80.0, 0.0,
        (1, 0, 0, 0, 0, 1, 0, -1, 0),  # a z-up model turned y-up, as Sweet Home 3D stores it
        False, "", "",
    )  # fmt: skip
    v = normalized_vertices(pts, e)
    lo, hi = v.min(0), v.max(0)
    np.testing.assert_allclose(hi - lo, [0.5, 0.8, 0.3])
    np.testing.assert_allclose([lo[1], lo[0] + hi[0], lo[2] + hi[2]], 0, atol=1e-12)
    # the model's +z (the 6-unit extent) became height: the tallest point is the one at z = 6
    assert np.argmax(v[:, 1]) == 3


def test_bad_library_files_are_skipped_with_one_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    (tmp_path / "NotAZip.sh3f").write_bytes(b"PK\x03\x04 garbage" * 10)
    with zipfile.ZipFile(tmp_path / "NoCatalog.sh3f", "w") as z:
        z.writestr("readme.txt", "hello")
    _library(
        tmp_path / "Mixed.sh3f",
        [("T#good", "good", GOOD), ("T#huge", "huge", GOOD), ("T#nomodel", "gone", {})],
        extra="width#2=-40\nheight#2=nan\n",  # impossible sizes; entry 3's OBJ is missing
    )
    with caplog.at_level(logging.WARNING):
        libs = load_catalog(tmp_path)
    assert [lib.name for lib in libs] == ["Mixed"]
    assert [e.id for e in libs[0].entries] == ["T#good"]
    msgs = [r.getMessage() for r in caplog.records]
    for name in ("NotAZip.sh3f", "NoCatalog.sh3f", "T#huge", "T#nomodel"):
        assert sum(name in m for m in msgs) == 1, (name, msgs)


def test_corrupt_models_and_textures_are_skipped_with_one_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    lib_dir = tmp_path / "lib"
    lib_dir.mkdir()
    bad_obj = {**GOOD, "m.obj": b"v 0 0 0\nf 1 2 9\n"}
    no_tex = {k: v for k, v in GOOD.items() if k != "tex.png"}
    bad_tex = {**GOOD, "tex.png": b"\x89PNG\r\n\x1a\n truncated"}
    no_mtl = {k: v for k, v in GOOD.items() if k != "m.mtl"}
    _library(
        lib_dir / "T.sh3f",
        [
            ("Blend Swap CC-0#toiletsUnit", "a", bad_obj),
            ("Blend Swap CC-BY#toilets_unit_jay_hardy", "b", no_tex),
            ("Blend Swap CC-BY#modernToilet", "c", bad_tex),
            ("Scopia#maceta", "d", no_mtl),
            ("Scopia#ficus", "e", GOOD),
        ],
    )
    library = FurnitureLibrary(lib_dir, tmp_path / "cache")
    with caplog.at_level(logging.WARNING):
        for e in library.libraries[0].entries:
            library.model(e)
            library.model(e)  # asked twice, warned once
    msgs = [r.getMessage() for r in caplog.records]
    bad = ["toiletsUnit", "toilets_unit_jay_hardy", "modernToilet", "maceta"]
    for name in bad:
        assert sum(name in m for m in msgs) == 1, (name, msgs)
    assert not any("ficus" in m for m in msgs)
    got = library.model(library.by_id["Scopia#ficus"])
    assert got is not None and got.textures[1] is not None and got.textures[0] is None
    np.testing.assert_allclose(
        got.vertices.max(0) - got.vertices.min(0), [0.5, 0.8, 0.5], atol=1e-6
    )


def test_a_home_generates_from_a_broken_little_library(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    lib_dir = tmp_path / "lib"
    lib_dir.mkdir()
    bad_obj = {**GOOD, "m.obj": b"this is not an OBJ"}
    _library(
        lib_dir / "T.sh3f",
        [
            ("Blend Swap CC-0#toiletsUnit", "a", bad_obj),
            ("Blend Swap CC-BY#modernToilet", "b", GOOD),
            ("Scopia#ficus", "c", GOOD),
            ("Blend Swap CC-0#couch", "d", GOOD),
        ],
    )
    (lib_dir / "Junk.sh3f").write_bytes(b"not a zip at all")
    library = FurnitureLibrary(lib_dir, tmp_path / "cache")
    cfg = HomeConfig(
        min_rooms=3, max_rooms=3, min_area=40.0, max_area=60.0, texture_size=64, furniture="sh3d"
    )
    with caplog.at_level(logging.WARNING):
        scene = generate_home(0, cfg, library=library)
    counts = Counter(i.category for i in scene.instances.values())
    assert counts["toilet"] >= 1 and counts["plant"] >= 3  # the cube models and procedural ones
    credits = {c["id"] for c in scene.meta["attribution"]}  # type: ignore[union-attr]
    assert "Blend Swap CC-0#toiletsUnit" not in credits and credits <= {
        "Blend Swap CC-BY#modernToilet",
        "Scopia#ficus",
        "Blend Swap CC-0#couch",
    }
    msgs = [r.getMessage() for r in caplog.records]
    assert sum("toiletsUnit" in m for m in msgs) == 1
    assert sum("Junk.sh3f" in m for m in msgs) == 1
    out = write_scene(scene, tmp_path / "home")
    assert "Scopia#ficus" in (out / "ATTRIBUTION.txt").read_text()


def test_no_library_with_sh3d_is_one_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SIMVIEW_ASSETS", str(tmp_path / "empty"))
    with pytest.raises(SimViewError, match="simview assets fetch"):
        generate_home(0, HomeConfig(furniture="sh3d"))
    env = {**os.environ, "SIMVIEW_ASSETS": str(tmp_path / "empty"), "SIMVIEW_MALLOC_TUNING": "0"}
    r = subprocess.run(
        [sys.executable, "-m", "simview", "scene", "generate", "--furniture", "sh3d",
         "--out", str(tmp_path / "out")],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "simview assets fetch" in r.stderr and "Traceback" not in r.stderr


def test_an_unknown_furniture_is_refused() -> None:
    with pytest.raises(SimViewError, match="furniture"):
        HomeConfig(furniture="ikea")


def _deb(members: dict[str, bytes]) -> bytes:
    out = b"!<arch>\n"
    for name, data in members.items():
        head = f"{name + '/':<16}{0:<12}{0:<6}{0:<6}{100644:<8}{len(data):<10}`\n"
        out += head.encode() + data + (b"\n" if len(data) % 2 else b"")
    return out


def _data_tar(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz") as tar:
        for name, data in files.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def test_the_deb_is_read_without_dpkg(tmp_path: Path) -> None:
    data = _data_tar(
        {
            "./usr/share/sweethome3d/furniture/A.sh3f": b"zip A",
            "./usr/share/doc/readme": b"doc",
            "../../../evil/B.sh3f": b"zip B",  # lands in dest by its file name only
        }
    )
    deb = tmp_path / "sweethome3d-furniture_1.8_all.deb"
    deb.write_bytes(_deb({"debian-binary": b"2.0\n", "control.tar.xz": b"x", "data.tar.xz": data}))
    got = fetch.sh3f_from_deb(deb, tmp_path / "dest")
    assert [p.name for p in got] == ["A.sh3f", "B.sh3f"]
    assert (tmp_path / "dest" / "A.sh3f").read_bytes() == b"zip A"
    assert not (tmp_path / "evil").exists()
    files = fetch.fetch_library(tmp_path, tmp_path / "root")  # --from a directory with the .deb
    assert [p.name for p in files] == ["A.sh3f", "B.sh3f"]
    assert fetch.library_present(tmp_path / "root")
    with pytest.raises(SimViewError, match="not a .deb"):
        fetch.ar_members(b"garbage")
    with pytest.raises(SimViewError, match="truncated"):
        fetch.ar_members(_deb({"data.tar.xz": data})[:-100])


def test_fetch_says_what_to_run_without_apt(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fetch.shutil, "which", lambda name: None)
    with pytest.raises(SimViewError, match="apt-get update") as e:
        fetch.fetch_library(None, tmp_path / "root")
    assert "--from" in str(e.value) and not (tmp_path / "root").exists()
    with pytest.raises(SimViewError, match="no .sh3f"):
        fetch.fetch_library(tmp_path, tmp_path / "root")


def test_fetch_from_sh3f_files_and_root_override(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = tmp_path / "downloads"
    src.mkdir()
    _library(src / "Mine.sh3f", [("T#good", "good", GOOD)])
    monkeypatch.setenv("SIMVIEW_ASSETS", str(tmp_path / "assets"))
    assert fetch.assets_root() == tmp_path / "assets"
    fetch.fetch_library(src)
    lib = read_library(fetch.library_dir() / "Mine.sh3f")
    assert lib is not None and [e.id for e in lib.entries] == ["T#good"]
