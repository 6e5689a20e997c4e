"""Is the photographed object in this home? A confidence calibrated from the memory itself.

Retrieval always names some instance; a photo of an object that is not in the home (another
home's, or one the robot has not mapped yet) still gets an answer. The answer's top score s (its
best instance's max cosine) is turned into a confidence and a ``found`` flag by a logistic curve
fitted on the memory's own views (method ``held-out-blocks/1``):

1. Each instance's vectors (rows sorted by obs_id, i.e. in the order the robot saw them) are cut
   into ``folds`` contiguous blocks; one block per instance is drawn (seeded) and up to
   ``per_instance`` of its views are sampled. Contiguous blocks, not single views, are held
   out because neighbouring frames are near-duplicates: a view's nearest other views would make
   every positive look certain.
2. **Positive**: a sampled view's top score against the memory without its block (its instance
   still there, seen from elsewhere).
3. **Negative**: the same view's top score with its whole instance removed (an object the home
   does not hold, among this home's other objects).
4. A logistic curve p(s) = σ(a·s + b) is fitted by Newton's method on the two sets, weighted so
   that positives and negatives count equally (a prior of one half), with a small ridge
   (``ridge``) on the slope of the standardised score so that separable sets still give a
   finite curve. The default operating point is p = 0.5: ``found`` iff s ≥ threshold = −b / a;
   with equally many positives and negatives symmetric about a score c, the threshold is c.

Instances with a single view give no held-out block and are skipped. The calibration is stored
with the memory (``calibration.json``, :mod:`simview.memory.files`); ``simview register`` writes
it, ``simview calibrate`` adds it to an older memory. NumPy only.

Known limit: held-out memory views are closer to the memory than goal photos from new
viewpoints (and other lighting, or a phone camera); the threshold is then high for real queries
and ``found`` errs towards "not found". The evaluation measures it (docs/benchmarks.md).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from simview.errors import SimViewError
from simview.memory.files import Calibration
from simview.memory.store import Memory

METHOD = "held-out-blocks/1"
#: Most (query × stored) cosines computed at once.
_SIM_BUDGET = 1 << 23


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of :func:`calibrate` (see the module docstring).

    Attributes:
        folds: contiguous blocks per instance; one is held out.
        per_instance: held-out views sampled per instance.
        seed: seed of the block and view draws.
        ridge: ridge on the slope of the standardised score.
        operating_point: the confidence at and above which an answer is ``found``.
    """

    folds: int = 3
    per_instance: int = 4
    seed: int = 0
    ridge: float = 1e-2
    operating_point: float = 0.5

    def __post_init__(self) -> None:
        """Reject impossible settings."""
        if self.folds < 2:
            raise SimViewError(f"calibration folds must be >= 2, got {self.folds}")
        if self.per_instance < 1:
            raise SimViewError(
                f"calibration views per instance must be >= 1, got {self.per_instance}"
            )
        if not 0 < self.operating_point < 1:
            raise SimViewError(f"operating point must be in (0, 1), got {self.operating_point}")
        if not self.ridge > 0:
            raise SimViewError(f"ridge must be > 0, got {self.ridge}")


