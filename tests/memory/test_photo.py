"""Whole-photo queries: the best candidate region finds an off-centre object."""

import numpy as np
import pytest
from memory_helpers import FakeEncoder, make_memory

from simview.errors import SimViewError
from simview.memory.photo import merge_rankings, photo_regions, rank_photos
from simview.memory.retrieve import retrieve
from simview.observe.crops import crop_square, square_box


def _pattern(a, b, size=150):
    p = np.zeros((size, size, 3), np.uint8)
    p[:] = a
    p[: size // 2, : size // 2] = b
    p[size // 2 :, size // 2 :] = b
    return p


@pytest.fixture
def scene():
    """A 480 x 480 grey photo, a red/blue object off-centre (top left); three objects' memory."""
    photo = np.full((480, 480, 3), 128, np.uint8)
    obj = _pattern((200, 40, 40), (40, 60, 210))
    box = (55, 60, 205, 210)
    photo[box[1] : box[3], box[0] : box[2]] = obj
    enc = FakeEncoder()
    crops = [
        crop_square(photo, square_box(box)),  # instance 1: the object as explore crops it
        _pattern((40, 180, 60), (200, 200, 40)),  # instance 2: another object
        _pattern((150, 90, 40), (230, 230, 230)),  # instance 3: a third object
    ]
    vecs = enc.features(crops)
    memory = make_memory(vecs, np.array([1, 2, 3]), signature=None)
    return photo, box, enc, memory


def test_best_region_finds_the_off_centre_object(scene, monkeypatch):
    photo, box, enc, memory = scene
    from simview.memory import encoding

    monkeypatch.setattr(encoding, "embed", lambda e, ims, **kw: e.features(list(ims)))
    (full,), _ = rank_photos(memory, [photo], enc, crop="full")
    (auto,), feats = rank_photos(memory, [photo], enc, crop="auto")
    assert auto.ranking.best.instance_id == 1
    x0, y0, x1, y1 = auto.region
    inter = max(0, min(x1, box[2]) - max(x0, box[0])) * max(0, min(y1, box[3]) - max(y0, box[1]))
    union = (x1 - x0) * (y1 - y0) + (box[2] - box[0]) * (box[3] - box[1]) - inter
    assert inter / union > 0.5 and auto.region != (0, 0, 480, 480)
    assert auto.n_regions == 20 and feats.shape == (1, memory.header.dim)
    # each instance's score is its best region's: no lower than the whole photo's
    by_id = {r.instance_id: r.score for r in auto.ranking.instances}
    for r in full.ranking.instances:
        assert by_id[r.instance_id] >= r.score - 1e-6
    full_1 = next(r.score for r in full.ranking.instances if r.instance_id == 1)
    assert by_id[1] > full_1 + 0.1  # the region sees the object, the whole photo mostly wall
    # a given box around the object answers the same
    (given,), _ = rank_photos(memory, [photo], enc, crop="given", boxes=[box])
    assert given.ranking.best.instance_id == 1 and given.region == box


def test_merged_ranking_equals_the_brute_force_best_region(scene):
    rng = np.random.default_rng(0)
    memory = make_memory(
        _unit(rng, 40, 8),
        np.repeat(np.arange(1, 11), 4),
    )
    q = _unit(rng, 6, 8)
    regs = [(0, 0, k + 1, k + 1) for k in range(6)]
    merged = merge_rankings(retrieve(memory, q, n_instances=3, top_k=2), regs, 3, 2)
    full = retrieve(memory, q, n_instances=None)
    best = {}
    for k, r in enumerate(full):
        for ri in r.instances:
            if ri.instance_id not in best or ri.score > best[ri.instance_id][0]:
                best[ri.instance_id] = (ri.score, k)
    want = sorted(best, key=lambda i: (-best[i][0], i))[:3]
    assert [r.instance_id for r in merged.ranking.instances] == want
    assert list(merged.regions) == [regs[best[i][1]] for i in want]


def _unit(rng, n, d):
    v = rng.standard_normal((n, d)).astype(np.float32)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_tiny_photos_keep_the_whole_image_and_boxes_are_checked():
    tiny = np.zeros((20, 12, 3), np.uint8)
    assert photo_regions(tiny, "auto") == [(0, 0, 12, 20)]
    with pytest.raises(SimViewError, match="needs a box"):
        photo_regions(tiny, "given")
    with pytest.raises(SimViewError, match="outside the 12x20 image"):
        photo_regions(tiny, "given", (30, 30, 40, 40))
    with pytest.raises(SimViewError, match="only used with --crop given"):
        photo_regions(tiny, "auto", (0, 0, 4, 4))
    with pytest.raises(SimViewError, match="crop must be one of"):
        photo_regions(tiny, "middle")
