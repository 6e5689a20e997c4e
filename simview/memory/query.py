"""Answer query images from a memory: embed and retrieve (optionally verified).

``simview query`` calls this, then places a navigation goal for each answer with
:mod:`simview.nav.goal` (the memory stores and retrieves; it never renders nor loads scenes).
The encoder is rebuilt from the memory's header (``encoder_spec`` and ``weights``), so a query
is always embedded like the stored crops, and a rebuilt encoder whose weights hash differs is
refused. With ``verify`` the global ranking is
re-ranked by keypoint verification (:func:`simview.verify.rerank.verify_rankings`: ALIKED +
LightGlue + RANSAC on the top-N instances' best M crops, score' = cos + λ·min(inliers, cap)/cap);
with ``selective`` only unsure queries are re-ranked, by the memory's own calibration
(:mod:`simview.verify.selective`).

Whole photos: with ``crop="auto"`` (or ``"given"`` and a box per image) the photo is cut into
regions and each instance scored by its best region (:mod:`simview.memory.photo`); the winning
region is the answer's ``region``. A memory with context features ranks photos with boxes by
object + context (:mod:`simview.memory.context`), and its selective verifier, when given, checks
that ranking.

Latency: each answer's ``seconds`` is the batch's embedding + retrieval wall-clock divided by the
number of images, plus, when verifying, that image's own verification wall-clock.
"""

from __future__ import annotations

import logging
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from simview.errors import SimViewError
from simview.images import open_rgb
from simview.memory import encoding
from simview.memory.retrieve import Aggregate, Ranking, retrieve
from simview.memory.store import Memory

if TYPE_CHECKING:
    from simview.models import Encoder
    from simview.verify.keypoints import Matcher
    from simview.verify.rerank import VerifiedRanking, VerifyConfig
    from simview.verify.selective import SelectiveVerifier

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QueryAnswer:
    """The answer to one query image.

    Attributes:
        image: the query image path as given.
        ranking: ranked instances and nearest observations (a
            :class:`~simview.verify.rerank.VerifiedRanking` when verified: the same ``best``
            and ``instances``, each with ``cosine`` and ``inliers``).
        seconds: wall-clock seconds spent on this query (see the module docstring).
        region: (x0, y0, x1, y1) of the upright photo that scored best (None: the image was
            embedded as given, ``crop="full"`` of the paper's crops).
    """

    image: str
    ranking: Ranking | VerifiedRanking
    seconds: float = 0.0
    region: tuple[int, int, int, int] | None = None

    @property
    def verified(self) -> bool:
        """Whether the ranking was re-ranked by keypoint verification."""
        return not isinstance(self.ranking, Ranking)


def check_images(images: Sequence[Path | str]) -> list[Path]:
    """Check every query file is a readable image before any work is done.

    Each is decoded by :func:`simview.images.open_rgb` (size limits, formats, 16-bit scaling).

    Raises:
        SimViewError: naming the first file that is missing or not a decodable image.
    """
    return [path for path, _ in _decode(images)]


def _decode(images: Sequence[Path | str]) -> list[tuple[Path, np.ndarray]]:
    """Each query image's path and its (H, W, 3) uint8 pixels (:func:`simview.images.open_rgb`).

    The EXIF orientation is applied (a phone's photo comes out upright; boxes and regions are
    in the upright image's pixels).
    """
    out = []
    for p in images:
        path = Path(p).expanduser()
        if not path.is_file():
            raise SimViewError(f"query image {p} does not exist")
        out.append((path, open_rgb(path, what="query image")))
    return out


def memory_encoder(memory: Memory, weights: Path | None = None) -> Encoder:
    """Rebuild the memory's encoder from its header and check it matches.

    Args:
        memory: the memory.
        weights: a weights file to use instead of the one recorded in the header.

    Raises:
        SimViewError: when the weights are missing or their hash differs from the header's.
    """
    h = memory.header
    w = weights
    if w is None and h.weights is not None:
        if Path(h.weights).is_file():
            w = Path(h.weights)
        else:
            log.info("recorded weights %s are gone; using the default location", h.weights)
    enc = encoding.build_encoder(h.encoder_spec, weights=w)
    memory.check_encoder(enc)
    return enc


