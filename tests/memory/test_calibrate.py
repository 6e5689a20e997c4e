"""The 'is it in this home' calibration: documented threshold, storage, old memories."""

import json

import numpy as np
import pytest
from memory_helpers import make_memory

from simview.errors import SimViewError
from simview.memory.calibrate import (
    CalibrationConfig,
    auroc,
    calibrate,
    fit_logistic,
    held_out_scores,
)
from simview.memory.files import CALIBRATION_FILE, load_calibration
from simview.memory.store import Memory


def _two_instances(cos: float) -> Memory:
    """Instance 1: three views at e1; instance 2: three views at cos·e1 + sin·e2."""
    e1 = np.array([1.0, 0.0, 0.0, 0.0], np.float32)
    b = np.array([cos, np.sqrt(1 - cos**2), 0.0, 0.0], np.float32)
    return make_memory(np.stack([e1, e1, e1, b, b, b]), np.array([1, 1, 1, 2, 2, 2]))


@pytest.mark.parametrize("cos", [0.2, 0.6, 0.9])
def test_hand_made_memory_gives_the_midpoint_threshold(cos):
    """Positives all score 1 (another view of the instance), negatives all cos (the other
    instance): equally many, symmetric about (1 + cos) / 2, so the threshold is exactly that."""
    m = _two_instances(cos)
    pos, neg = held_out_scores(m, CalibrationConfig())
    np.testing.assert_allclose(pos, 1.0, atol=1e-6)
    np.testing.assert_allclose(neg, cos, atol=1e-6)
    cal = calibrate(m)
    assert cal.threshold == pytest.approx((1 + cos) / 2, abs=1e-6)
    assert cal.confidence(cal.threshold) == pytest.approx(0.5, abs=1e-6)
    assert cal.confidence(1.0) > 0.5 > cal.confidence(cos)
    assert cal.auroc == 1.0 and cal.positives == cal.negatives == 2 and cal.count == 6


def test_operating_point_moves_the_threshold_up():
    m = _two_instances(0.6)
    hi = calibrate(m, CalibrationConfig(operating_point=0.9))
    assert hi.threshold > calibrate(m).threshold
    assert hi.confidence(hi.threshold) == pytest.approx(0.9, abs=1e-6)


def test_logistic_fit_and_auroc_against_hand_computed_cases():
    s = np.array([0.1, 0.4, 0.35, 0.8])
    y = np.array([False, False, True, True])
    assert auroc(s[y], s[~y]) == pytest.approx(0.75)  # 3 of 4 pairs ordered
    assert auroc(np.array([0.5]), np.array([0.5])) == 0.5  # a tie counts one half
    a, b = fit_logistic(s, y)
    assert a > 0
    # the class-balanced fit of a sample mirrored about c puts p = 0.5 at c
    c = 0.37
    pos = np.array([0.5, 0.6, 0.9])
    a, b = fit_logistic(np.r_[pos, 2 * c - pos], np.r_[np.ones(3, bool), np.zeros(3, bool)])
    assert -b / a == pytest.approx(c, abs=1e-9)


def test_a_memory_that_cannot_be_calibrated_says_why():
    with pytest.raises(SimViewError, match="at least two instances"):
        calibrate(make_memory(np.eye(4, dtype=np.float32)[:2], np.array([1, 2])))
    with pytest.raises(SimViewError, match="positives and negatives"):
        fit_logistic(np.array([0.1, 0.2]), np.array([True, True]))


def test_calibration_is_stored_with_the_memory_and_old_memories_load(tmp_path):
    m = _two_instances(0.6)
    m.crop = np.full(len(m), "", object)  # a memory without crop files saves and loads
    m.save(tmp_path / "old")
    assert Memory.load(tmp_path / "old").calibration is None  # no calibration.json
    m.calibration = calibrate(m)
    m.save(tmp_path / "mem")
    back = Memory.load(tmp_path / "mem")
    assert back.calibration == m.calibration
    # a calibration made for other vectors (the memory was appended to) is not used
    doc = json.loads((tmp_path / "mem" / CALIBRATION_FILE).read_text())
    doc["count"] = 99
    (tmp_path / "mem" / CALIBRATION_FILE).write_text(json.dumps(doc))
    assert load_calibration(tmp_path / "mem", 6) is None
    (tmp_path / "mem" / CALIBRATION_FILE).write_text("{not json")
    with pytest.raises(SimViewError, match="not a valid calibration"):
        Memory.load(tmp_path / "mem")
