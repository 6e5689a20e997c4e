"""Preparing a memory for selective verification: views, cached keypoints, calibration.

:func:`prepare_verification` works from the memory alone (its vectors, crops and the camera
poses of its source observation directories), never from queries:

1. **views** — per instance, ``views`` stored crops spread over the directions the object was
   seen from (:func:`simview.verify.selective.diverse_views`; bearing = direction from the
   instance's centroid to the camera, in the floor plane; size = the longer side of the
   object's box in the frame);
2. **keypoints** of those views, extracted once (ALIKED) and kept for
   :func:`save_verification` (``verify_features.npz``, owned by :mod:`simview.memory.files`);
3. **probes** — up to ``probes_per_instance`` other crops per instance, each answered by the
   memory without every row whose camera stood within ``holdout_radius`` m of the probe's
   camera, then verified against the top candidates' views
   (:mod:`simview.verify.calibrate`);
4. **calibration** — :func:`simview.verify.calibrate.fit_calibration` on the probes.

:func:`load_verifier` rebuilds the :class:`~simview.verify.selective.SelectiveVerifier` from a
memory directory (None for memories without the files).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.memory.files import read_verification, write_verification
from simview.memory.store import Memory
from simview.memory.viewpoints import (  # re-exported: their home before viewpoints.py
    RowGeometry,
    _holdout,
    exploration_spacing,  # noqa: F401
    query_like_holdout,
    row_geometry,
)
from simview.observe.context import DEFAULT_FACTOR
from simview.observe.table import read_observations
from simview.verify.calibrate import (
    Logistic,
    Probe,
    VerifyCalibration,
    fit_calibration,
)
from simview.verify.keypoints import Features, ImageLike, KeypointConfig, KeypointMatcher
from simview.verify.rerank import check_memory_crops
from simview.verify.selective import (
    SelectiveVerifier,
    StoredViews,
    candidate_slots,
    diverse_views,
)

log = logging.getLogger(__name__)

VIEW_MODES = ("diverse", "cosine")
#: What is matched (:attr:`PrepareConfig.images`).
IMAGE_KINDS = ("object", "context", "surroundings")
#: Which of the global top candidates are verified (:attr:`PrepareConfig.candidates`).
CANDIDATE_MODES = ("all", "same-category")


@dataclass(frozen=True)
class PrepareConfig:
    """Settings of :func:`prepare_verification`.

    Attributes:
        top_n: candidates verified per query.
        views: stored views per instance.
        probes_per_instance: held-out views per instance used to calibrate.
        max_probes: most probes in all (instances evenly thinned beyond it).
        holdout_radius: metres around a probe's camera whose rows are held out (0.75: its
            point and the grid neighbours; :func:`query_like_holdout`: its point only).
        view_mode: ``"diverse"`` or ``"cosine"`` (see :mod:`simview.verify.selective`).
        geometry: ``"auto"`` (homography for planar categories), ``"fundamental"`` or
            ``"homography"``.
        size: keypoint image long side (0: the crops' own resolution).
        max_keypoints: most keypoints per image.
        batched: match a query's pairs in one batched LightGlue call.
        matching: ``"mnn"`` (default: mutual nearest descriptors, see
            :class:`~simview.verify.keypoints.KeypointConfig`) or ``"lightglue"``. On the demo
            home the two gave the same calibrated accuracy on held-out views, and MNN is an
            order of magnitude cheaper on this CPU (docs/verify.md).
        images: what is matched: ``"object"`` (the square crops, default), ``"context"`` (the
            observations' context crops, ``simview explore --context``) or ``"surroundings"``
            (the context crops with the object's square blacked out). Identical objects give
            the same object crop; their surroundings differ (docs/verify.md).
        candidates: ``"all"`` (the global top ``top_n``) or ``"same-category"`` (only those in
            the top-1's category; probes are then drawn from instances whose category has
            another instance in the memory).
        view_pool: with ``view_mode="cosine"``, the viewpoint-diverse views per instance whose
            features are stored and among which a query's ``views`` nearest in cosine are
            chosen (0: any of the instance's rows, every row's features then described and
            stored when the memory is prepared; docs/verify.md).
        context_weight: with w > 0 (a memory with context features), each probe is ranked by
            the object + context score at w (:func:`simview.memory.context.context_scores`,
            its own row's context feature as the query's), as photos with boxes are ranked
            and then verified (``answer_queries``); 0: by object cosine.
        centre_inliers: with ``images="context"``, count each pair's inliers that join the
            two crops' central squares (the objects) as a fourth piece of evidence
            (:func:`~simview.verify.selective.centre_inliers`; docs/verify.md).
    """

    top_n: int = 3
    views: int = 3
    probes_per_instance: int = 2
    max_probes: int = 120
    holdout_radius: float = 0.75
    view_mode: str = "diverse"
    geometry: str = "auto"
    size: int = 192
    max_keypoints: int = 512
    batched: bool = False
    matching: str = "mnn"
    images: str = "object"
    candidates: str = "all"
    view_pool: int = 0
    centre_inliers: bool = False
    context_weight: float = 0.0

    def __post_init__(self) -> None:
        """Reject impossible settings with one line."""
        if self.top_n < 2:
            raise SimViewError(f"verification needs top_n >= 2 candidates, got {self.top_n}")
        if self.views < 1 or self.probes_per_instance < 1 or self.max_probes < 4:
            raise SimViewError("views >= 1, probes_per_instance >= 1 and max_probes >= 4 needed")
        if not (self.holdout_radius >= 0 and math.isfinite(self.holdout_radius)):
            raise SimViewError(f"holdout radius must be >= 0 m, got {self.holdout_radius}")
        if not 0.0 <= self.context_weight <= 1.0:
            raise SimViewError(f"context weight must be in [0, 1], got {self.context_weight}")
        if self.view_mode not in VIEW_MODES:
            raise SimViewError(f"view mode must be one of {', '.join(VIEW_MODES)}")
        if self.view_pool < 0 or (self.view_pool and self.view_pool < self.views):
            raise SimViewError(
                f"view pool must be 0 or at least the {self.views} views matched, "
                f"got {self.view_pool}"
            )
        if self.view_pool and self.view_mode != "cosine":
            raise SimViewError("a view pool is chosen from by cosine: it needs view mode cosine")
        if self.geometry not in ("auto", "fundamental", "homography"):
            raise SimViewError("geometry must be auto, fundamental or homography")
        if self.candidates not in CANDIDATE_MODES:
            raise SimViewError(
                f"verification candidates must be one of {', '.join(CANDIDATE_MODES)}, "
                f"got {self.candidates!r}"
            )
        if self.images not in IMAGE_KINDS:
            raise SimViewError(
                f"verification images must be one of {', '.join(IMAGE_KINDS)}, got {self.images!r}"
            )

    def keypoint_config(self) -> KeypointConfig:
        """The matcher settings."""
        return KeypointConfig(
            size=self.size, max_keypoints=self.max_keypoints, matching=self.matching
        )


#: Views per candidate matched when context crops are verified (the cosine-nearest among all
#: of its rows). On the look-down demo's home-1 (SimView, object + context ranking) 3 / 6 / 12 /
#: 24 views gave a twins' same-class share of 0.191 (the calibration verifies nothing) / 0.109 /
#: 0.094 / 0.099 against 0.191 without verification; 12 was also the best of 6 / 12 on homes 0
#: and 2 (docs/verify.md, docs/benchmarks.md).
CONTEXT_VIEWS = 12


def context_prepare_config(
    memory: Memory, images: str = "context", candidates: str = "all"
) -> PrepareConfig:
    """The settings context verification was measured with (``register --verify-on context``).

    Mutual nearest ALIKED descriptors at 256 px; each candidate's :data:`CONTEXT_VIEWS` views
    nearest the query in feature space, among all its rows (diverse views see other
    surroundings; every row's keypoints are stored with the memory); 6 probes per instance (at
    most 400) that hold out only their own exploration point (:func:`query_like_holdout`: with
    the grid neighbours held out too, probes were much harder than queries and the calibration
    switched verification off on homes 0 and 1 of the demo). About 0.15 s a verified query
    on two cores, where LightGlue with 3 views took 1.4 s for about the same gain (docs/verify.md).
    """
    return PrepareConfig(
        images=images, candidates=candidates, matching="mnn", size=256, view_mode="cosine",
        views=CONTEXT_VIEWS, probes_per_instance=6, max_probes=400,
        holdout_radius=query_like_holdout(memory),
    )  # fmt: skip


def verification_images(
    memory: Memory, kind: str, obs_dir: Path | str | None = None
) -> Callable[[int], ImageLike]:
    """Memory row → the image verification matches for it.

    Args:
        memory: the memory.
        kind: one of :data:`IMAGE_KINDS`.
        obs_dir: for context kinds, an observation directory with context crops whose obs_ids
            include the memory's (default: each row's own source directory).

    Raises:
        SimViewError: an unknown kind, or a row whose observations have no context crop.
    """
    if kind == "object":
        return lambda r: str(memory.crop[r])
    if kind not in IMAGE_KINDS:
        raise SimViewError(f"verification images must be one of {', '.join(IMAGE_KINDS)}")
    dirs = [Path(s.path) for s in memory.header.sources] if obs_dir is None else [Path(obs_dir)]
    found: dict[tuple[int, int], tuple[str, tuple[int, int, int, int], float]] = {}
    for s, d in enumerate(dirs):
        t = read_observations(
            d, columns=("obs_id", "x0", "y0", "x1", "y1"), optional=("context", "context_factor")
        )
        if "context" not in t.column_names:
            raise SimViewError(
                f"{d}: the observations have no context crops; explore with `simview explore "
                "--context` to verify on context"
            )
        box = np.stack([t.array(c, np.int64) for c in ("x0", "y0", "x1", "y1")], axis=1)
        fac = t.array("context_factor", np.float64)
        ids = t.array("obs_id", np.int64)
        for o, p, b, f in zip(ids, t.files("context"), box, fac, strict=True):
            found[(s, int(o))] = (str(p), (int(b[0]), int(b[1]), int(b[2]), int(b[3])), float(f))
    one = obs_dir is not None
    src = np.zeros(len(memory), np.int64) if one else np.asarray(memory.source, np.int64)
    where = list(
        zip(src.tolist(), np.asarray(memory.source_obs_id, np.int64).tolist(), strict=True)
    )
    missing = [w for w in where if w not in found]
    if missing:
        raise SimViewError(
            f"{len(missing)} memory rows (obs_id {missing[0][1]} first) have no context crop "
            f"in {dirs[missing[0][0]]}"
        )
    if kind == "context":
        return lambda r: found[where[r]][0]

    def surround(r: int) -> ImageLike:
        from simview.images import open_rgb
        from simview.observe.context import surroundings

        path, box, factor = found[where[r]]
        return surroundings(open_rgb(path), box, factor)

    return surround


def centre_fraction(memory: Memory, cfg: PrepareConfig, obs_dir: Path | str | None = None) -> float:
    """Where the object is in the images verification matches, as a fraction of their side.

    Context crops (``cfg.images == "context"``) hold the object's square crop in their central
    1 / factor (:mod:`simview.observe.context`); the factor is read from the observations (the
    smallest one when they differ, so the square never takes in more than the object). 0 for
    object crops (the object is the whole crop) and surroundings (the object is blacked out):
    no centre inliers are counted.
    """
    if not cfg.centre_inliers or cfg.images != "context":
        return 0.0
    dirs = [Path(s.path) for s in memory.header.sources] if obs_dir is None else [Path(obs_dir)]
    factors: list[float] = []
    for d in dirs:
        t = read_observations(d, columns=("obs_id",), optional=("context_factor",))
        if "context_factor" in t.column_names:
            f = t.array("context_factor", np.float64)
            factors.extend(np.unique(f[np.isfinite(f)]).tolist())
    factor = min(factors) if factors else DEFAULT_FACTOR
    return 1.0 / factor if factor > 1.0 else 0.0


def _segments(memory: Memory) -> dict[int, np.ndarray]:
    ends = np.r_[memory.segment_starts[1:], len(memory)]
    return {
        int(i): np.arange(s, e, dtype=np.int64)
        for i, s, e in zip(
            memory.segment_ids.tolist(), memory.segment_starts.tolist(), ends.tolist(), strict=True
        )
    }


def choose_views(memory: Memory, geo: RowGeometry, k: int) -> dict[int, np.ndarray]:
    """Instance id → (≤ k,) memory rows of its viewpoint-diverse verification views."""
    return {
        i: rows[diverse_views(geo.bearing[rows], geo.extent[rows], k)]
        for i, rows in _segments(memory).items()
    }


def choose_probes(
    memory: Memory,
    views: dict[int, np.ndarray],
    per_instance: int,
    max_probes: int,
    same_category: bool = False,
) -> np.ndarray:
    """Memory rows held out to calibrate: per instance, non-view rows spread evenly by index.

    With ``same_category`` only instances whose category has another instance in the memory.
    """
    seg = _segments(memory)
    if same_category:
        cats = [_category(memory, i) for i in seg]
        seg = {i: r for i, r in seg.items() if cats.count(_category(memory, i)) > 1}
    per = per_instance
    while per > 1 and per * len(seg) > max_probes:
        per -= 1
    out = []
    for i, rows in seg.items():
        rest = np.setdiff1d(rows, views.get(i, np.zeros(0, np.int64)))
        if len(rest) == 0:
            continue
        pick = np.unique(np.round(np.linspace(0, len(rest) - 1, per + 2)[1:-1]).astype(np.int64))
        out.extend(rest[pick].tolist())
    out = sorted(out)
    if len(out) > max_probes:
        out = [out[j] for j in np.round(np.linspace(0, len(out) - 1, max_probes)).astype(int)]
    return np.asarray(out, np.int64)


def _category(memory: Memory, iid: int) -> str:
    rec = memory.instances.get(int(iid))
    return rec.category if rec is not None else "unknown"


def _mask(held: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """A filter telling which of some rows are held out."""

    def f(rows: np.ndarray) -> np.ndarray:
        return np.asarray(held[rows], bool)

    return f


def global_top(
    memory: Memory,
    q: np.ndarray,
    held: np.ndarray,
    n: int,
    q_ctx: np.ndarray | None = None,
    weight: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Max-cosine ranking without the ``held`` rows: (ids (≤n,), scores (all remaining,)).

    With ``q_ctx`` and ``weight`` > 0: the object + context score instead
    (:func:`simview.memory.context.context_scores`).
    """
    if q_ctx is not None and weight > 0:
        from simview.memory.context import context_scores

        m, _ = context_scores(memory, q[None], q_ctx[None], weight, mask=held[None])
        best = m[0]
    else:
        sims = np.asarray(memory.vectors, np.float32) @ q.astype(np.float32)
        sims = np.where(held, -np.inf, sims)
        best = np.maximum.reduceat(sims, memory.segment_starts)
    ids = np.asarray(memory.segment_ids, np.int64)
    live = np.isfinite(best)
    ids, best = ids[live], best[live]
    order = np.lexsort((ids, -best))
    return ids[order][:n], best[order].astype(np.float64)


@dataclass(frozen=True)
class PreparedVerification:
    """A memory's verification views, their features and the fitted calibration.

    Attributes:
        calibration: the fitted :class:`~simview.verify.calibrate.VerifyCalibration`.
        views: the :class:`~simview.verify.selective.StoredViews`.
        seconds: wall-clock of each part (``views``, ``probes``, ``fit``).
        probes: the held-out views the calibration was fitted on.
    """

    calibration: VerifyCalibration
    views: StoredViews
    seconds: dict[str, float]
    probes: tuple[Probe, ...] = ()


def prepare_verification(
    memory: Memory,
    cfg: PrepareConfig | None = None,
    matcher: KeypointMatcher | None = None,
    progress: Callable[[int, int], None] | None = None,
    images: Callable[[int], ImageLike] | None = None,
    centre: float | None = None,
) -> PreparedVerification:
    """Choose views, extract their keypoints, answer held-out views and fit the calibration.

    Args:
        memory: a memory with crop files.
        cfg: settings.
        matcher: the keypoint matcher (default: one with ``cfg.keypoint_config()``).
        progress: called with (done, total) after each probe.
        images: memory row → the image matched (default: :func:`verification_images` of
            ``cfg.images`` from the memory's sources).
        centre: the central-square fraction of the images where inliers are on the object
            (default: :func:`centre_fraction`).

    Returns:
        :class:`PreparedVerification` (see the module docstring); only memory views are used.

    Raises:
        SimViewError: no crop files, or too few probes to fit.
    """
    cfg = cfg or PrepareConfig()
    if cfg.images == "object":
        check_memory_crops(memory)
    if cfg.context_weight > 0 and memory.context is None:
        raise SimViewError(
            "probes ranked with context need a memory with context features "
            "(explore --context, then register)"
        )
    image = images or verification_images(memory, cfg.images)
    centre = centre_fraction(memory, cfg) if centre is None else float(centre)
    matcher = matcher or KeypointMatcher(cfg.keypoint_config())
    t0 = time.perf_counter()
    geo = row_geometry(memory)
    if cfg.view_mode == "cosine" and not cfg.view_pool:
        # any row may be a query's nearest view: all are stored, and probes may be any row
        # (the holdout around a probe's camera keeps the rows seen from there out of its answer)
        rows, not_probes = _segments(memory), {}
    else:
        rows = choose_views(memory, geo, cfg.view_pool or cfg.views)
        not_probes = rows
    stored = sorted(int(r) for v in rows.values() for r in v)
    feats: dict[int, Features] = {}
    for k, r in enumerate(stored):
        feats[r] = stored_features(matcher.features(image(r)))
        if (k + 1) % 500 == 0:
            log.info("verification views described: %d of %d", k + 1, len(stored))
    t1 = time.perf_counter()
    meta: dict[str, Any] = {
        "top_n": cfg.top_n,
        "views": cfg.views,
        "view_mode": cfg.view_mode,
        "geometry": cfg.geometry,
        "keypoints": asdict(matcher.cfg),
        "holdout_radius": cfg.holdout_radius,
        "count": len(memory),
        "images": cfg.images,
        "candidates": cfg.candidates,
        "view_pool": cfg.view_pool,
        "centre": centre,
        "context_weight": cfg.context_weight,
    }
    views = StoredViews(rows, feats)
    unfitted = VerifyCalibration(
        Logistic((0.0, 0.0), 0.0), Logistic((0.0, 0.0, 0.0, 0.0), 0.0), 0.0, probes=0,
        accuracy_global=0.0, accuracy_selective=0.0, share_verified=0.0, **meta,
    )  # fmt: skip
    ver = SelectiveVerifier(memory, unfitted, views, matcher, image)
    same = cfg.candidates == "same-category"
    probe_rows = choose_probes(memory, not_probes, cfg.probes_per_instance, cfg.max_probes, same)
    probes = []
    rows_of = _segments(memory)
    for j, r in enumerate(probe_rows.tolist()):
        held = _holdout(geo, r, cfg.holdout_radius)
        q = np.asarray(memory.vectors[r], np.float32)
        qc = None if memory.context is None else np.asarray(memory.context[r], np.float32)
        ids, scores = global_top(memory, q, held, cfg.top_n, qc, cfg.context_weight)
        true = int(memory.instance_id[r])
        seg = rows_of[true]
        if len(ids) < 2 or held[seg].all():
            continue  # the probe's instance has no view left: no query could find it
        keep = candidate_slots([_category(memory, int(i)) for i in ids], unfitted)
        if len(keep) < 2:
            continue  # nothing a query like it would verify
        ids, scores = ids[keep], scores[keep]
        fq = matcher.features(image(r))
        ev = ver.evidence(fq, ids.tolist(), q, _mask(held), cfg.batched)
        probes.append(
            Probe(
                obs_id=int(memory.obs_id[r]),
                true_id=true,
                cand_ids=tuple(int(i) for i in ids),
                cosines=tuple(float(s) for s in scores[: len(ids)]),
                inliers=tuple(int(k) for k in ev.inliers),
                matches=tuple(int(k) for k in ev.matches),
                second=float(scores[1]),
                centre=tuple(int(k) for k in ev.centre) if centre else (),
            )
        )
        if progress is not None:
            progress(j + 1, len(probe_rows))
    t2 = time.perf_counter()
    cal = fit_calibration(probes, **meta)
    t3 = time.perf_counter()
    log.info(
        "verification calibrated on %d held-out views: top-1 %.3f -> %.3f verifying %.0f%% "
        "(threshold %.3f)",
        cal.probes, cal.accuracy_global, cal.accuracy_selective, 100 * cal.share_verified,
        cal.threshold,
    )  # fmt: skip
    secs = {"views": t1 - t0, "probes": t2 - t1, "fit": t3 - t2}
    return PreparedVerification(cal, views, secs, tuple(probes))


def stored_features(f: Features) -> Features:
    """A view's features as stored: descriptors rounded to float16 (half the file).

    The calibration is fitted with the rounded descriptors, so queries and probes see the same
    stored views (ALIKED descriptors are unit vectors: the rounding moves each by < 5e-4).
    """
    d = np.asarray(f.descriptors, np.float32).astype(np.float16).astype(np.float32)
    return Features(np.asarray(f.keypoints, np.float32), d, f.image_size)


def save_verification(mem_dir: Path | str, prepared: PreparedVerification, memory: Memory) -> Path:
    """Store the views' features and the calibration in the memory directory."""
    order = sorted(prepared.views.features)
    fs: list[Features] = [prepared.views.features[r] for r in order]
    off = np.r_[0, np.cumsum([len(f) for f in fs])].astype(np.int64)
    dim = fs[0].descriptors.shape[1] if fs else 0
    arrays = {
        "obs_id": np.asarray([int(memory.obs_id[r]) for r in order], np.int64),
        "offsets": off,
        "keypoints": np.concatenate([f.keypoints for f in fs]) if fs else np.zeros((0, 2)),
        "descriptors": (
            np.concatenate([f.descriptors for f in fs]) if fs else np.zeros((0, dim))
        ).astype(np.float16),
        "sizes": np.asarray([f.image_size for f in fs], np.int64).reshape(-1, 2),
    }
    return write_verification(mem_dir, prepared.calibration.to_json(), arrays)


def load_verifier(
    mem_dir: Path | str, memory: Memory, matcher: KeypointMatcher | None = None
) -> SelectiveVerifier | None:
    """The memory's :class:`~simview.verify.selective.SelectiveVerifier`, None without files.

    Raises:
        SimViewError: malformed files, or a calibration of a different memory (row count or
            obs_ids that are not the memory's).
    """
    got = read_verification(mem_dir)
    if got is None:
        return None
    doc, a = got
    cal = VerifyCalibration.from_json(doc, str(mem_dir))
    if cal.count != len(memory):
        raise SimViewError(
            f"{mem_dir}: the verification calibration is for {cal.count} rows, the memory has "
            f"{len(memory)}; re-run `simview register --verify-calibrate`"
        )
    at = {int(o): r for r, o in enumerate(memory.obs_id.tolist())}
    feats: dict[int, Features] = {}
    for v, o in enumerate(a["obs_id"].tolist()):
        if int(o) not in at:
            raise SimViewError(f"{mem_dir}: verification view obs_id {o} is not in the memory")
        s, e = int(a["offsets"][v]), int(a["offsets"][v + 1])
        feats[at[int(o)]] = Features(
            a["keypoints"][s:e],
            np.asarray(a["descriptors"][s:e], np.float32),
            (int(a["sizes"][v][0]), int(a["sizes"][v][1])),
        )
    rows: dict[int, list[int]] = {}
    for r in sorted(feats):
        rows.setdefault(int(memory.instance_id[r]), []).append(r)
    views = StoredViews({i: np.asarray(v, np.int64) for i, v in rows.items()}, feats)
    matcher = matcher or KeypointMatcher(KeypointConfig(**cal.keypoints))
    # stored views need no image; a cosine-chosen view is read from the calibration's kind
    lazy = (
        None
        if cal.view_mode != "cosine" or cal.images == "object"
        else verification_images(memory, cal.images)
    )
    return SelectiveVerifier(memory, cal, views, matcher, lazy)
