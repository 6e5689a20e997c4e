"""Calibration of selective verification from a memory's own views (no query labels).

Two small logistic models and a threshold are fitted on *probes*: held-out views of the
memory's own instances. A probe is one stored crop of instance t; every stored row whose camera
stood within ``holdout_radius`` metres of the probe's camera (the probe's own exploration point
and its neighbours, all instances) is removed from the memory for that probe, so the probe is
answered like a query taken from a place the robot never stood. For each probe:

1. the global ranking over the remaining rows (max cosine per instance, SimView eq. 2) gives
   the top-1 cosine c₁, the margin c₁ − c₂ and the top ``top_n`` candidates;
2. the probe's crop is matched against each candidate's verification views (minus held-out
   rows), and the candidate's evidence is its largest inlier count k.

Then, with labels known because the probe is a memory view:

- **confidence** q = σ(a₀ + a₁·c₁ + a₂·(c₁ − c₂)): P(the global top-1 is right), fitted on
  (c₁, margin, top-1 correct) of every probe;
- **combination** s = b₁·c + b₂·log(1 + k) + b₃·log(1 + m) + b₄·log(1 + o), with m the
  matches of the same pair before the geometric check and o the candidate's *centre inliers*
  when they are counted (context images with ``PrepareConfig.centre_inliers``, off by default;
  else o = 0 and b₄ = 0): inliers whose ends both lie on the object, the central square of
  each context crop. Identical objects side by side share their surroundings, and a context
  crop of one twin matches the other's with many inliers (the same rigid scene); the inliers
  that join the two centres were meant to tell them apart — measured mixed on the demo homes
  (docs/verify.md), hence off: the verified candidates are re-ordered by s (the
  logistic model P(candidate is the probe's instance | c, k, m), fitted on every (probe,
  candidate) pair; its intercept does not change the order). All weights are kept ≥ 0 — more
  inliers or matches never lower a candidate — which replaces the hand-set λ and inlier cap;
- **threshold** τ: a query is verified only when q < τ. τ is the value, among 0 and the
  probes' confidences, that maximises the probes' top-1 accuracy when only the probes below it
  are re-ordered (ties: the smallest τ, i.e. the fewest verified). Unless the best τ fixes at
  least max(2, 2 % of the probes) more probes than it breaks, τ = 0: nothing is verified (a
  gain that small is within the probes' noise, and verifying then risks losing accuracy).

Logistic fits are Newton (IRLS) steps on standardised features with a small L2 penalty (1e-2),
deterministic. NumPy only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from simview.errors import SimViewError

#: Categories whose instances are (nearly) flat: their pairs are checked with a homography.
PLANAR_CATEGORIES = frozenset({"tv", "picture", "rug", "mirror", "whiteboard"})
#: Version of the calibration document written by :meth:`VerifyCalibration.to_json`.
CALIBRATION_VERSION = 2


def pair_geometry(category: str, geometry: str) -> str:
    """The geometric model for a stored view of ``category`` under the ``geometry`` setting.

    ``"auto"`` gives a homography for :data:`PLANAR_CATEGORIES` and a fundamental matrix
    otherwise; ``"fundamental"`` / ``"homography"`` are used for every pair.
    """
    if geometry == "auto":
        return "homography" if category in PLANAR_CATEGORIES else "fundamental"
    return geometry


@dataclass(frozen=True)
class Logistic:
    """p = σ(bias + weights · x).

    Attributes:
        weights: one weight per feature.
        bias: intercept.
    """

    weights: tuple[float, ...]
    bias: float

    def logit(self, x: np.ndarray) -> np.ndarray:
        """(n,) logits of (n, d) features."""
        return np.asarray(x, np.float64) @ np.asarray(self.weights, np.float64) + self.bias

    def prob(self, x: np.ndarray) -> np.ndarray:
        """(n,) probabilities of (n, d) features."""
        return 1.0 / (1.0 + np.exp(-np.clip(self.logit(x), -50, 50)))


def fit_logistic(
    x: np.ndarray, y: np.ndarray, *, l2: float = 1e-2, nonneg: bool = False, iters: int = 50
) -> Logistic:
    """Fit a logistic model by Newton steps on standardised features.

    Args:
        x: (n, d) float features.
        y: (n,) labels in {0, 1}.
        l2: ridge penalty on the standardised weights (not the intercept).
        nonneg: clip weights at 0 (then refit the rest), so each feature can only raise p.
        iters: most Newton steps.

    Returns:
        The fitted :class:`Logistic` in the original feature units. With one class only, the
        weights are 0 and the bias is the (clipped) log-odds of the labels.
    """
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    n, d = x.shape
    if n == 0:
        raise ValueError("no samples")
    rate = float(np.clip(y.mean(), 1e-3, 1 - 1e-3))
    if y.min() == y.max():
        return Logistic((0.0,) * d, math.log(rate / (1 - rate)))
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    active = np.ones(d, bool)
    for _ in range(d + 1):
        z = np.c_[np.ones(n), (x - mu) / sd][:, np.r_[True, active]]
        w = np.zeros(z.shape[1])
        w[0] = math.log(rate / (1 - rate))
        pen = np.full(z.shape[1], l2 * n)
        pen[0] = 0.0
        for _ in range(iters):
            p = 1.0 / (1.0 + np.exp(-np.clip(z @ w, -50, 50)))
            g = z.T @ (p - y) + pen * w
            h = (z * (p * (1 - p))[:, None]).T @ z + np.diag(pen + 1e-9)
            step = np.linalg.solve(h, g)
            w -= step
            if np.abs(step).max() < 1e-10:
                break
        full = np.zeros(d)
        full[active] = w[1:]
        if not nonneg or (full >= 0).all():
            break
        active &= full > 0
        if not active.any():
            full[:] = 0.0
            break
    ws = full / sd
    return Logistic(tuple(float(v) for v in ws), float(w[0] - (full * mu / sd).sum()))


@dataclass(frozen=True)
class Probe:
    """One held-out memory view answered by the memory without it.

    Attributes:
        obs_id: the probe's obs_id in the memory.
        true_id: its instance.
        cand_ids: (N,) the global top-N instance ids (best first).
        cosines: (N,) their max cosines (non-increasing).
        inliers: (N,) their verification evidence (largest inlier count).
        matches: (N,) LightGlue matches of the same best pairs (before the geometric check).
        second: the global second-best cosine (c₂; −1 when only one instance remained).
        centre: (N,) their inliers on the object (both ends in the images' central squares,
            :func:`~simview.verify.selective.centre_inliers`); empty when not counted.
    """

    obs_id: int
    true_id: int
    cand_ids: tuple[int, ...]
    cosines: tuple[float, ...]
    inliers: tuple[int, ...]
    matches: tuple[int, ...]
    second: float
    centre: tuple[int, ...] = ()


def confidence_features(top1: float, top2: float) -> np.ndarray:
    """(2,) features of the confidence model: (c₁, c₁ − c₂)."""
    return np.asarray([top1, top1 - top2], np.float64)


def evidence_features(
    cosines: Sequence[float],
    inliers: Sequence[int],
    matches: Sequence[int],
    centre: Sequence[int] | None = None,
) -> np.ndarray:
    """(N, 4) features of the combination model.

    (c, log(1 + inliers), log(1 + matches), log(1 + centre inliers)); the last column is 0
    when ``centre`` is None or empty (not counted).
    """
    k = np.maximum(np.asarray(inliers, np.float64), 0.0)
    m = np.maximum(np.asarray(matches, np.float64), 0.0)
    o = np.zeros(len(k)) if centre is None or len(centre) == 0 else np.asarray(centre, np.float64)
    return np.c_[
        np.asarray(cosines, np.float64), np.log1p(k), np.log1p(m), np.log1p(np.maximum(o, 0))
    ]


def combined_scores(
    cosines: Sequence[float],
    inliers: Sequence[int],
    matches: Sequence[int],
    combine: Logistic,
    centre: Sequence[int] | None = None,
) -> np.ndarray:
    """(N,) s = combine.logit of the candidates' evidence.

    A combination with 3 weights (fitted before the centre inliers were counted) leaves them
    out.
    """
    x = evidence_features(cosines, inliers, matches, centre)
    return combine.logit(x[:, : len(combine.weights)])


def combined_order(
    cosines: Sequence[float],
    inliers: Sequence[int],
    matches: Sequence[int],
    combine: Logistic,
    centre: Sequence[int] | None = None,
) -> np.ndarray:
    """Order of verified candidates by decreasing s (:func:`combined_scores`; ties: as given)."""
    s = combined_scores(cosines, inliers, matches, combine, centre)
    return np.lexsort((np.arange(len(s)), -s)).astype(np.int64)


@dataclass(frozen=True)
class VerifyCalibration:
    """What selective verification needs, fitted from a memory's own views.

    Attributes:
        confidence: P(global top-1 right) from (c₁, c₁ − c₂).
        combine: candidate score from (c, log(1 + inliers), log(1 + matches)).
        threshold: verify a query when its confidence is below this (0: never).
        top_n: candidates verified.
        views: stored views per instance.
        view_mode: ``"diverse"`` (a fixed viewpoint-diverse set, features cached) or
            ``"cosine"`` (the candidate's views with the highest cosine to the query).
        geometry: ``"auto"``, ``"fundamental"`` or ``"homography"``.
        keypoints: the :class:`~simview.verify.keypoints.KeypointConfig` fields used.
        holdout_radius: metres around a probe's camera whose rows were held out.
        count: memory rows when fitted (a different count means the memory changed).
        probes: number of probes.
        accuracy_global: probes' top-1 accuracy without verification.
        accuracy_selective: with selective verification at ``threshold``.
        share_verified: share of probes below ``threshold``.
        probe_obs_ids: obs_ids of the probes.
        images: what is matched: ``"object"`` (the square crops), ``"context"`` (the context
            crops around them) or ``"surroundings"`` (context crops with the object's square
            blacked out); a query is matched with the same kind of image of itself.
        candidates: ``"all"`` (the global top ``top_n``) or ``"same-category"`` (those of
            them in the top-1's category: the choice between look-alikes; c₂ is then the
            best other instance of that category, and a query with none is not verified).
        view_pool: with ``view_mode="cosine"``: the views are chosen among the instance's
            ``view_pool`` stored views (0: among all its rows).
        centre: side of the central square, as a fraction of a verification image's side,
            where an inlier is on the object (context crops: 1 / their factor; 0: centre
            inliers not counted).
        context_weight: the probes were ranked by the object + context score at this weight
            (0: by object cosine; docs/verify.md).
    """

    confidence: Logistic
    combine: Logistic
    threshold: float
    top_n: int
    views: int
    view_mode: str
    geometry: str
    keypoints: dict[str, Any]
    holdout_radius: float
    count: int
    probes: int
    accuracy_global: float
    accuracy_selective: float
    share_verified: float
    probe_obs_ids: tuple[int, ...] = field(default=())
    images: str = "object"
    candidates: str = "all"
    view_pool: int = 0
    centre: float = 0.0
    context_weight: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """A JSON document (``verify_calibration.json`` of a memory)."""
        d = asdict(self)
        d["version"] = CALIBRATION_VERSION
        d["probe_obs_ids"] = list(self.probe_obs_ids)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any], where: str = "verify calibration") -> VerifyCalibration:
        """Read :meth:`to_json`'s document.

        Raises:
            SimViewError: a newer version or missing fields.
        """
        try:
            if int(d.get("version", 0)) > CALIBRATION_VERSION:
                raise SimViewError(
                    f"{where}: calibration version {d['version']} is newer than this SimView "
                    f"reads ({CALIBRATION_VERSION}); upgrade SimView or re-run the calibration"
                )
            lg = lambda v: Logistic(tuple(float(x) for x in v["weights"]), float(v["bias"]))  # noqa: E731
            return cls(
                confidence=lg(d["confidence"]),
                combine=lg(d["combine"]),
                threshold=float(d["threshold"]),
                top_n=int(d["top_n"]),
                views=int(d["views"]),
                view_mode=str(d["view_mode"]),
                geometry=str(d["geometry"]),
                keypoints=dict(d["keypoints"]),
                holdout_radius=float(d["holdout_radius"]),
                count=int(d["count"]),
                probes=int(d["probes"]),
                accuracy_global=float(d["accuracy_global"]),
                accuracy_selective=float(d["accuracy_selective"]),
                share_verified=float(d["share_verified"]),
                probe_obs_ids=tuple(int(x) for x in d.get("probe_obs_ids", ())),
                images=str(d.get("images", "object")),
                candidates=str(d.get("candidates", "all")),
                view_pool=int(d.get("view_pool", 0)),
                centre=float(d.get("centre", 0.0)),
                context_weight=float(d.get("context_weight", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise SimViewError(
                f"{where}: not a verification calibration ({e}); re-run the calibration"
            ) from None

    def confidence_of(self, top1: float, top2: float) -> float:
        """Calibrated P(the global top-1 is right)."""
        return float(self.confidence.prob(confidence_features(top1, top2)[None])[0])

    def should_verify(self, top1: float, top2: float) -> bool:
        """Whether a query with these global scores is verified (confidence < threshold)."""
        return self.confidence_of(top1, top2) < self.threshold


def choose_threshold(
    conf: np.ndarray, right_global: np.ndarray, right_verified: np.ndarray, min_gain: int = 1
) -> float:
    """τ maximising mean(where(conf < τ, right_verified, right_global)); ties: smallest τ.

    Args:
        conf: (P,) confidences.
        right_global: (P,) bool, global top-1 right.
        right_verified: (P,) bool, top-1 right after re-ordering.
        min_gain: the least net number of probes fixed (fixed − broken) worth verifying for.

    Returns:
        τ in {0} ∪ {between each distinct confidence and the next}; 0 when no τ beats
        verifying nothing.
    """
    c = np.asarray(conf, np.float64)
    g = np.asarray(right_global, bool)
    v = np.asarray(right_verified, bool)
    if len(c) == 0:
        return 0.0
    u = np.unique(c)  # verifying every probe with confidence <= u[k]
    delta = v.astype(int) - g.astype(int)
    gain = np.asarray([delta[c <= x].sum() for x in u])
    if gain.max() < max(min_gain, 1):
        return 0.0
    k = int(np.argmax(gain))  # first (smallest) maximum
    if k + 1 < len(u):
        return float((u[k] + u[k + 1]) / 2)
    return float(np.nextafter(u[k], np.inf))


def fit_calibration(probes: Sequence[Probe], **meta: Any) -> VerifyCalibration:
    """Fit the confidence and combination models and the threshold on probes.

    Args:
        probes: held-out memory views (at least 4, with some right and some wrong candidates).
        **meta: the other :class:`VerifyCalibration` fields (top_n, views, view_mode, geometry,
            keypoints, holdout_radius, count).

    Returns:
        The :class:`VerifyCalibration` (see the module docstring).

    Raises:
        SimViewError: too few probes to fit.
    """
    if len(probes) < 4:
        raise SimViewError(
            f"only {len(probes)} held-out views could be answered; calibration needs >= 4 "
            "(a memory with more instances and views, or a smaller holdout radius)"
        )
    top1 = np.asarray([p.cosines[0] for p in probes])
    top2 = np.asarray([p.second for p in probes])
    right_g = np.asarray([p.cand_ids[0] == p.true_id for p in probes])
    conf_model = fit_logistic(np.c_[top1, top1 - top2], right_g.astype(float))
    xs, ys = [], []
    for p in probes:
        xs.append(evidence_features(p.cosines, p.inliers, p.matches, p.centre))
        ys.append(np.asarray([c == p.true_id for c in p.cand_ids], float))
    combine = fit_logistic(np.concatenate(xs), np.concatenate(ys), nonneg=True)
    right_v = np.asarray(
        [
            p.cand_ids[int(combined_order(p.cosines, p.inliers, p.matches, combine, p.centre)[0])]
            == p.true_id
            for p in probes
        ]
    )
    conf = conf_model.prob(np.c_[top1, top1 - top2])
    min_gain = max(2, math.ceil(0.02 * len(probes)))
    useful = max(combine.weights[1:]) > 0
    tau = choose_threshold(conf, right_g, right_v, min_gain) if useful else 0.0
    sel = conf < tau
    return VerifyCalibration(
        confidence=conf_model,
        combine=combine,
        threshold=tau,
        probes=len(probes),
        accuracy_global=float(right_g.mean()),
        accuracy_selective=float(np.where(sel, right_v, right_g).mean()),
        share_verified=float(sel.mean()),
        probe_obs_ids=tuple(int(p.obs_id) for p in probes),
        **meta,
    )