def answer_queries(
    memory: Memory,
    images: Sequence[Path | str],
    *,
    encoder: Encoder | None = None,
    weights: Path | None = None,
    top_k: int = 5,
    n_instances: int | None = None,
    aggregate: Aggregate = "max",
    batch_size: int = 64,
    precision: str = "auto",
    verify: VerifyConfig | None = None,
    matcher: Matcher | None = None,
    crop: str = "full",
    boxes: Sequence[tuple[int, int, int, int] | None] | None = None,
    selective: SelectiveVerifier | None = None,
    context_weight: float | None = None,
) -> list[QueryAnswer]:
    """Retrieve the instance for each query image.

    Args:
        memory: the instance memory.
        images: query image paths (crops or whole photos, used as given).
        encoder: the encoder to embed with (default: rebuilt from the memory's header).
        weights: weights file for the rebuilt encoder (default: the header's, else the default
            location).
        top_k: nearest observations per query.
        n_instances: ranked instances per query (None = all).
        aggregate: ``"max"`` (paper) or ``"mean"``.
        batch_size: images per forward pass.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
        verify: re-rank each ranking's first ``verify.top_n`` instances by keypoint
            verification (None = global ranking only). At least ``top_n`` instances are
            retrieved for it; the answer keeps ``n_instances`` of them.
        matcher: the keypoint matcher for ``verify`` (default: a new
            :class:`~simview.verify.keypoints.KeypointMatcher`).
        crop: ``"full"`` (embed each image as given), ``"auto"`` (whole photo: best of the
            candidate regions) or ``"given"`` (the box of ``boxes``).
        boxes: one box (x0, y0, x1, y1) or None per image, for ``crop="given"``.
        selective: calibrated selective verification of the memory
            (:func:`simview.memory.verification.load_verifier`): each query is re-ranked only
            when its calibrated confidence is below the memory's threshold (then ``verify`` is
            not used).
        context_weight: the context weight w for a memory with context features and queries
            with boxes (default: calibrated on the memory, :mod:`simview.memory.context`).

    Returns:
        One answer per image, in order.

    Raises:
        SimViewError: unreadable images, a mismatching encoder, or (with ``verify``) a memory
            without crop files, before anything is computed.
    """
    decoded = _decode(images)
    paths = [p for p, _ in decoded]
    with_context = boxes is not None and memory.context is not None
    if with_context and verify is not None:
        raise SimViewError(
            "a memory with context features verifies photos with boxes only selectively: "
            "register it with --verify-calibrate --verify-on context"
        )
    # Keypoint verification is an optional extra (torch + LightGlue): imported only when asked.
    if verify is not None:
        from simview.verify.rerank import check_memory_crops

        check_memory_crops(memory)
    if encoder is None:
        encoder = memory_encoder(memory, weights)
    else:
        memory.check_encoder(encoder)
    if with_context and boxes is not None:
        # A memory with context features: the box's square crop and its context crop.
        if any(b is None for b in boxes):
            raise SimViewError("a memory with context features needs a box for every photo")
        return _answer_photos(
            memory, images, decoded, boxes, encoder, top_k, n_instances, batch_size, precision,
            context_weight, selective,
        )  # fmt: skip
    t0 = time.perf_counter()
    n_take = n_instances
    if verify is not None and n_instances is not None:
        n_take = max(n_instances, verify.top_n)
    if selective is not None and n_instances is not None:
        n_take = max(n_instances, selective.cal.top_n, 2)
    regions: list[tuple[int, int, int, int] | None] = [None] * len(paths)
    rankings: Sequence[Ranking | VerifiedRanking]
    if crop == "full" and boxes is None:
        q = encoding.embed(
            encoder, [rgb for _, rgb in decoded], batch_size=batch_size, precision=precision
        )
        rankings = retrieve(
            memory, q, top_k=top_k, aggregate=aggregate, n_instances=n_take, encoder=encoder
        )
    else:
        from simview.memory.photo import rank_photos

        photos, q = rank_photos(
            memory, [rgb for _, rgb in decoded], encoder, crop=crop, boxes=boxes, top_k=top_k,
            n_instances=n_take, batch_size=batch_size, precision=precision,
            names=[str(p) for p in paths],
        )  # fmt: skip
        rankings = [ph.ranking for ph in photos]
        regions = [ph.region for ph in photos]
    per = (time.perf_counter() - t0) / max(len(paths), 1)
    seconds = [per] * len(paths)
    if selective is not None:
        sel = [
            selective.answer(
                _verification_view(rgb, regions[b], selective, memory), q[b], rankings[b]
            )
            for b, (_, rgb) in enumerate(decoded)
        ]
        seconds = [per + a.seconds for a in sel]
        rankings = [
            replace(a.ranking, instances=a.ranking.instances[:n_instances])
            if n_instances is not None
            else a.ranking
            for a in sel
        ]
    elif verify is not None:
        from simview.verify.rerank import verify_rankings

        ver = verify_rankings(memory, [str(p) for p in paths], q, rankings, verify, matcher)
        seconds = [per + v.seconds for v in ver]
        if n_instances is not None:
            ver = [replace(v, instances=v.instances[:n_instances]) for v in ver]
        rankings = ver
    return [
        QueryAnswer(str(img), r, float(sec), reg)
        for img, r, sec, reg in zip(images, rankings, seconds, regions, strict=True)
    ]


