"""Object + context retrieval: identical objects in different surroundings (memory.context)."""

from __future__ import annotations

import numpy as np
import pytest
from memory_helpers import FakeEncoder

from simview.errors import SimViewError
from simview.memory import context as mctx
from simview.memory.store import Memory
from simview.observe.context import context_crop
from simview.observe.crops import crop_square, square_box


def twin_scene():
    """Two identical red chairs (ids 2, 3): one before a blue wall, one before a green one."""
    from simview.scene.builder import MeshBuilder
    from simview.scene.types import Material

    b = MeshBuilder("twins")
    grey = b.add_material(Material(np.array([128, 128, 128], np.uint8)))
    red = b.add_material(Material(np.array([200, 40, 40], np.uint8)))
    blue = b.add_material(Material(np.array([30, 50, 220], np.uint8)))
    green = b.add_material(Material(np.array([30, 200, 50], np.uint8)))
    floor = b.add_instance("floor", region=0)
    b.add_box((0, -0.05, 0), (8, 0.1, 8), floor, grey)
    for x in (-1.2, 1.2):
        chair = b.add_instance("chair", region=0)
        b.add_box((x, 0.45, -2.0), (0.5, 0.9, 0.5), chair, red)
    wall = b.add_instance("wall", region=0)
    b.add_box((-2.0, 1.5, -3.0), (4.0, 3.0, 0.1), wall, blue)
    b.add_box((2.0, 1.5, -3.0), (4.0, 3.0, 0.1), wall, green)
    return b.build()


def _frame(bg: tuple[int, int, int], at: tuple[int, int]) -> tuple[np.ndarray, tuple]:
    """A 120 x 160 frame: background colour, a grey floor band and one red 30 x 30 'chair'.

    The chair fills its square crop, so the tight crops of the two chairs are equal pictures.
    """
    rgb = np.zeros((120, 160, 3), np.uint8)
    rgb[:] = bg
    rgb[90:] = (128, 128, 128)
    x, y = at
    rgb[y : y + 30, x : x + 30] = (200, 40, 40)
    return rgb, (x, y, x + 30, y + 30)


def test_tight_crops_tie_context_separates() -> None:
    enc = FakeEncoder()
    rows = []  # (instance, object crop, context crop)
    for iid, bg in ((1, (30, 50, 220)), (2, (30, 200, 50))):
        for at in ((40, 62), (90, 60), (70, 61)):
            rgb, box = _frame(bg, at)
            rows.append((iid, crop_square(rgb, square_box(box)), context_crop(rgb, box, 2.0)))
    obj = enc.features([r[1] for r in rows])
    ctx = enc.features([r[2] for r in rows])
    mem = _memory(obj, ctx, np.array([r[0] for r in rows]))
    # a new photo of instance 1 (blue surroundings) from elsewhere in the frame
    rgb, box = _frame((30, 50, 220), (60, 58))
    q = enc.features([crop_square(rgb, square_box(box))])
    qc = enc.features(mctx.query_context_crops([rgb], [box], 2.0))
    s0, _ = mctx.context_scores(mem, q, qc, 0.0)
    assert s0[0, 0] == pytest.approx(s0[0, 1], abs=1e-6)  # the tight crops tie
    r = mctx.rank_with_context(mem, q, qc, 0.5, ranked=2)
    assert r.ids[0].tolist() == [1, 2]
    assert r.scores[0, 0] > r.scores[0, 1] + 0.05
    # the best row of the winner is one of its own views
    assert mem.instance_id[r.best_row[0, 0]] == 1


def _memory(obj: np.ndarray, ctx: np.ndarray, inst: np.ndarray) -> Memory:
    from dataclasses import replace

    from memory_helpers import make_memory

    m = make_memory(obj, inst)
    order = np.lexsort((np.arange(len(inst)), inst))
    return Memory(
        replace(m.header, context_factor=2.0),
        m.vectors,
        m.obs_id,
        m.instance_id,
        m.crop,
        m.source,
        m.source_obs_id,
        m.instances,
        context=ctx[order],
    )


