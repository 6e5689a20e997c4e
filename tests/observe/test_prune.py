"""Near-duplicate pruning: which views the pruner drops, and that it only compares kept views."""

import numpy as np
import pytest

from simview.errors import SimViewError
from simview.observe.prune import PruneConfig, Pruner, box_iou, view_direction
from simview.render.camera import Pose


def rec(iid, pos=(0.0, 1.3, 0.0), yaw=0.0, bbox=(100, 100, 200, 200)):
    from simview.observe.table import ObservationRecord

    p = Pose.from_yaw_pitch(pos, yaw, 0.0)
    return ObservationRecord(
        instance_id=iid,
        category="chair",
        frame_id=0,
        point_id=0,
        position=p.position,
        rotation=p.rotation,
        hfov=79.0,
        width=640,
        height=480,
        bbox=bbox,
        mask_area=1000,
        truncated=False,
        crop="crops/x.png",
    )


def test_view_direction_follows_yaw():
    for yaw in (0.0, 30.0, 90.0, 200.0):
        p = Pose.from_yaw_pitch((0.0, 1.0, 0.0), yaw, 0.0)
        d = view_direction(p.rotation)
        assert np.isclose(np.linalg.norm(d), 1.0)
        assert abs(d[1]) < 1e-9
    assert np.allclose(
        view_direction(Pose.from_yaw_pitch((0, 1, 0), 0.0, 0.0).rotation), [0, 0, -1]
    )


def test_box_iou():
    a = np.array([0, 0, 10, 10])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]])
    assert np.allclose(box_iou(a, b), [1.0, 50 / 150, 0.0])


def test_neighbour_same_heading_same_box_is_dropped():
    pr = Pruner(PruneConfig())
    assert pr.offer(rec(1))
    assert not pr.offer(rec(1, pos=(0.3, 1.3, 0.0), bbox=(104, 100, 204, 200)))
    assert (pr.offered, pr.kept) == (2, 1)


@pytest.mark.parametrize(
    "other",
    [
        {"iid": 2},  # another instance
        {"iid": 1, "yaw": 30.0},  # another heading
        {"iid": 1, "pos": (0.6, 1.3, 0.0)},  # two grid steps away
        {"iid": 1, "bbox": (130, 100, 230, 200)},  # box moved: IoU 0.54
        {"iid": 1, "bbox": (100, 100, 160, 160)},  # box shrank: IoU 0.36
    ],
)
def test_a_view_that_differs_in_one_respect_is_kept(other):
    pr = Pruner(PruneConfig())
    assert pr.offer(rec(1))
    assert pr.offer(rec(**other))


def test_compares_with_kept_views_only():
    # a chain of small steps: each is close to the previous one, but the third is two steps
    # from the only kept view, so it is kept
    pr = Pruner(PruneConfig(radius=0.35))
    assert pr.offer(rec(1, pos=(0.0, 1.3, 0.0)))
    assert not pr.offer(rec(1, pos=(0.3, 1.3, 0.0)))
    assert pr.offer(rec(1, pos=(0.6, 1.3, 0.0)))


def test_zero_radius_drops_only_exact_repeats():
    pr = Pruner(PruneConfig(radius=0.0, iou=1.0))
    assert pr.offer(rec(1))
    assert not pr.offer(rec(1))
    assert pr.offer(rec(1, pos=(0.01, 1.3, 0.0)))


@pytest.mark.parametrize(
    "kw", [{"radius": -1.0}, {"angle": 200.0}, {"iou": 0.0}, {"iou": 1.5}, {"radius": float("nan")}]
)
def test_bad_thresholds_are_one_line_errors(kw):
    with pytest.raises(SimViewError):
        PruneConfig(**kw)


def test_keep_mask_of_a_table_is_the_streamed_decision(tmp_path):
    from simview.observe.prune import keep_mask
    from simview.observe.table import ObservationWriter

    recs = [
        rec(1),
        rec(1, pos=(0.3, 1.3, 0.0), bbox=(104, 100, 204, 200)),
        rec(2),
        rec(1, yaw=30.0),
    ]
    with ObservationWriter(tmp_path / "obs") as w:
        for r in recs:
            w.write_crop("x", np.zeros((4, 4, 3), np.uint8))
            w.add(r)
        w.finish(instances={"instances": []}, summary={})
    pr = Pruner(PruneConfig())
    assert keep_mask(tmp_path / "obs", PruneConfig()).tolist() == [pr.offer(r) for r in recs]
    assert keep_mask(tmp_path / "obs", PruneConfig()).tolist() == [True, False, True, True]