def _verification_view(
    rgb: np.ndarray,
    region: tuple[int, int, int, int] | None,
    selective: SelectiveVerifier,
    memory: Memory,
) -> np.ndarray:
    """What a query matches under selective verification: the kind its calibration matched.

    Object crops: the image as given (as before). Context kinds: the context crop around the
    chosen region at the memory's context factor (2 when it has none); a query without a region
    (a crop, or a whole photo answered as it is) is matched whole — a person's photo shows the
    object with its surroundings.
    """
    kind = selective.cal.images
    if kind == "object" or region is None:
        return rgb
    from simview.observe.context import DEFAULT_FACTOR, context_crop, surroundings

    factor = memory.header.context_factor or DEFAULT_FACTOR
    ctx = context_crop(rgb, region, factor)
    return surroundings(ctx, region, factor) if kind == "surroundings" else ctx


def _answer_photos(
    memory: Memory,
    images: Sequence[Path | str],
    decoded: list[tuple[Path, np.ndarray]],
    boxes: Sequence[tuple[int, int, int, int] | None],
    encoder: Encoder,
    top_k: int,
    n_instances: int | None,
    batch_size: int,
    precision: str,
    context_weight: float | None,
    selective: SelectiveVerifier | None = None,
) -> list[QueryAnswer]:
    """Whole photos with known boxes: object crop, and context when the memory has it.

    With ``selective``, the object + context ranking is what is verified: a photo whose
    confidence (the calibration's model, on the ranking's combined scores) is below the
    memory's threshold has its same-category head re-ordered by the calibrated evidence of its
    context crop against each candidate's views (docs/verify.md, "The object + context ranking,
    verified").
    """
    from simview.memory import context as mctx

    if len(boxes) != len(decoded):
        raise SimViewError(f"{len(decoded)} query images but {len(boxes)} boxes")
    t0 = time.perf_counter()
    rgbs = [rgb for _, rgb in decoded]
    factor = memory.header.context_factor
    given = [b for b in boxes if b is not None]
    obj, ctx = mctx.photo_views(rgbs, given, factor if factor is not None else 1.0)
    q = encoding.embed(encoder, obj, batch_size=batch_size, precision=precision)
    n_take = n_instances
    if selective is not None and n_instances is not None:
        n_take = max(n_instances, selective.cal.top_n, 2)
    rankings: Sequence[Ranking | VerifiedRanking]
    if memory.context is None:
        rankings = retrieve(memory, q, top_k=top_k, n_instances=n_take, encoder=encoder)
    else:
        qc = encoding.embed(encoder, ctx, batch_size=batch_size, precision=precision)
        w = _context_weight(memory) if context_weight is None else context_weight
        rankings = mctx.retrieve_with_context(memory, q, qc, w, top_k=top_k, n_instances=n_take)
    per = (time.perf_counter() - t0) / max(len(rgbs), 1)
    seconds = [per] * len(rgbs)
    if selective is not None:
        sel = [
            selective.answer(_verification_view(rgb, box, selective, memory), q[b], rankings[b])
            for b, (rgb, box) in enumerate(zip(rgbs, given, strict=True))
        ]
        seconds = [per + a.seconds for a in sel]
        rankings = [a.ranking for a in sel]
    rankings = [_first(r, n_instances) for r in rankings]
    return [
        QueryAnswer(str(img), r, sec, box)
        for img, r, sec, box in zip(images, rankings, seconds, given, strict=True)
    ]


def _first(r: Ranking | VerifiedRanking, n: int | None) -> Ranking | VerifiedRanking:
    """The ranking with only its first ``n`` instances (all with None)."""
    if n is None:
        return r
    return replace(r, instances=r.instances[:n])  # type: ignore[arg-type]  # same field in both


#: Context weights already calibrated in this process, per loaded memory (and its row count).
_WEIGHTS: weakref.WeakKeyDictionary[Memory, tuple[int, float]] = weakref.WeakKeyDictionary()


def _context_weight(memory: Memory) -> float:
    """The memory's calibrated context weight; 0 (object only) when it cannot be calibrated.

    A memory without two instances of one category has no look-alikes for the calibration to
    tell apart (:func:`simview.memory.context.calibrate`); its photos are then ranked by the
    object alone, as without context features. The weight is calibrated once per loaded memory
    in a process (1.5 s on the demo's home-2, 4,305 rows), so a service answering many photos
    pays it once.
    """
    from simview.memory import context as mctx

    got = _WEIGHTS.get(memory)
    if got is not None and got[0] == len(memory):
        return got[1]
    try:
        w = mctx.calibrate(memory).weight
    except SimViewError as e:
        log.info("context weight 0 (object only): %s", e)
        w = 0.0
    _WEIGHTS[memory] = (len(memory), w)
    return w
