"""Settings of an evaluation run: one record per stage, the demo and paper presets (SimView §IV).

:class:`EvalConfig` holds the run-wide settings and one frozen record per stage
(:class:`ExploreSettings`, :class:`QuerySettings`, :class:`FinetuneSettings`,
:class:`AriSettings`, :class:`VerifySettings`, :class:`NavSettings`). Their defaults are the
demo's (tuned for the 40-minute 2-core run); :func:`paper_config` gives the paper's. The whole
config is validated once, in :meth:`EvalConfig.__post_init__`. ``results.json`` records the
settings under the flat names of :data:`SETTINGS_KEYS` (the format's, docs/contracts.md).
No torch.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from simview.errors import SimViewError
from simview.validate import frame_size, in_range, positive

__all__ = [
    "DEMO_BUDGETS",
    "DEMO_EXPLORE",
    "KEYPOINT_LABEL",
    "SETTINGS_KEYS",
    "VERIFY_ROWS",
    "AriSettings",
    "EvalConfig",
    "ExploreSettings",
    "FinetuneSettings",
    "NavSettings",
    "QuerySettings",
    "VerifySettings",
    "demo_config",
    "differences_from_paper",
    "paper_config",
    "protocol_lines",
    "settings_record",
]

#: Rows ``--verify`` can add: the fine-tuned models verified, the pretrained ones verified, and
#: the matching-only baseline.
VERIFY_ROWS = ("simview", "pretrained", "keypoints")
KEYPOINT_LABEL = "keypoints (GOAT/Mod-IIN-style)"


@dataclass(frozen=True)
class ExploreSettings:
    """Exploration of each home (``simview explore``).

    Attributes:
        spacing: grid spacing in metres (demo 0.6; paper 0.30, the explorer's own default).
        headings: yaw angles per exploration point (demo 8; paper setting here 12).
        size: (width, height) of exploration frames (demo 320x240; paper 640x480).
        context: also keep context crops grown this factor (docs/context.md): memories then
            hold context features and retrieval combines both; None (default, the paper) none.
        pitches: camera pitch angles in degrees at every heading (default (0,), the paper's
            level camera; e.g. (0, -45) adds a frame looking down, docs/benchmarks.md).
        fill: also visit fill points where the grid leaves free space uncovered
            (:func:`simview.observe.explore.exploration_points`; default off).
    """

    spacing: float = 0.6
    headings: int = 8
    size: tuple[int, int] = (320, 240)
    context: float | None = None
    pitches: tuple[float, ...] = (0.0,)
    fill: bool = False

    def __post_init__(self) -> None:
        """Pitches as floats, so (0, -45) and (0.0, -45.0) are one setting (and one cache key)."""
        object.__setattr__(self, "pitches", tuple(float(p) for p in self.pitches))


@dataclass(frozen=True)
class QuerySettings:
    """The query pool and the per-trial draws (SimView §IV-C).

    Attributes:
        pool: goal images rendered once per instance; trials sample ``per_trial`` of them.
        per_trial: K queries per goal instance per trial (paper: 10).
        seed: seed of the pool rendering; trial t draws with ``seed + t``.
    """

    pool: int = 30
    per_trial: int = 10
    seed: int = 0


@dataclass(frozen=True)
class FinetuneSettings:
    """SimView fine-tuning of each backbone on each home.

    Attributes:
        preset: SimView preset (``a``–``d``; ``b`` = SimView) or None for no fine-tuning.
        backbones: backbones fine-tuned; None = every run encoder whose weights are present.
        runs: fine-tuning seeds per backbone; trial t uses run ``t mod runs``; None = one run
            per trial (the paper).
        seed: seed of run r is ``seed + r``.
        epochs: fine-tuning epochs (paper: 100).
        batch_size: fine-tuning batch (paper: 32).
        max_per_instance: observations per instance used for fine-tuning (None = all).
        cached: cached mode (None = the trainer's default: on for partial presets).
        bank_size: augmented views per crop in the cached bank.
        context: also train on the context crops (needs ``explore.context``; docs/context.md).
    """

    preset: str | None = "b"
    backbones: tuple[str, ...] | None = None
    runs: int | None = 1
    seed: int = 0
    epochs: int = 10
    batch_size: int = 32
    max_per_instance: int | None = 24
    cached: bool | None = None
    bank_size: int = 4
    context: bool = False


@dataclass(frozen=True)
class AriSettings:
    """The ARI table (appendix Table III).

    Attributes:
        presets: presets whose ARI is measured; () = none.
        pretrained: measure the ARI of each pretrained backbone too.
        split_seed: seed of the half/half split of each instance's observations.
        reuse_main: train the main SimView runs on the train half, so that the ARI of the main
            preset comes from the run-0 model instead of a separate fine-tune.
        n_init: k-means restarts.
    """

    presets: tuple[str, ...] = ("b",)
    pretrained: bool = True
    split_seed: int = 0
    reuse_main: bool = True
    n_init: int = 10

    @property
    def needed(self) -> bool:
        """Whether any ARI is measured (and so the observations are split in halves)."""
        return bool(self.presets or self.pretrained)


@dataclass(frozen=True)
class VerifySettings:
    """Keypoint-verification rows of the methods table (``--verify``).

    Attributes:
        enabled: add the rows (and, with navigation, a run of SimView + verification).
        rows: which of :data:`VERIFY_ROWS` to add.
        queries_per_instance: queries per goal instance in the verification subset (drawn
            once with the query seed; ~4-20 s per query per row on a 2-core CPU).
        top: instances verified per query (N).
        views: stored crops matched per instance (M; the baseline's views per instance).
        features: ``"aliked"`` or ``"disk"``.
    """

    enabled: bool = False
    rows: tuple[str, ...] = VERIFY_ROWS
    queries_per_instance: int = 2
    top: int = 5
    views: int = 3
    features: str = "aliked"


@dataclass(frozen=True)
class NavSettings:
    """InstanceImageNav episodes and navigation (``--navigate``).

    Attributes:
        enabled: navigate (SR, SPL) per home and method.
        per_instance: episodes per goal instance.
        seed: seed of the episodes (and of the sampled episode maps).
        figures: episode maps per method and home, of successes and of failures each.
    """

    enabled: bool = False
    per_instance: int = 3
    seed: int = 0
    figures: int = 1


@dataclass(frozen=True)
class ConditionSettings:
    """Query conditions and the open set (:mod:`simview.eval.conditions`).

    Attributes:
        enabled: score the four query conditions and the open set.
        per_instance: queries per goal instance in the conditions subset.
        other_per_home: queries of each other home mixed into a home's open-set trials.
        removed_share: share of the home's goal instances removed from the memory per trial.
        seed: seed of the subset, the other homes' queries and the removed instances.
    """

    enabled: bool = True
    per_instance: int = 3
    other_per_home: int = 20
    removed_share: float = 0.25
    seed: int = 0


#: ``results.json`` settings key → (stage record of :class:`EvalConfig`, "" = the config
#: itself; field), in the order the format records them.
SETTINGS_KEYS: tuple[tuple[str, str, str], ...] = (
    ("encoders", "", "encoders"),
    ("run_encoders", "", "run_encoders"),
    ("finetune_preset", "finetune", "preset"),
    ("finetune_backbones", "finetune", "backbones"),
    ("trials", "", "trials"),
    ("queries_per_instance", "queries", "per_trial"),
    ("query_pool", "queries", "pool"),
    ("query_seed", "queries", "seed"),
    ("finetune_runs", "finetune", "runs"),
    ("finetune_seed", "finetune", "seed"),
    ("explore_spacing", "explore", "spacing"),
    ("explore_headings", "explore", "headings"),
    ("explore_size", "explore", "size"),
    ("epochs", "finetune", "epochs"),
    ("batch_size", "finetune", "batch_size"),
    ("max_per_instance", "finetune", "max_per_instance"),
    ("cached", "finetune", "cached"),
    ("bank_size", "finetune", "bank_size"),
    ("ari_presets", "ari", "presets"),
    ("ari_pretrained", "ari", "pretrained"),
    ("ari_split_seed", "ari", "split_seed"),
    ("ari_reuse_main", "ari", "reuse_main"),
    ("ari_n_init", "ari", "n_init"),
    ("figure_queries", "", "figure_queries"),
    ("ranked", "", "ranked"),
    ("paper", "", "paper"),
    ("budgets", "", "budgets"),
    ("verify", "verify", "enabled"),
    ("verify_rows", "verify", "rows"),
    ("verify_queries_per_instance", "verify", "queries_per_instance"),
    ("verify_top", "verify", "top"),
    ("verify_views", "verify", "views"),
    ("verify_features", "verify", "features"),
    ("navigate", "nav", "enabled"),
    ("nav_per_instance", "nav", "per_instance"),
    ("nav_seed", "nav", "seed"),
    ("nav_figures", "nav", "figures"),
    ("explore_pitches", "explore", "pitches"),
    ("explore_fill", "explore", "fill"),
)
_PATH = {key: (section, name) for key, section, name in SETTINGS_KEYS}


@dataclass(frozen=True)
class EvalConfig:
    """Every setting of an evaluation run (defaults: tuned for the 40-minute 2-core demo).

    Attributes:
        encoders: encoder specs for pretrained rows (registry keys or ``simview:PATH``);
            None = every registered encoder. Missing weights give a row that names the file.
        run_encoders: when set, only these of ``encoders`` are run; the others (with weights
            present) are rows marked "not run" (the demo runs ``effnet-lite0`` only).
        trials: number of trials (fresh query draw per trial).
        figure_queries: queries shown in the neighbour figure and on the maps.
        ranked: instances kept per ranking (≥ 5 for top-5).
        paper: whether these are the paper's settings (recorded in the report).
        budgets: (stage, seconds) planned budgets, recorded with the timings.
        explore, queries, finetune, ari, verify, nav: the stages' settings.
    """

    encoders: tuple[str, ...] | None = None
    run_encoders: tuple[str, ...] | None = None
    trials: int = 10
    figure_queries: int = 4
    ranked: int = 5
    paper: bool = False
    budgets: tuple[tuple[str, float], ...] = ()
    explore: ExploreSettings = field(default_factory=ExploreSettings)
    queries: QuerySettings = field(default_factory=QuerySettings)
    finetune: FinetuneSettings = field(default_factory=FinetuneSettings)
    ari: AriSettings = field(default_factory=AriSettings)
    verify: VerifySettings = field(default_factory=VerifySettings)
    nav: NavSettings = field(default_factory=NavSettings)
    conditions: ConditionSettings = field(default_factory=ConditionSettings)

    def __post_init__(self) -> None:
        """Reject impossible settings with one clear line (the one place settings are checked)."""
        for key in (
            "trials",
            "queries_per_instance",
            "query_pool",
            "epochs",
            "ranked",
            "verify_queries_per_instance",
            "verify_top",
            "verify_views",
            "nav_per_instance",
        ):
            if self.setting(key) < 1:
                raise SimViewError(f"{key.replace('_', '-')} must be >= 1, got {self.setting(key)}")
        q = self.queries
        if q.pool < q.per_trial:
            raise SimViewError(
                f"--query-pool ({q.pool}) must be >= --queries-per-instance ({q.per_trial})"
            )
        if self.finetune.runs is not None and self.finetune.runs < 1:
            raise SimViewError(f"finetune-runs must be >= 1, got {self.finetune.runs}")
        positive(self.explore.spacing, "explore spacing")
        frame_size(*self.explore.size, "exploration frame size")
        if not self.explore.pitches:
            raise SimViewError("--pitch needs at least one angle")
        for p in self.explore.pitches:
            in_range(p, "--pitch", -90, 90, lo_open=True, hi_open=True, unit="degrees")
        for lst, what in ((self.encoders, "--encoders"), (self.finetune.backbones, "--backbones")):
            seen: set[str] = set()
            for e in lst or ():
                if e in seen:
                    raise SimViewError(f"{what} lists {e!r} twice; list each encoder once")
                seen.add(e)
        if len(set(self.ari.presets)) != len(self.ari.presets):
            raise SimViewError(f"--ari-presets lists a preset twice: {','.join(self.ari.presets)}")
        rows = self.verify.rows
        if not rows or any(r not in VERIFY_ROWS for r in rows):
            raise SimViewError(
                f"--verify-rows must list some of {','.join(VERIFY_ROWS)}, got "
                f"{','.join(rows) or 'none'}"
            )
        if self.verify.features not in ("aliked", "disk"):
            raise SimViewError(
                f"keypoint features must be aliked or disk, got {self.verify.features!r}"
            )
        if self.conditions.per_instance < 1 or not 0 < self.conditions.removed_share < 1:
            raise SimViewError(
                "query conditions need >= 1 query per instance and a removed share in (0, 1)"
            )
        if self.nav.figures < 0:
            raise SimViewError(f"nav-figures must be >= 0, got {self.nav.figures}")

    @property
    def n_finetune_runs(self) -> int:
        """Fine-tuning runs per backbone and home."""
        runs = self.finetune.runs
        return self.trials if runs is None else min(runs, self.trials)

    def setting(self, key: str) -> Any:
        """The value of one ``results.json`` settings key (see :data:`SETTINGS_KEYS`)."""
        section, name = _PATH[key]
        return getattr(getattr(self, section) if section else self, name)

    def replace(self, **changes: Any) -> EvalConfig:
        """A copy with ``changes``; a stage's may be a mapping of its fields to change.

        ``cfg.replace(trials=3, explore={"spacing": 1.2})`` changes ``trials`` and the
        exploration spacing and keeps the other exploration settings.
        """
        top: dict[str, Any] = {}
        for name, value in changes.items():
            current = getattr(self, name)
            stage = dataclasses.is_dataclass(current) and not isinstance(current, type)
            if stage and isinstance(value, Mapping):
                value = dataclasses.replace(current, **value)
            top[name] = value
        return dataclasses.replace(self, **top)


def paper_config(**changes: Any) -> EvalConfig:
    """The paper's settings (SimView §IV): full exploration, 100 epochs, all views, fresh seeds.

    Exploration uses simview's paper-faithful defaults (0.30 m grid, 12 headings, 640x480), a
    pool of 10 × trials goal images per instance, one fine-tuning run per trial without the
    cached bank, every observation, ARI of presets a–d each fine-tuned on the train half.
    ``changes`` as :meth:`EvalConfig.replace`.
    """
    base = EvalConfig(
        trials=10,
        paper=True,
        explore=ExploreSettings(spacing=0.30, headings=12, size=(640, 480)),
        queries=QuerySettings(pool=100, per_trial=10),
        finetune=FinetuneSettings(
            runs=None, epochs=100, batch_size=32, max_per_instance=None, cached=False, bank_size=8
        ),
        ari=AriSettings(presets=("a", "b", "c", "d"), pretrained=True, reuse_main=False),
    )
    return base.replace(**changes)


#: Planned seconds per stage for the demo on a 2-core CPU, summed over its 3 homes (total
#: 38.4 min, under the 40-minute limit). Sized from the demo's three Sweet Home 3D homes with
#: the camera looking level and 45 degrees down and fill points (2026-12-18: explore 123 s,
#: queries 286 s, register 223 s, fine-tune 550 s, register with SimView 219 s, ARI 78 s).
DEMO_BUDGETS: tuple[tuple[str, float], ...] = (
    ("generate", 90.0),
    ("explore", 240.0),
    ("queries", 300.0),
    ("split", 10.0),
    ("register", 360.0),
    ("finetune", 720.0),
    ("register-simview", 360.0),
    ("score", 15.0),
    ("ari", 120.0),
    ("figures", 90.0),
)

#: The demo's camera: level (the paper's) and 45 degrees down at every heading, plus fill
#: points where the grid leaves free space uncovered. A level camera at 1.31 m with a 63 degree
#: vertical field of view sees a chair's seat only from 1.4 m away or more; looking down too,
#: the memory sees furniture as people photograph it (docs/benchmarks.md, "How the robot
#: explores": the demo's SimView mAP 0.833 -> 0.917, the same day; docs/context.md). ``--pitch 0
#: --no-fill`` is the paper's camera.
DEMO_EXPLORE: Mapping[str, Any] = MappingProxyType({"pitches": (0.0, -45.0), "fill": True})


def demo_config(**changes: Any) -> EvalConfig:
    """The demo's settings: every registered encoder listed, ``effnet-lite0`` run, preset b.

    The camera of :data:`DEMO_EXPLORE` (level and looking down, fill points). ``changes`` as
    :meth:`EvalConfig.replace`.
    """
    base = EvalConfig(run_encoders=("effnet-lite0",), budgets=DEMO_BUDGETS)
    return base.replace(explore=DEMO_EXPLORE).replace(**changes)


def settings_record(cfg: EvalConfig) -> dict[str, Any]:
    """The ``settings`` of ``results.json``: every key of :data:`SETTINGS_KEYS`, tuples as lists."""
    out: dict[str, Any] = {}
    for key, _, _ in SETTINGS_KEYS:
        v = cfg.setting(key)
        out[key] = list(v) if isinstance(v, tuple) else v
    out["n_finetune_runs"] = cfg.n_finetune_runs
    return out


_COMPARED = (
    ("explore_spacing", "exploration grid spacing (m)"),
    ("explore_headings", "headings per exploration point"),
    ("explore_size", "exploration frame size (px)"),
    ("explore_pitches", "camera pitches at each heading (degrees)"),
    ("explore_fill", "fill points where the grid leaves free space uncovered"),
    ("query_pool", "goal images rendered per instance (trials sample K of them)"),
    ("queries_per_instance", "queries per instance per trial (K)"),
    ("trials", "trials"),
    ("finetune_runs", "fine-tuning runs (seeds) per home and backbone"),
    ("epochs", "fine-tuning epochs"),
    ("batch_size", "fine-tuning batch size"),
    ("max_per_instance", "observations per instance used for fine-tuning"),
    ("cached", "cached frozen-part bank (False = online augmentation)"),
    ("bank_size", "augmented views per crop in the bank"),
    ("ari_presets", "presets in the ARI table"),
    ("ari_reuse_main", "SimView trained on the ARI train half (shared run)"),
)


def differences_from_paper(cfg: EvalConfig) -> list[str]:
    """One line per setting of ``cfg`` that differs from :func:`paper_config`."""
    ref = paper_config()
    out = []
    for key, what in _COMPARED:
        a, b = cfg.setting(key), ref.setting(key)
        if key == "bank_size" and ref.finetune.cached is False and cfg.finetune.cached is False:
            continue
        if a != b:
            out.append(
                f"{what}: {_show(key, a)} here, {_show(key, b)} in the paper's settings (--paper)"
            )
    if cfg.finetune.runs is not None and cfg.finetune.runs < cfg.trials:
        out.append(
            f"with {cfg.n_finetune_runs} fine-tuning run(s) per home, the ± std of SimView rows "
            "reflects mostly the query draws, not fine-tuning seeds"
        )
    return out


def _show(key: str, v: Any) -> str:
    if v is None:
        return {
            "cached": "auto (on for partial presets)",
            "finetune_runs": "one per trial",
            "max_per_instance": "all",
        }.get(key, "none")
    if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}x{v[1]}"
    if isinstance(v, tuple):
        return ",".join(map(str, v)) or "none"
    return str(v)


def protocol_lines(cfg: EvalConfig) -> list[str]:
    """The protocol in words, for the report."""
    k, pool, seed = cfg.queries.per_trial, cfg.queries.pool, cfg.queries.seed
    ari, ver, nav = cfg.ari, cfg.verify, cfg.nav
    lines = [
        "Per home, every instance of the six goal categories gets goal (query) images like "
        "InstanceImageNav's; each query is cropped like the observations and embedded.",
        f"Query pool: {pool} goal images per instance are rendered once (seed {seed}); "
        f"trial t draws K = {k} of them per instance without replacement with seed "
        f"{seed} + t, the same draw for every method. An instance with fewer valid "
        "goal images contributes all it has.",
        "A query scores 1 when the top-1 retrieved instance (max cosine over each instance's "
        "stored views, then argmax; SimView eqs. 2–3) is its own instance, else 0; AP = mean "
        "over the instance's queries; mAP = mean over instances (SimView §IV-C).",
        f"{cfg.trials} trials; a SimView row's trial t uses the model fine-tuned with seed "
        f"{cfg.finetune.seed} + (t mod {cfg.n_finetune_runs}). Tables give mean ± sample "
        "std over trials; the Average column averages the homes within each trial first.",
        "Top-k accuracy and the error shares are fractions of queries (per trial, then mean ± "
        "std). Memory = every observation crop of the exploration, all categories.",
        f"ARI: each instance's observations split in half (seed {ari.split_seed}); "
        "k-means (k = number of instances, "
        f"{ari.n_init} restarts) on the features of each half; adjusted Rand index against "
        "the instance ids. Fine-tuned models see only the train half.",
        "Latency (ms per query): for an embedding row, the wall-clock of embedding the whole "
        "query pool in batches plus retrieving it, divided by the pool size (measured when the "
        "memory was registered, on this machine).",
    ]
    if ver.enabled:
        lines += [
            f"Verification rows († in Table I) are scored on one subset of the pool: "
            f"{ver.queries_per_instance} queries per goal instance drawn with seed "
            f"{seed}; the verification table gives the same model's embedding-only "
            "mAP on the same queries. '+ verification': the model's max-cosine ranking, its top "
            f"{ver.top} instances re-ranked by score' = cos + min(inliers, 50)/50, inliers "
            f"= the most RANSAC-verified {ver.features.upper()} + LightGlue matches "
            f"between the query and the instance's {ver.views} stored crops of highest "
            f"cosine. '{KEYPOINT_LABEL}': no embedding; every instance ranked by the most "
            f"inliers over {ver.views} evenly spaced stored views. SimView rows use the "
            "run-0 model.",
            "Verification latency: the query's own keypoint extraction plus LightGlue + RANSAC "
            "for each of its pairs (each measured once and charged to every query using it), plus "
            "the model's embedding latency; features of stored crops are computed once per memory "
            "(like its vectors) and not charged — their total is in results.json.",
        ]
    if nav.enabled:
        lines.append(
            f"Navigation: {nav.per_instance} InstanceImageNav-style episodes per goal instance "
            f"(seed {nav.seed}): a free start 1.5–15 m (geodesic) from the goal region, and a "
            "goal image drawn from the query pool. Retrieve (optionally verify) the goal crop's "
            "instance, plan A* on the free-space grid to the nearest free cell within 1 m of it "
            "that sees it, follow, stop. Success: stop within 1.0 m (horizontal) of the true "
            "object's surface with the object visible; SPL = S·ℓ/max(p, ℓ); SR and SPL pooled "
            "over episodes (docs/navigation.md). SimView rows use the run-0 model."
        )
    return lines