def test_scores_equal_brute_force() -> None:
    rng = np.random.default_rng(0)
    from memory_helpers import unit_rows

    inst = rng.integers(1, 6, 40)
    obj, ctx = unit_rows(rng, 40, 16), unit_rows(rng, 40, 16)
    mem = _memory(obj, ctx, inst)
    q, qc = unit_rows(rng, 7, 16), unit_rows(rng, 7, 16)
    for w in (0.0, 0.3, 1.0):
        s, best = mctx.context_scores(mem, q, qc, w)
        v, c = np.asarray(mem.vectors, np.float64), np.asarray(mem.context, np.float64)
        rc = c - (c * v).sum(1, keepdims=True) * v
        rc /= np.linalg.norm(rc, axis=1, keepdims=True)
        rq = qc - (qc * q).sum(1, keepdims=True) * q
        rq /= np.linalg.norm(rq, axis=1, keepdims=True)
        full = (1 - w) * q @ v.T + w * rq @ rc.T
        for k, iid in enumerate(mem.segment_ids):
            rows = np.flatnonzero(mem.instance_id == iid)
            np.testing.assert_allclose(s[:, k], full[:, rows].max(axis=1), rtol=1e-5, atol=1e-6)
            assert np.all(np.isin(best[:, k], rows))
            np.testing.assert_allclose(full[np.arange(7), best[:, k]], s[:, k], atol=1e-5)


def test_without_context_is_refused() -> None:
    from memory_helpers import make_memory, unit_rows

    rng = np.random.default_rng(1)
    mem = make_memory(unit_rows(rng, 6, 8), np.array([1, 1, 2, 2, 3, 3]))
    with pytest.raises(SimViewError, match="no context features"):
        mctx.context_scores(mem, unit_rows(rng, 1, 8), unit_rows(rng, 1, 8), 0.5)


