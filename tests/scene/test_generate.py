"""Tests of the procedural home generator (simview/scene/generate.py)."""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np
import pytest
from scipy import ndimage

from simview.errors import SimViewError
from simview.scene.generate import HomeConfig, generate_home
from simview.scene.types import GOAL_CATEGORIES, STRUCTURAL, Scene

MINIMUM = {"bed": 1, "toilet": 1, "chair": 3, "couch": 3, "tv": 3, "plant": 3}


@pytest.fixture(scope="module")
def home0() -> Scene:
    return generate_home(0)


def _counts(scene: Scene) -> Counter[str]:
    return Counter(ins.category for ins in scene.instances.values())


def _boxes(
    scene: Scene, cats: set[str] | None = None, exclude: set[str] | None = None
) -> list[tuple[int, str, np.ndarray, np.ndarray]]:
    out = []
    for iid, ins in sorted(scene.instances.items()):
        if cats is not None and ins.category not in cats:
            continue
        if exclude is not None and ins.category in exclude:
            continue
        out.append((iid, ins.category, np.array(ins.bounds_min), np.array(ins.bounds_max)))
    return out


def _overlap(alo: np.ndarray, ahi: np.ndarray, blo: np.ndarray, bhi: np.ndarray) -> np.ndarray:
    """(3,) overlap length per axis (negative = separated)."""
    return np.minimum(ahi, bhi) - np.maximum(alo, blo)


def _check_home(scene: Scene) -> None:
    counts = _counts(scene)
    for cat, n in MINIMUM.items():
        assert counts[cat] >= n, (scene.name, cat, counts[cat])
    distractors = {c for c in counts if c not in GOAL_CATEGORIES and c not in STRUCTURAL}
    assert len(distractors) >= 5, distractors
    floors = _boxes(scene, {"floor"})
    assert 3 <= len(floors) <= 6
    area = sum((hi[0] - lo[0]) * (hi[2] - lo[2]) for _, _, lo, hi in floors)
    assert 50.0 <= area <= 150.0
    assert area == pytest.approx(scene.meta["floor_area"], rel=1e-4)
    assert len(scene.faces) < 300_000
    assert len(scene.materials) < 150
    tex_bytes = sum(m.texture.nbytes for m in scene.materials if m.texture is not None)
    assert tex_bytes < 40e6
    # every instance (goal categories included) has triangles and a unique id; regions are rooms
    per_id = np.bincount(scene.face_instance, minlength=max(scene.instances) + 1)
    for iid, ins in scene.instances.items():
        assert per_id[iid] >= 1
        assert 0 <= ins.region < len(floors)
    assert set(np.unique(scene.face_instance)) == set(scene.instances)
    # instance colours are unique (the semantic mesh must separate every instance)
    assert len({ins.color for ins in scene.instances.values()}) == len(scene.instances)


@pytest.mark.parametrize("seed", [0, 7])
def test_home_satisfies_the_ranges(seed: int, home0: Scene) -> None:
    scene = home0 if seed == 0 else generate_home(seed)
    assert scene.name == f"home-{seed:04d}"
    _check_home(scene)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 11, 42, 1234])
def test_more_seeds_satisfy_the_ranges(seed: int) -> None:
    scene = generate_home(seed)
    _check_home(scene)
    _check_no_intersections(scene)
    _check_free_space_connected(scene)


def test_same_seed_gives_identical_arrays(home0: Scene) -> None:
    again = generate_home(0)
    for attr in ("vertices", "faces", "face_instance", "face_material", "uvs"):
        a, b = getattr(home0, attr), getattr(again, attr)
        assert a.dtype == b.dtype and np.array_equal(a, b), attr
    assert home0.instances == again.instances
    assert len(home0.materials) == len(again.materials)
    for ma, mb in zip(home0.materials, again.materials, strict=True):
        assert ma.name == mb.name and np.array_equal(ma.color, mb.color)
        assert (ma.texture is None) == (mb.texture is None)
        if ma.texture is not None:
            assert np.array_equal(ma.texture, mb.texture)


def test_different_seeds_differ(home0: Scene) -> None:
    other = generate_home(7)
    assert other.vertices.shape != home0.vertices.shape or not np.array_equal(
        other.vertices, home0.vertices
    )


def _check_no_intersections(scene: Scene, tol: float = 0.005, stack_tol: float = 0.015) -> None:
    furniture = _boxes(scene, exclude=set(STRUCTURAL))
    structure = _boxes(scene, {"wall", "door"})
    for iid, cat, lo, hi in furniture:
        for sid, scat, slo, shi in structure:
            ov = _overlap(lo, hi, slo, shi)
            assert not np.all(ov > tol), f"{cat} {iid} intersects {scat} {sid} by {ov}"
    # furniture against furniture: allowed only when one stands on the other (tiny y overlap:
    # a tv on a cabinet, a lamp on a nightstand, anything on a 1 cm rug)
    for (ia, ca, alo, ahi), (ib, cb, blo, bhi) in itertools.combinations(furniture, 2):
        ov = _overlap(alo, ahi, blo, bhi)
        assert not (ov[0] > tol and ov[2] > tol and ov[1] > stack_tol), (
            f"{ca} {ia} intersects {cb} {ib} by {ov}"
        )
    lo, hi = scene.bounds
    for _, cat, blo, bhi in furniture:
        assert blo[1] >= -1e-3, cat  # nothing sinks below the floor
        assert bhi[1] <= 2.6 + 1e-3, cat


def test_no_furniture_intersects_walls_or_other_furniture(home0: Scene) -> None:
    _check_no_intersections(home0)