def auroc(pos: np.ndarray, neg: np.ndarray) -> float:
    """Area under the ROC curve of scores (positives above negatives; ties count one half)."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    if not len(pos) or not len(neg):
        return float("nan")
    allv = np.concatenate([pos, neg])
    order = np.argsort(allv, kind="mergesort")
    ranks = np.empty(len(allv))
    sv = allv[order]
    # average ranks of ties (1-based)
    _, first, counts = np.unique(sv, return_index=True, return_counts=True)
    avg = first + (counts + 1) / 2.0
    ranks[order] = np.repeat(avg, counts)
    r_pos = ranks[: len(pos)].sum()
    return float((r_pos - len(pos) * (len(pos) + 1) / 2.0) / (len(pos) * len(neg)))


def fit_logistic(
    scores: np.ndarray, labels: np.ndarray, *, ridge: float = 1e-2, iters: int = 100
) -> tuple[float, float]:
    """Class-balanced logistic fit p(s) = σ(a·s + b) by Newton's method.

    Args:
        scores: (n,) scores.
        labels: (n,) bool (True = positive).
        ridge: ridge on the slope of the standardised score.
        iters: Newton steps at most.

    Returns:
        (a, b) on the raw score.

    Raises:
        SimViewError: no positive, no negative, or all scores equal.
    """
    s = np.asarray(scores, float)
    y = np.asarray(labels, bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if n_pos == 0 or n_neg == 0:
        raise SimViewError(f"calibration needs positives and negatives, got {n_pos} and {n_neg}")
    mu, sd = float(s.mean()), float(s.std())
    if sd <= 1e-12:
        raise SimViewError("calibration scores are all equal; the memory cannot be calibrated")
    x = (s - mu) / sd
    w = np.where(y, 0.5 / n_pos, 0.5 / n_neg)
    t = y.astype(float)
    theta = np.zeros(2)  # slope, intercept on x
    design = np.stack([x, np.ones_like(x)], axis=1)
    reg = np.diag([ridge, 0.0])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(design @ theta, -60, 60)))
        grad = design.T @ (w * (p - t)) + reg @ theta
        hess = (design * (w * p * (1 - p))[:, None]).T @ design + reg + 1e-12 * np.eye(2)
        step = np.linalg.solve(hess, grad)
        theta = theta - step
        if float(np.abs(step).max()) < 1e-10:
            break
    a_x, b_x = float(theta[0]), float(theta[1])
    return a_x / sd, b_x - a_x * mu / sd


def held_out_scores(
    memory: Memory, cfg: CalibrationConfig, exclude: Collection[int] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative top scores of the held-out views (steps 1–3 of the docstring).

    Args:
        memory: the memory.
        cfg: the settings.
        exclude: instances treated as absent from the memory (neither sampled nor scored).

    Returns:
        (positives (m,), negatives (m,)) float64, one pair per sampled view.
    """
    n = len(memory)
    starts = memory.segment_starts
    ends = np.r_[starts[1:], n]
    ids = memory.segment_ids
    excl = {int(i) for i in exclude}
    rng = np.random.default_rng(cfg.seed)
    rows, lo_block, hi_block, lo_inst, hi_inst = [], [], [], [], []
    for iid, a, b in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if iid in excl or b - a < 2:
            continue
        blocks = np.array_split(np.arange(a, b), min(cfg.folds, b - a))
        blk = blocks[int(rng.integers(len(blocks)))]
        take = rng.choice(blk, size=min(cfg.per_instance, len(blk)), replace=False)
        for r in np.sort(take).tolist():
            rows.append(r)
            lo_block.append(int(blk[0]))
            hi_block.append(int(blk[-1]) + 1)
            lo_inst.append(a)
            hi_inst.append(b)
    if not rows:
        return np.zeros(0), np.zeros(0)
    keep = np.ones(n, bool)
    for iid, a, b in zip(ids.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if iid in excl:
            keep[a:b] = False
    col = np.arange(n)
    pos = np.empty(len(rows))
    neg = np.empty(len(rows))
    chunk = max(1, _SIM_BUDGET // max(n, 1))
    for c0 in range(0, len(rows), chunk):
        sel = np.asarray(rows[c0 : c0 + chunk])
        q = np.asarray(memory.vectors[sel], np.float32)
        sims = q @ np.asarray(memory.vectors, np.float32).T  # (c, N)
        sims[:, ~keep] = -np.inf
        lb = np.asarray(lo_block[c0 : c0 + chunk])[:, None]
        hb = np.asarray(hi_block[c0 : c0 + chunk])[:, None]
        li = np.asarray(lo_inst[c0 : c0 + chunk])[:, None]
        hi = np.asarray(hi_inst[c0 : c0 + chunk])[:, None]
        in_block = (col >= lb) & (col < hb)
        in_inst = (col >= li) & (col < hi)
        pos[c0 : c0 + len(sel)] = np.where(in_block, -np.inf, sims).max(axis=1)
        neg[c0 : c0 + len(sel)] = np.where(in_inst, -np.inf, sims).max(axis=1)
    ok = np.isfinite(pos) & np.isfinite(neg)
    return pos[ok], neg[ok]


def calibrate(
    memory: Memory, cfg: CalibrationConfig | None = None, *, exclude: Collection[int] = ()
) -> Calibration:
    """The memory's :class:`~simview.memory.files.Calibration` (see the module docstring).

    Args:
        memory: the memory.
        cfg: the settings (default :class:`CalibrationConfig`).
        exclude: instances treated as absent (the evaluation removes some from the memory).

    Raises:
        SimViewError: fewer than two instances with two or more views.
    """
    cfg = cfg or CalibrationConfig()
    pos, neg = held_out_scores(memory, cfg, exclude)
    if len(pos) < 2:
        raise SimViewError(
            "the memory cannot be calibrated: it needs at least two instances with two or more "
            "views each"
        )
    s = np.concatenate([pos, neg])
    y = np.r_[np.ones(len(pos), bool), np.zeros(len(neg), bool)]
    a, b = fit_logistic(s, y, ridge=cfg.ridge)
    if not a > 0:
        raise SimViewError(
            "the memory cannot be calibrated: held-out views of its own instances do not score "
            "higher than absent ones"
        )
    logit = float(np.log(cfg.operating_point / (1 - cfg.operating_point)))
    return Calibration(
        method=METHOD,
        slope=a,
        intercept=b,
        threshold=(logit - b) / a,
        operating_point=cfg.operating_point,
        positives=len(pos),
        negatives=len(neg),
        auroc=auroc(pos, neg),
        count=len(memory),
        settings={
            "folds": cfg.folds,
            "per_instance": cfg.per_instance,
            "seed": cfg.seed,
            "ridge": cfg.ridge,
            "excluded_instances": len(set(exclude)),
        },
        created=datetime.now(UTC).isoformat(timespec="seconds"),
    )


__all__ = ["METHOD", "CalibrationConfig", "auroc", "calibrate", "fit_logistic", "held_out_scores"]