def test_calibrate_picks_context_when_twins(tmp_path) -> None:
    """Memory views of twins: object features equal, context differs -> weight > 0."""
    rng = np.random.default_rng(2)
    from memory_helpers import unit_rows

    base = unit_rows(rng, 1, 16)
    inst = np.repeat([3, 6, 9], 6)  # one category (make_memory: cat{id % 3})
    obj = np.repeat(base, 18, axis=0) + 0.01 * rng.standard_normal((18, 16))
    obj /= np.linalg.norm(obj, axis=1, keepdims=True)
    centres = unit_rows(rng, 3, 16)
    ctx = centres[inst // 3 - 1] + 0.2 * rng.standard_normal((18, 16))
    ctx /= np.linalg.norm(ctx, axis=1, keepdims=True)
    mem = _memory(obj.astype(np.float32), ctx.astype(np.float32), inst)
    xz = np.c_[np.arange(18) * 2.0, np.zeros(18)]  # every view 2 m from the others
    cal = mctx.calibrate(mem, camera_xz=xz, exclude_m=1.0)
    assert cal.weight > 0
    assert cal.mrr[cal.weights.index(cal.weight)] > cal.mrr[0]
    # context that says nothing: object features separate, contexts are noise
    obj2 = unit_rows(rng, 3, 16)[inst // 3 - 1] + 0.05 * rng.standard_normal((18, 16))
    obj2 /= np.linalg.norm(obj2, axis=1, keepdims=True)
    mem2 = _memory(obj2.astype(np.float32), unit_rows(rng, 18, 16), inst)
    assert mctx.calibrate(mem2, camera_xz=xz).weight <= 0.3
    assert mctx.calibrate(mem2, camera_xz=xz, within="all").weight <= 0.3
    # one instance per category: nothing to tell apart within a category
    solo = _memory(obj.astype(np.float32), ctx.astype(np.float32), np.repeat([1, 2, 3], 6))
    with pytest.raises(SimViewError, match="two instances"):
        mctx.calibrate(solo, camera_xz=xz)
    assert mctx.calibrate(solo, camera_xz=xz, within="all").queries == 18


def test_explored_twins_memory_roundtrip(tmp_path, fake_models) -> None:
    """Explore a scene of twin chairs with context, register, save, load, rank held-out views."""
    from simview.observe.crops import CropConfig
    from simview.observe.explore import ExploreConfig, explore
    from simview.observe.freespace import FreeSpaceConfig
    from simview.observe.table import read_observations
    from simview.scene.hm3d_io import load_scene, write_scene

    scene_dir = write_scene(twin_scene(), tmp_path / "scene")
    scene = load_scene(scene_dir)
    cfg = ExploreConfig(
        spacing=0.8,
        headings=8,
        width=96,
        height=72,
        workers=1,
        lighting="flat" if "flat" in _modes() else _modes()[0],
        photo_variation=False,
        free_space=FreeSpaceConfig(cell=0.1),
        crops=CropConfig(min_area=30, min_side=5),
        context=2.0,
    )
    res = explore(scene, tmp_path / "obs", cfg, scene_dir=scene_dir)
    t = read_observations(res.out_dir, check_crops=True)
    assert {"context", "context_factor"} <= set(t.column_names)
    assert all(p.is_file() for p in t.files("context"))
    mem = Memory.build(res.out_dir, FakeEncoder("fake"), encoder_spec="fake")
    assert mem.context is not None and mem.header.context_factor == 2.0
    mem.save(tmp_path / "mem")
    back = Memory.load(tmp_path / "mem")
    assert back.context is not None
    np.testing.assert_array_equal(np.asarray(back.context), np.asarray(mem.context))
    no_ctx = Memory.build(res.out_dir, FakeEncoder("fake"), encoder_spec="fake", context=False)
    assert no_ctx.context is None and no_ctx.header.context_factor is None
    no_ctx.save(tmp_path / "mem0")
    assert Memory.load(tmp_path / "mem0").context is None
    chairs = [i for i, ins in scene.instances.items() if ins.category == "chair"]
    assert len(chairs) == 2 and set(chairs) <= set(mem.segment_ids.tolist())
    cal = mctx.calibrate(back, exclude_m=0.5)
    assert 0.0 <= cal.weight <= 1.0 and cal.queries > 0


def _modes() -> tuple[str, ...]:
    from simview.render import LIGHTING_MODES

    return tuple(LIGHTING_MODES)


def _twin_photos(tmp_path):
    """A context memory of two twins (blue / green surroundings, two views each) and two photos.

    Returns (encoder, rows (instance, object crop, context crop), instance ids, memory, photo
    paths, boxes); photo 0 shows the green twin (2), photo 1 the blue one (1).
    """
    from dataclasses import replace

    from memory_helpers import make_memory

    from simview.io import write_png
    from simview.memory import encoding

    enc = FakeEncoder()
    rows = []
    for iid, bg in ((1, (30, 50, 220)), (2, (30, 200, 50))):
        for at in ((40, 62), (90, 60)):
            rgb, box = _frame(bg, at)
            rows.append((iid, crop_square(rgb, square_box(box)), context_crop(rgb, box, 2.0)))
    inst = np.array([r[0] for r in rows])
    obj, ctx = enc.features([r[1] for r in rows]), enc.features([r[2] for r in rows])
    m = make_memory(obj, inst, signature=encoding.signature_of(enc))
    mem = Memory(
        replace(m.header, context_factor=2.0), m.vectors, m.obs_id, m.instance_id, m.crop,
        m.source, m.source_obs_id, m.instances, context=ctx,
    )  # fmt: skip
    photos, boxes = [], []
    for k, bg in enumerate(((30, 200, 50), (30, 50, 220))):
        rgb, box = _frame(bg, (65, 59))
        photos.append(write_png(tmp_path / f"q{k}.png", rgb))
        boxes.append(box)
    return enc, rows, inst, mem, photos, boxes


def test_answer_whole_photos_with_boxes(tmp_path, fake_models, monkeypatch) -> None:
    """``answer_queries(boxes=...)``: whole photos with boxes; context picks the right twin."""

    from simview.memory.query import answer_queries

    enc, rows, inst, mem, photos, boxes = _twin_photos(tmp_path)
    ans = answer_queries(mem, photos, encoder=enc, boxes=boxes, context_weight=0.5)
    assert [a.ranking.best.instance_id for a in ans] == [2, 1]
    assert all(len(a.ranking.observations) == 4 for a in ans)
    # object only (w = 0): the twins tie and the smaller id wins both
    tie = answer_queries(mem, photos, encoder=enc, boxes=boxes, context_weight=0.0)
    assert [a.ranking.best.instance_id for a in tie] == [1, 1]
    # no category with two instances here: nothing to calibrate the weight on, object only
    calls = []
    real = mctx.calibrate
    monkeypatch.setattr(mctx, "calibrate", lambda m, **kw: calls.append(1) or real(m, **kw))
    auto = answer_queries(mem, photos, encoder=enc, boxes=boxes)
    assert answer_queries(mem, photos[:1], encoder=enc, boxes=boxes[:1])  # calibrated once
    assert len(calls) == 1
    ids = [[r.instance_id for r in a.ranking.instances] for a in (*auto, *tie)]
    assert ids[:2] == ids[2:]
    with pytest.raises(SimViewError, match="boxes"):
        answer_queries(mem, photos, encoder=enc, boxes=boxes[:1])


class ColourMatcher:
    """Keypoint matcher stand-in: an image's 'features' are its most common colour.

    A pair matches (inliers = matches = 40) when the two images' most common colours agree:
    context crops of a twin before a blue wall match only views before a blue wall. Records
    the shape of every array it describes.
    """

    def __init__(self) -> None:
        from simview.verify.keypoints import KeypointConfig

        self.cfg = KeypointConfig()
        self.shapes: list[tuple[int, ...]] = []

    def features(self, image):
        from simview.verify.keypoints import Features, load_rgb

        rgb = load_rgb(image)
        self.shapes.append(rgb.shape)
        px, n = np.unique(rgb.reshape(-1, 3), axis=0, return_counts=True)
        tag = int(np.dot(px[int(np.argmax(n))], (1, 256, 65536)))
        return Features(np.zeros((20, 2), np.float32), np.zeros((20, 4), np.float32), (tag, 1))

    def match(self, f0, f1, geometry=None):
        from simview.verify.keypoints import PairResult

        return PairResult(40, 40) if f0.image_size == f1.image_size else PairResult(0, 0)

    def match_many(self, f0, fs, geometries):
        return [self.match(f0, f, g) for f, g in zip(fs, geometries, strict=True)]


def test_photos_with_boxes_verified_on_the_context_ranking(tmp_path, fake_models) -> None:
    """A context memory's selective verifier re-orders the object + context ranking of photos.

    With w = 0 the twins tie (the smaller id wins both photos); verifying matches each photo's
    context crop (not the whole photo) with the twins' stored context crops and picks the one
    in the same surroundings. Below the threshold nothing is matched.
    """

    from simview.memory.query import answer_queries
    from simview.verify.calibrate import Logistic, VerifyCalibration
    from simview.verify.rerank import VerifyConfig
    from simview.verify.selective import SelectiveVerifier, StoredViews

    enc, rows, inst, mem, photos, boxes = _twin_photos(tmp_path)
    matcher = ColourMatcher()
    feats = {r: matcher.features(rows[r][2]) for r in range(len(rows))}
    segs = {int(i): np.flatnonzero(inst == i) for i in (1, 2)}

    def verifier(threshold: float) -> SelectiveVerifier:
        cal = VerifyCalibration(
            confidence=Logistic((0.0, 0.0), 0.0), combine=Logistic((1.0, 1.0, 0.0, 0.0), 0.0),
            threshold=threshold, top_n=3, views=2, view_mode="cosine", geometry="auto",
            keypoints={}, holdout_radius=0.3, count=len(mem), probes=10, accuracy_global=0.5,
            accuracy_selective=0.6, share_verified=0.5, images="context",
        )  # fmt: skip
        return SelectiveVerifier(mem, cal, StoredViews(segs, feats), matcher)  # type: ignore[arg-type]

    matcher.shapes.clear()
    ans = answer_queries(
        mem, photos, encoder=enc, boxes=boxes, context_weight=0.0, selective=verifier(0.9),
        n_instances=1,
    )  # fmt: skip
    assert [a.ranking.best.instance_id for a in ans] == [2, 1]
    assert all(a.verified for a in ans) and all(len(a.ranking.instances) == 1 for a in ans)
    assert matcher.shapes == [(60, 60, 3), (60, 60, 3)]  # each photo's context crop
    # confidence 0.5 is not below a threshold of 0.4: the tie stands, nothing is described
    matcher.shapes.clear()
    kept = answer_queries(
        mem, photos, encoder=enc, boxes=boxes, context_weight=0.0, selective=verifier(0.4)
    )
    assert [a.ranking.best.instance_id for a in kept] == [1, 1]
    assert not any(a.verified for a in kept) and matcher.shapes == []
    with pytest.raises(SimViewError, match="only selectively"):
        answer_queries(mem, photos, encoder=enc, boxes=boxes, verify=VerifyConfig())


def test_old_memories_and_tables_still_load(tmp_path, fake_models) -> None:
    """A memory whose header predates context features, and appends that need context."""
    import json

    from memory_helpers import make_memory, unit_rows

    rng = np.random.default_rng(3)
    m = make_memory(unit_rows(rng, 6, 8), np.array([1, 1, 2, 2, 3, 3]))
    no_files = np.full(6, "", object)  # a memory made without crop files
    mem = Memory(
        m.header, m.vectors, m.obs_id, m.instance_id, no_files, m.source, m.source_obs_id,
        m.instances,
    )  # fmt: skip
    d = mem.save(tmp_path / "old")
    h = json.loads((d / "header.json").read_text())
    h.pop("context_factor")  # as written before context features existed
    (d / "header.json").write_text(json.dumps(h))
    back = Memory.load(d)
    assert back.context is None and back.header.context_factor is None
    # a header that says context but has no context.npy is a broken memory
    h["context_factor"] = 2.0
    (d / "header.json").write_text(json.dumps(h))
    with pytest.raises(SimViewError, match="context.npy"):
        Memory.load(d)


def test_table_context_columns_all_or_none(tmp_path) -> None:
    from simview.observe.table import (
        CONTEXT_COLUMNS,
        OBS_SCHEMA,
        ObservationRecord,
        ObservationWriter,
        read_observations,
        records_to_table,
    )

    def rec(ctx):
        return ObservationRecord(
            1, "chair", 0, 0, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), 90.0, 64, 48,
            (1, 2, 11, 12), 100, False, "crops/a.png", context=ctx,
            context_factor=None if ctx is None else 2.0,
        )  # fmt: skip

    assert records_to_table([rec(None)]).schema == OBS_SCHEMA
    with pytest.raises(ValueError, match="every record"):
        records_to_table([rec(None), rec("context/a.png")])
    with ObservationWriter(tmp_path / "obs") as w:
        w.write_crop("a", np.zeros((10, 10, 3), np.uint8))
        w.write_crop("a", np.zeros((20, 20, 3), np.uint8), folder="context")
        w.add(rec("context/a.png"))
        w.finish(instances={"instances": []}, summary={})
    t = read_observations(tmp_path / "obs", check_crops=True)
    assert set(CONTEXT_COLUMNS.names) <= set(t.column_names)
    assert t.files("context")[0].is_file()


def test_residual_is_orthogonal_unit() -> None:
    from memory_helpers import unit_rows

    rng = np.random.default_rng(5)
    z, c = unit_rows(rng, 9, 12), unit_rows(rng, 9, 12)
    c[0] = z[0]  # a context that is its object: nothing left
    r = mctx.residual(c, z)
    np.testing.assert_allclose((r * z).sum(1), 0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(r[1:], axis=1), 1, atol=1e-5)
    assert np.all(r[0] == 0)