def _check_free_space_connected(scene: Scene, cell: float = 0.05, robot_r: float = 0.18) -> None:
    """Cast rays straight down from 1.9 m (under the door frames): a cell is free when the
    first hit is a floor; inflate obstacles by the robot radius; the largest free region must
    reach every room and hold almost all free cells."""
    from simview.render import Renderer

    r = Renderer(scene, shading=False)
    lo, hi = scene.bounds
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    zs = np.arange(lo[2] + cell / 2, hi[2], cell)
    gx, gz = np.meshgrid(xs, zs)
    origins = np.stack([gx.ravel(), np.full(gx.size, 1.9), gz.ravel()], 1)
    dirs = np.tile([0.0, -1.0, 0.0], (gx.size, 1))
    hits = r.cast(origins, dirs)
    cats = np.array(["none"] + [scene.instances[i].category for i in sorted(scene.instances)])
    index = np.zeros(max(scene.instances) + 1, np.int64)
    index[sorted(scene.instances)] = np.arange(1, len(scene.instances) + 1)
    inst = np.where(hits.face >= 0, scene.face_instance[np.maximum(hits.face, 0)], 0)
    cat = cats[index[inst]]
    floor_like = (cat == "floor") | (cat == "rug")
    free = floor_like.reshape(gx.shape)
    k = int(np.ceil(robot_r / cell))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    disk = (xx**2 + yy**2) * cell**2 <= robot_r**2
    free_c = ~ndimage.binary_dilation(~free, structure=disk)
    lab, n = ndimage.label(free_c)
    assert n >= 1
    sizes = np.bincount(lab.ravel())[1:]
    main = int(np.argmax(sizes)) + 1
    assert sizes[main - 1] >= 0.97 * sizes.sum(), "free space is split into several regions"
    regions = np.array([scene.instances[i].region if i > 0 else -1 for i in inst]).reshape(gx.shape)
    for room in {ins.region for ins in scene.instances.values() if ins.category == "floor"}:
        assert np.any((lab == main) & (regions == room)), f"room {room} is not reachable"


def test_robot_can_reach_every_room(home0: Scene) -> None:
    _check_free_space_connected(home0)


def test_doors_are_wide_and_high_enough(home0: Scene) -> None:
    doors = home0.meta["doors"]
    assert len(doors) == len(_boxes(home0, {"floor"})) - 1  # a tree of rooms
    for d in doors:
        assert d["b"] - d["a"] >= 0.9 + 0.08  # opening minus the two jambs >= 0.9 m
    for _, _, _lo, hi in _boxes(home0, {"door"}):
        assert hi[1] - 0.05 >= 2.0  # clear height under the head casing


def test_instances_of_a_category_differ(home0: Scene) -> None:
    """No two instances of a goal category are the same object moved: they differ in materials,
    triangle count or size."""
    for cat in GOAL_CATEGORIES:
        sigs = []
        for iid in home0.ids_of([cat]):
            sel = home0.face_instance == iid
            mats = tuple(sorted(Counter(home0.face_material[sel].tolist()).items()))
            ins = home0.instances[iid]
            ext = np.sort(np.round(np.array(ins.bounds_max) - np.array(ins.bounds_min), 2))
            sigs.append((mats, int(sel.sum()), tuple(ext)))
        assert len(set(sigs)) == len(sigs), cat


def test_goal_objects_stand_on_floor_or_support(home0: Scene) -> None:
    supports = _boxes(home0, exclude=set(STRUCTURAL) | set(GOAL_CATEGORIES))
    walls = _boxes(home0, {"wall"})

    def touches_wall(lo: np.ndarray, hi: np.ndarray) -> bool:
        # within 3 cm of a wall piece it overlaps in height and along the wall
        return any(np.all(_overlap(lo - 0.03, hi + 0.03, wlo, whi) > 0) for _, _, wlo, whi in walls)

    for iid, cat, lo, hi in _boxes(home0, set(GOAL_CATEGORIES)):
        if lo[1] < 0.02:
            continue  # on the floor
        under = [
            s
            for s in supports
            if abs(s[3][1] - lo[1]) < 0.01 and np.all(_overlap(lo, hi, s[2], s[3])[[0, 2]] > 0)
        ]
        on_wall = cat in ("tv", "toilet") and touches_wall(
            lo, hi
        )  # wall-mounted tv, wall-hung toilet
        assert under or on_wall, f"{cat} {iid} floats at y={lo[1]:.2f}"


def test_bad_config_and_seed_are_clear_errors() -> None:
    with pytest.raises(SimViewError):
        HomeConfig(min_rooms=2)
    with pytest.raises(SimViewError):
        HomeConfig(min_area=100, max_area=50)
    with pytest.raises(SimViewError):
        HomeConfig(door_width=(0.5, 0.8))
    with pytest.raises(SimViewError):
        generate_home(-1)


def test_config_changes_the_home() -> None:
    cfg = HomeConfig(min_rooms=5, max_rooms=5, min_area=90, max_area=100, texture_size=64)
    scene = generate_home(5, cfg)
    floors = _boxes(scene, {"floor"})
    assert len(floors) == 5
    area = sum((hi[0] - lo[0]) * (hi[2] - lo[2]) for _, _, lo, hi in floors)
    assert 90 <= area <= 100
    woods = [
        m
        for m in scene.materials
        if m.name.startswith(("wood/", "floorwood/")) and m.texture is not None
    ]
    assert woods and all(m.texture.shape[:2] == (64, 64) for m in woods)
