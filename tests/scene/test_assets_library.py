"""The Sweet Home 3D libraries themselves: catalog, category map, models and furnished homes.

A session fixture finds the libraries (``$SIMVIEW_ASSETS`` or ``~/.cache/simview/assets``) or
fetches them with :func:`~simview.scene.assets.fetch.fetch_library` into a temporary root; when
they cannot be fetched the tests are skipped, except under ``CI`` where that is a failure.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.scene.assets.categories import GOAL_ROLES, ROLES
from simview.scene.assets.fetch import cache_dir, fetch_library, library_dir, library_present
from simview.scene.assets.library import FurnitureLibrary
from simview.scene.generate import HomeConfig, generate_home
from simview.scene.hm3d_io import write_scene
from simview.scene.types import GOAL_CATEGORIES, STRUCTURAL, Scene

SH3D = HomeConfig(furniture="sh3d")


@pytest.fixture(scope="session")
def library_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env = os.environ.get("SIMVIEW_ASSETS")
    for root in [Path(env)] if env else [Path.home() / ".cache" / "simview" / "assets"]:
        if library_present(root):
            return root
    root = tmp_path_factory.mktemp("assets")
    try:
        fetch_library(None, root)
    except SimViewError as e:
        if os.environ.get("CI"):
            pytest.fail(f"CI must be able to fetch the furniture library: {e}")
        pytest.skip(f"the Sweet Home 3D furniture library cannot be fetched here: {e}")
    return root


@pytest.fixture(scope="session")
def library(library_root: Path) -> FurnitureLibrary:
    return FurnitureLibrary(library_dir(library_root), cache_dir(library_root))


@pytest.fixture(scope="session")
def home(library: FurnitureLibrary) -> Scene:
    return generate_home(0, SH3D, library=library)


def test_catalog_reads_every_library(library: FurnitureLibrary) -> None:
    names = [lib.name for lib in library.libraries]
    assert names == ["BlendSwap-CC-0", "BlendSwap-CC-BY", "KatorLegaz", "Reallusion", "Scopia"]
    assert sum(len(lib.entries) for lib in library.libraries) >= 780
    e = library.by_id["Blend Swap CC-0#armchair"]
    assert (e.name, e.category, e.width, e.depth, e.height) == (
        "Armchair",
        "Office",
        59.4,
        62.7,
        105,
    )
    assert e.model == "blendswap-cc-0/armchair/armchair.obj" and e.creator == "Absfrm"
    assert "seat" in e.tags and not e.door_or_window
    assert library.by_id["Scopia#wall-flat-tv"].elevation == 100.0
    assert library.by_id["Scopia#chair"].model_rotation != (1, 0, 0, 0, 1, 0, 0, 0, 1)
    assert any(e.door_or_window for lib in library.libraries for e in lib.entries)
    licenses = {lib.name: lib.license for lib in library.libraries}
    assert licenses["BlendSwap-CC-0"] == "Public domain"
    assert "©" in licenses["KatorLegaz"]  # a Latin-1 catalog decoded as Java does


def test_every_mapped_id_is_in_the_library(library: FurnitureLibrary) -> None:
    missing = [(r.name, i) for r in ROLES.values() for i in r.ids if i not in library.by_id]
    assert missing == []


def test_goal_categories_have_three_models_that_load(library: FurnitureLibrary) -> None:
    assert set(GOAL_ROLES) == set(GOAL_CATEGORIES)
    for cat, roles in GOAL_ROLES.items():
        loaded = 0
        for role in roles:
            assert ROLES[role].category == cat
            for e in library.roles[role]:
                if loaded < 3 and library.model(e) is not None:
                    loaded += 1
        assert loaded >= 3, cat


def test_a_model_is_placed_as_sweet_home_3d_places_it(library: FurnitureLibrary) -> None:
    for cid in ("Blend Swap CC-0#couch", "Scopia#chair", "Scopia#armchair1"):
        e = library.by_id[cid]
        m = library.model(e)
        assert m is not None
        lo, hi = m.vertices.min(0), m.vertices.max(0)
        np.testing.assert_allclose(
            hi - lo, [e.width / 100, e.height / 100, e.depth / 100], atol=1e-4
        )
        np.testing.assert_allclose([lo[1], (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2], 0, atol=1e-4)
        assert m.uvs.shape == (len(m.vertices), 2) and m.faces.max() < len(m.vertices)
    # a sofa's seat is in front (+z) of its back: more of its height is at -z
    m = library.model(library.by_id["Blend Swap CC-0#couch"])
    assert m is not None
    tall = m.vertices[:, 1] > 0.7 * m.vertices[:, 1].max()
    assert m.vertices[tall, 2].mean() < 0


def _furniture(scene: Scene) -> list[tuple[int, str, int, np.ndarray, np.ndarray]]:
    return [
        (i, ins.category, ins.region, np.array(ins.bounds_min), np.array(ins.bounds_max))
        for i, ins in scene.instances.items()
        if ins.category not in STRUCTURAL
    ]


def test_home_has_the_goal_objects_and_real_models(home: Scene) -> None:
    counts = Counter(ins.category for ins in home.instances.values())
    for cat, n in HomeConfig().min_goal_counts:
        assert counts[cat] >= n, cat
    assert home.meta["furniture"] == "sh3d"
    credits = home.meta["attribution"]
    assert isinstance(credits, list) and len(credits) >= 10
    assert all(c["license"] and c["id"] for c in credits)
    assert any(m.texture is not None and m.name.startswith("sh3d:") for m in home.materials)


def test_every_piece_stands_inside_its_room_on_the_floor(home: Scene) -> None:
    rooms = {r["index"]: r["rect"] for r in home.meta["rooms"]}  # type: ignore[union-attr,index]
    for iid, cat, region, lo, hi in _furniture(home):
        x0, z0, x1, z1 = rooms[region]
        assert x0 - 1e-3 <= lo[0] and hi[0] <= x1 + 1e-3, (iid, cat)
        assert z0 - 1e-3 <= lo[2] and hi[2] <= z1 + 1e-3, (iid, cat)
        assert lo[1] >= -1e-3 and hi[1] <= 2.6, (iid, cat)
    on_floor = [lo[1] for _, cat, _, lo, _ in _furniture(home) if cat in ("bed", "couch", "toilet")]
    assert on_floor and max(on_floor) < 0.01  # resting on the floor, not floating


def test_footprints_do_not_interpenetrate(home: Scene) -> None:
    pieces = [p for p in _furniture(home) if p[1] != "rug"]
    eps = 2e-3
    clashes = []
    for k, (a, ca, _, alo, ahi) in enumerate(pieces):
        for b, cb, _, blo, bhi in pieces[k + 1 :]:
            if np.all(alo < bhi - eps) and np.all(ahi > blo + eps):
                clashes.append((a, ca, b, cb))
    assert clashes == []


def test_dining_chairs_are_one_model(home: Scene, library: FurnitureLibrary) -> None:
    kitchen = [r["index"] for r in home.meta["rooms"] if r["kind"] == "kitchen"]  # type: ignore[index,union-attr]
    if not kitchen:
        pytest.skip("this home has no kitchen")
    chairs = [i for i, c, r, _, _ in _furniture(home) if c == "chair" and r == kitchen[0]]
    assert len(chairs) >= 4
    mats = {
        tuple(
            sorted(
                {
                    home.materials[m].name
                    for m in np.unique(home.face_material[home.face_instance == i])
                }
            )
        )
        for i in chairs
    }
    assert len(mats) == 1  # one model, so one set of materials


def _digest(d: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def test_same_seed_same_files_with_attribution(
    library: FurnitureLibrary, home: Scene, tmp_path: Path
) -> None:
    t = time.perf_counter()
    again = generate_home(0, SH3D, library=library)
    seconds = time.perf_counter() - t
    write_scene(home, tmp_path / "a")
    write_scene(again, tmp_path / "b")
    a, b = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert a == b and "ATTRIBUTION.txt" in a
    text = (tmp_path / "a" / "ATTRIBUTION.txt").read_text()
    assert "Public domain" in text or "Creative Commons" in text
    assert seconds < 60  # a home generates in seconds once the models are converted


@pytest.mark.slow
def test_every_mapped_model_loads(library: FurnitureLibrary) -> None:
    failed = [e.id for es in library.roles.values() for e in es if library.model(e) is None]
    assert failed == []


@pytest.mark.slow
def test_a_fresh_cache_converts_to_the_same_home(library_root: Path, tmp_path: Path) -> None:
    fresh = FurnitureLibrary(library_dir(library_root), tmp_path / "cache")
    warm = FurnitureLibrary(library_dir(library_root), cache_dir(library_root))
    write_scene(generate_home(3, SH3D, library=fresh), tmp_path / "a")
    write_scene(generate_home(3, SH3D, library=warm), tmp_path / "b")
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    assert any((tmp_path / "cache").glob("*.npz"))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 5])
def test_more_homes_keep_the_invariants(library: FurnitureLibrary, seed: int) -> None:
    h = generate_home(seed, SH3D, library=library)
    test_every_piece_stands_inside_its_room_on_the_floor(h)
    test_footprints_do_not_interpenetrate(h)
