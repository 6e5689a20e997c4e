"""Locate the instance a photo shows: retrieval (memory) plus its navigation goal (nav).

:func:`locate` is the one place a query answer becomes the record that ``simview query --json``
prints and the HTTP service returns (:meth:`Found.to_json`): it composes
:func:`simview.memory.query.answer_queries` with a navigation goal per answer
(:func:`simview.nav.goal.navigation_goal` through a :class:`GoalContext`).

``margin`` is the best instance's score minus the runner-up's; an answer whose margin is below
:data:`UNSURE_MARGIN` is ``unsure`` (two instances look about as alike to the query).

``found`` and ``confidence``: whether the photographed object is in this home as far as the
memory knows, from the memory's calibration (:mod:`simview.memory.calibrate`) applied to the
best instance's cosine. Below the operating point ``found`` is false and the ranking still
lists the closest instances. A memory without a calibration answers ``found`` true,
``confidence`` None and ``calibrated`` false (as before calibration existed). ``region`` is the
part of a whole photo that matched best (``crop="auto"`` or ``"given"``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from simview.memory.query import answer_queries
from simview.memory.retrieve import RankedInstance
from simview.memory.store import Memory
from simview.nav.goal import GoalContext, goal_context
from simview.observe.freespace import FreeSpace
from simview.render.raycast import Renderer
from simview.scene.hm3d_io import load_scene
from simview.verify.rerank import VerifiedInstance

if TYPE_CHECKING:
    from simview.models import Encoder
    from simview.verify.keypoints import Matcher
    from simview.verify.rerank import VerifyConfig
    from simview.verify.selective import SelectiveVerifier

Vec3 = tuple[float, float, float]

#: Below this score margin (best minus runner-up) an answer is ``unsure``.
UNSURE_MARGIN = 0.03


@dataclass(frozen=True)
class FoundInstance:
    """One ranked instance of an answer.

    Attributes:
        instance_id: instance id.
        category: its category.
        score: the score the ranking is sorted by (max cosine; score' once verified).
        obs_id: obs_id of its best-matching stored observation.
        crop: absolute path of that observation's crop.
        position: (x, y, z) centroid in metres, None when unknown.
        cosine: the global cosine score (verified rankings only).
        inliers: keypoint inliers, None when not verified (verified rankings only).
        verified: whether the ranking was re-ranked by keypoint verification.
    """

    instance_id: int
    category: str
    score: float
    obs_id: int
    crop: str
    position: Vec3 | None
    cosine: float | None = None
    inliers: int | None = None
    verified: bool = False

    @classmethod
    def of(cls, r: RankedInstance | VerifiedInstance) -> FoundInstance:
        """The record of a retrieved (or verified) ranked instance."""
        if isinstance(r, VerifiedInstance):
            inliers = None if r.inliers < 0 else r.inliers
            return cls(
                r.instance_id, r.category, r.score, r.obs_id, r.crop, r.position,
                r.cosine, inliers, True,
            )  # fmt: skip
        return cls(r.instance_id, r.category, r.score, r.obs_id, r.crop, r.position)

    def to_json(self) -> dict[str, Any]:
        """As ``simview query --json`` prints it; verified rankings add cosine and inliers."""
        d: dict[str, Any] = {
            "instance_id": self.instance_id,
            "category": self.category,
            "score": round(self.score, 6),
            "obs_id": self.obs_id,
            "crop": self.crop,
        }
        if self.verified:
            d["cosine"] = None if self.cosine is None else round(self.cosine, 6)
            d["inliers"] = self.inliers
        return d


@dataclass(frozen=True)
class Found:
    """The answer to one query image: the instance, where it is and where to stand.

    Attributes:
        image: the query image path as given.
        ranking: ranked instances, best first (``top_k`` of them).
        goal: navigation goal (x, y, z) of the best instance, None when not placed.
        seconds: wall-clock seconds spent retrieving (and verifying) this query.
        verified: whether the ranking was re-ranked by keypoint verification.
        margin: best score minus the runner-up's (None with a single instance).
        found: whether the object is in this home (calibrated; True when uncalibrated).
        confidence: calibrated confidence that it is (None when the memory is uncalibrated).
        region: (x0, y0, x1, y1) of the photo that matched best (None: embedded as given).
    """

    image: str
    ranking: tuple[FoundInstance, ...]
    goal: Vec3 | None
    seconds: float
    verified: bool
    margin: float | None
    found: bool = True
    confidence: float | None = None
    region: tuple[int, int, int, int] | None = None

    @property
    def calibrated(self) -> bool:
        """Whether ``found`` and ``confidence`` come from a calibration of the memory."""
        return self.confidence is not None

    @property
    def best(self) -> FoundInstance:
        """The retrieved instance."""
        return self.ranking[0]

    @property
    def unsure(self) -> bool:
        """Whether the runner-up scored within :data:`UNSURE_MARGIN` of the best."""
        return self.margin is not None and self.margin < UNSURE_MARGIN

    def to_json(self) -> dict[str, Any]:
        """The JSON object ``simview query --json`` prints for this image."""
        b = self.best
        obj: dict[str, Any] = {
            "image": self.image,
            "instance_id": b.instance_id,
            "category": b.category,
            "score": round(b.score, 6),
            "position": None if b.position is None else list(b.position),
            "goal": None if self.goal is None else list(self.goal),
            "seconds": round(self.seconds, 6),
            "found": self.found,
            "confidence": None if self.confidence is None else round(self.confidence, 6),
            "calibrated": self.calibrated,
            "region": None if self.region is None else list(self.region),
            "ranking": [r.to_json() for r in self.ranking],
        }
        if self.verified:
            obj["verified"] = True
        return obj


class GoalCache:
    """Navigation goals of a :class:`GoalContext`, each computed once (thread-safe)."""

    def __init__(self, context: GoalContext | None) -> None:
        self.context = context
        self._goals: dict[int, Vec3 | None] = {}
        self._lock = threading.Lock()

    def __call__(self, instance_id: int) -> Vec3 | None:
        """The goal of an instance (None without a context or when none is reachable)."""
        if self.context is None:
            return None
        with self._lock:
            if instance_id not in self._goals:
                self._goals[instance_id] = self.context.goal(instance_id)
            return self._goals[instance_id]


def load_goal_context(
    memory: Memory, scene_dir: Path | str | None = None
) -> tuple[GoalContext | None, str]:
    """The scene and free-space map for a memory's navigation goals.

    Args:
        memory: the memory (its sources name the scene and the free-space map).
        scene_dir: a scene to use instead of the one recorded in the memory.

    Returns:
        (context, "") or (None, a one-line note why goals cannot be computed).
    """
    if scene_dir is None:
        return goal_context(memory)
    fs_dir = memory_free_space_dir(memory)
    if fs_dir is None:
        return None, "no free-space map recorded with the observations; goals skipped"
    scene = load_scene(scene_dir)
    floors = tuple(FreeSpace.load_floors(fs_dir))
    return GoalContext(scene, floors[0], Renderer(scene, shading=False), floors), ""


def memory_free_space_dir(memory: Memory) -> Path | None:
    """The directory of the free-space map recorded with a memory's sources, if present."""
    for s in memory.header.sources:
        if s.free_space_dir and (Path(s.free_space_dir) / "free_space.npy").is_file():
            return Path(s.free_space_dir)
    return None


def locate(
    memory: Memory,
    images: Sequence[Path | str],
    *,
    goals: Callable[[int], Vec3 | None] | None = None,
    top_k: int = 5,
    encoder: Encoder | None = None,
    weights: Path | None = None,
    batch_size: int = 64,
    precision: str = "auto",
    verify: VerifyConfig | None = None,
    matcher: Matcher | None = None,
    crop: str = "full",
    boxes: Sequence[tuple[int, int, int, int] | None] | None = None,
    selective: SelectiveVerifier | None = None,
) -> list[Found]:
    """Retrieve the instance each image shows and place its navigation goal.

    Args:
        memory: the instance memory.
        images: query image paths.
        goals: an instance id's navigation goal (a :class:`GoalCache`, or
            ``GoalContext.goal``); None = no goals.
        top_k: ranked instances kept per answer (also the nearest observations retrieved).
        encoder: the memory's encoder, already built (default: rebuilt from its header).
        weights: weights file for the rebuilt encoder.
        batch_size: images per forward pass.
        precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
        verify: re-rank by keypoint verification (None = global ranking only).
        matcher: the keypoint matcher for ``verify``.
        crop: ``"full"``, ``"auto"`` or ``"given"`` (see ``answer_queries``).
        boxes: one box or None per image for ``crop="given"``.
        selective: calibrated selective verification (see ``answer_queries``).

    Returns:
        One :class:`Found` per image, in order.

    Raises:
        SimViewError: unreadable images or a mismatching encoder (see ``answer_queries``).
    """
    # One more instance than kept, so the margin to the runner-up is known at top_k = 1.
    answers = answer_queries(
        memory,
        images,
        encoder=encoder,
        weights=weights,
        top_k=top_k,
        n_instances=max(top_k, 2),
        batch_size=batch_size,
        precision=precision,
        verify=verify,
        matcher=matcher,
        crop=crop,
        boxes=boxes,
        selective=selective,
    )
    cal = memory.calibration
    cached: dict[int, Vec3 | None] = {}
    out = []
    for a in answers:
        ranked = tuple(FoundInstance.of(r) for r in a.ranking.instances)
        iid = ranked[0].instance_id
        if goals is not None and iid not in cached:
            cached[iid] = goals(iid)
        margin = ranked[0].score - ranked[1].score if len(ranked) > 1 else None
        conf = None
        if cal is not None:
            top = ranked[0].cosine if ranked[0].cosine is not None else ranked[0].score
            conf = cal.confidence(top)
        found = conf is None or conf >= cal.operating_point  # type: ignore[union-attr]
        out.append(
            Found(a.image, ranked[:top_k], cached.get(iid), a.seconds, a.verified, margin,
                  found, conf, a.region)
        )  # fmt: skip
    return out
