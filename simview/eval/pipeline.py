"""The paper's experiment end to end: explore → queries → register → fine-tune → retrieve → report.

``simview evaluate`` and ``simview demo`` call :func:`evaluate`. For every home it runs (or
reuses, see :mod:`simview.eval.cache`) each stage under ``REPORT_DIR/work/<home>/``:

- ``explore/``: the observation directory (``simview explore``);
- ``queries/``: a query *pool* of ``query_pool`` goal images per instance, rendered once;
- ``split-<seed>/``: the train half of each instance's observations (appendix Table III);
- ``memory/<method>/`` + ``qfeat/<method>.npy``: the memory of the observations and the pool's
  query features, per encoder (pretrained) and per fine-tuned checkpoint;
- ``finetune/<backbone>-<preset>-s<seed>/``: SimView fine-tuning runs;
- ``verify/<row>.json`` (``--verify``): verified / keypoint rankings of the verification subset
  (:mod:`simview.eval.verification`); stored-crop keypoint features are cached in
  ``REPORT_DIR/work/keypoint-features``;
- ``episodes/`` + ``nav/<method>/`` (``--navigate``): InstanceImageNav episodes whose goal images
  come from the query pool (:func:`simview.nav.episodes.make_episodes`) and one
  ``simview navigate`` run per method (:func:`simview.nav.navigate.run_navigation`).

The protocol (SimView §IV-C): trial t draws K = ``queries_per_instance`` queries per goal
instance from the pool with seed ``query_seed + t`` (the same draw for every method), and uses
the SimView model fine-tuned with seed ``finetune_seed + (t mod finetune_runs)``; each query
scores 1 when its top-1 retrieved instance is its own; AP per instance, mAP over instances;
mean ± std over trials. Latency (ms per query) of an embedding row: the wall-clock of embedding
the whole pool (batched) plus retrieving it, divided by the pool size. Verification rows are
scored on one seeded subset of the pool (``verify_queries_per_instance`` per instance), beside the
embedding-only numbers of the same model on the same subset. Torch is only reached through the
upstream stages, lazily.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from simview import __version__
from simview.errors import SimViewError
from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.ari import kmeans_ari, split_views
from simview.eval.cache import file_fingerprint, is_fresh, stage_key, write_stamp
from simview.eval.metrics import RetrievalScores, sample_queries, score_rankings
from simview.eval.report import write_atomic, write_report

log = logging.getLogger(__name__)

__all__ = [
    "EvalConfig",
    "EvalOutcome",
    "HomeSource",
    "MethodPlan",
    "check_out_dir",
    "demo_config",
    "differences_from_paper",
    "evaluate",
    "paper_config",
    "plan_methods",
    "resolve_homes",
]

Progress = Callable[[str], None]

#: Rows ``--verify`` can add: the fine-tuned models verified, the pretrained ones verified, and
#: the matching-only baseline.
VERIFY_ROWS = ("simview", "pretrained", "keypoints")
KEYPOINT_LABEL = "keypoints (GOAT/Mod-IIN-style)"


@dataclass(frozen=True)
class EvalConfig:
    """Every setting of an evaluation run (defaults: tuned for the 40-minute 2-core demo).

    Attributes:
        encoders: encoder specs for pretrained rows (registry keys or ``simview:PATH``);
            None = every registered encoder. Missing weights give a row that names the file.
        run_encoders: when set, only these of ``encoders`` are run; the others (with weights
            present) are rows marked "not run" (the demo runs ``effnet-lite0`` only).
        finetune_preset: SimView preset (``a``–``d``; ``b`` = SimView) or None for no fine-tuning.
        finetune_backbones: backbones fine-tuned with ``finetune_preset``; None = every run
            encoder whose weights are present (registry keys only).
        trials: number of trials (fresh query draw per trial).
        queries_per_instance: K queries per goal instance per trial (paper: 10).
        query_pool: goal images rendered once per instance; trials sample K of them.
        query_seed: seed of the pool rendering; trial t draws with ``query_seed + t``.
        finetune_runs: fine-tuning seeds per backbone; trial t uses run ``t mod finetune_runs``;
            None = one run per trial (the paper).
        finetune_seed: seed of run r is ``finetune_seed + r``.
        explore_spacing: exploration grid spacing in metres (paper: 0.30).
        explore_headings: yaw angles per exploration point (paper setting here: 12).
        explore_size: (width, height) of exploration frames (paper: 640x480).
        epochs: fine-tuning epochs (paper: 100).
        batch_size: fine-tuning batch (paper: 32).
        max_per_instance: observations per instance used for fine-tuning (None = all).
        cached: fine-tuning cached mode (None = the trainer's default: on for partial presets).
        bank_size: augmented views per crop in the cached bank.
        ari_presets: presets whose ARI is measured (appendix Table III); () = none.
        ari_pretrained: measure the ARI of each pretrained backbone too.
        ari_split_seed: seed of the half/half split of each instance's observations.
        ari_reuse_main: train the main SimView runs on the train half, so that the ARI of
            ``finetune_preset`` comes from the run-0 model instead of a separate fine-tune.
        ari_n_init: k-means restarts.
        figure_queries: queries shown in the neighbour figure and on the maps.
        ranked: instances kept per ranking (≥ 5 for top-5).
        paper: whether these are the paper's settings (recorded in the report).
        budgets: (stage, seconds) planned budgets, recorded with the timings.
        verify: add keypoint-verification rows to the methods table (and, with ``navigate``,
            a navigation run of SimView + verification).
        verify_rows: which of :data:`VERIFY_ROWS` to add.
        verify_queries_per_instance: queries per goal instance in the verification subset
            (drawn once with ``query_seed``; ~4-20 s per query per row on a 2-core CPU).
        verify_top: instances verified per query (N).
        verify_views: stored crops matched per instance (M; the baseline's views per instance).
        verify_features: ``"aliked"`` or ``"disk"``.
        navigate: InstanceImageNav episodes and navigation (SR, SPL) per home and method.
        nav_per_instance: episodes per goal instance.
        nav_seed: seed of the episodes (and of the sampled episode maps).
        nav_figures: episode maps per method and home, of successes and of failures each.
    """

    encoders: tuple[str, ...] | None = None
    run_encoders: tuple[str, ...] | None = None
    finetune_preset: str | None = "b"
    finetune_backbones: tuple[str, ...] | None = None
    trials: int = 10
    queries_per_instance: int = 10
    query_pool: int = 30
    query_seed: int = 0
    finetune_runs: int | None = 1
    finetune_seed: int = 0
    explore_spacing: float = 0.6
    explore_headings: int = 8
    explore_size: tuple[int, int] = (320, 240)
    epochs: int = 10
    batch_size: int = 32
    max_per_instance: int | None = 24
    cached: bool | None = None
    bank_size: int = 4
    ari_presets: tuple[str, ...] = ("b",)
    ari_pretrained: bool = True
    ari_split_seed: int = 0
    ari_reuse_main: bool = True
    ari_n_init: int = 10
    figure_queries: int = 4
    ranked: int = 5
    paper: bool = False
    budgets: tuple[tuple[str, float], ...] = ()
    verify: bool = False
    verify_rows: tuple[str, ...] = VERIFY_ROWS
    verify_queries_per_instance: int = 2
    verify_top: int = 5
    verify_views: int = 3
    verify_features: str = "aliked"
    navigate: bool = False
    nav_per_instance: int = 3
    nav_seed: int = 0
    nav_figures: int = 1

    def __post_init__(self) -> None:
        """Reject impossible settings with one clear line."""
        for name in (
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
            if getattr(self, name) < 1:
                raise SimViewError(
                    f"{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}"
                )
        if self.query_pool < self.queries_per_instance:
            raise SimViewError(
                f"--query-pool ({self.query_pool}) must be >= --queries-per-instance "
                f"({self.queries_per_instance})"
            )
        if self.finetune_runs is not None and self.finetune_runs < 1:
            raise SimViewError(f"finetune-runs must be >= 1, got {self.finetune_runs}")
        if not self.explore_spacing > 0:
            raise SimViewError(f"explore spacing must be > 0, got {self.explore_spacing}")
        for lst, what in ((self.encoders, "--encoders"), (self.finetune_backbones, "--backbones")):
            if lst is None:
                continue
            seen: set[str] = set()
            for e in lst:
                if e in seen:
                    raise SimViewError(f"{what} lists {e!r} twice; list each encoder once")
                seen.add(e)
        if len(set(self.ari_presets)) != len(self.ari_presets):
            raise SimViewError(f"--ari-presets lists a preset twice: {','.join(self.ari_presets)}")
        bad = [r for r in self.verify_rows if r not in VERIFY_ROWS]
        if bad or not self.verify_rows:
            raise SimViewError(
                f"--verify-rows must list some of {','.join(VERIFY_ROWS)}, got "
                f"{','.join(self.verify_rows) or 'none'}"
            )
        if self.verify_features not in ("aliked", "disk"):
            raise SimViewError(
                f"keypoint features must be aliked or disk, got {self.verify_features!r}"
            )
        if self.nav_figures < 0:
            raise SimViewError(f"nav-figures must be >= 0, got {self.nav_figures}")

    @property
    def n_finetune_runs(self) -> int:
        """Fine-tuning runs per backbone and home."""
        return self.trials if self.finetune_runs is None else min(self.finetune_runs, self.trials)


def paper_config(**overrides: Any) -> EvalConfig:
    """The paper's settings (SimView §IV): full exploration, 100 epochs, all views, fresh seeds.

    Exploration uses simview's paper-faithful defaults (0.30 m grid, 12 headings, 640x480), a
    pool of 10 × trials goal images per instance, one fine-tuning run per trial without the
    cached bank, every observation, ARI of presets a–d each fine-tuned on the train half.
    """
    base = EvalConfig(
        trials=10,
        queries_per_instance=10,
        query_pool=100,
        finetune_runs=None,
        explore_spacing=0.30,
        explore_headings=12,
        explore_size=(640, 480),
        epochs=100,
        batch_size=32,
        max_per_instance=None,
        cached=False,
        bank_size=8,
        ari_presets=("a", "b", "c", "d"),
        ari_pretrained=True,
        ari_reuse_main=False,
        paper=True,
    )
    return dataclasses.replace(base, **overrides)


#: Planned seconds per stage for the demo on a 2-core CPU, summed over its 3 homes (total
#: 35 min, under the 40-minute limit). Sized from home 0 at the demo's exploration settings:
#: 178 points, 1424 frames, 2599 crops of 32 instances; effnet-lite0 embeds ~35 crops/s here.
DEMO_BUDGETS: tuple[tuple[str, float], ...] = (
    ("generate", 90.0),
    ("explore", 240.0),
    ("queries", 300.0),
    ("split", 10.0),
    ("register", 360.0),
    ("finetune", 600.0),
    ("register-simview", 360.0),
    ("score", 15.0),
    ("ari", 60.0),
    ("figures", 90.0),
)


def demo_config(**overrides: Any) -> EvalConfig:
    """The demo's settings: every registered encoder listed, ``effnet-lite0`` run, preset b."""
    base = EvalConfig(run_encoders=("effnet-lite0",), budgets=DEMO_BUDGETS)
    return dataclasses.replace(base, **overrides)


_COMPARED = (
    ("explore_spacing", "exploration grid spacing (m)"),
    ("explore_headings", "headings per exploration point"),
    ("explore_size", "exploration frame size (px)"),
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
    for name, what in _COMPARED:
        a, b = getattr(cfg, name), getattr(ref, name)
        if name == "bank_size" and ref.cached is False and cfg.cached is False:
            continue
        if a != b:
            out.append(
                f"{what}: {_show(name, a)} here, {_show(name, b)} in the paper's settings (--paper)"
            )
    if cfg.finetune_runs is not None and cfg.finetune_runs < cfg.trials:
        out.append(
            f"with {cfg.n_finetune_runs} fine-tuning run(s) per home, the ± std of SimView rows "
            "reflects mostly the query draws, not fine-tuning seeds"
        )
    return out


def _show(name: str, v: Any) -> str:
    if v is None:
        return {
            "cached": "auto (on for partial presets)",
            "finetune_runs": "one per trial",
            "max_per_instance": "all",
        }.get(name, "none")
    if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int) for x in v):
        return f"{v[0]}x{v[1]}"
    if isinstance(v, tuple):
        return ",".join(map(str, v)) or "none"
    return str(v)


def protocol_lines(cfg: EvalConfig) -> list[str]:
    """The protocol in words, for the report."""
    k, pool = cfg.queries_per_instance, cfg.query_pool
    lines = [
        "Per home, every instance of the six goal categories gets goal (query) images like "
        "InstanceImageNav's; each query is cropped like the observations and embedded.",
        f"Query pool: {pool} goal images per instance are rendered once (seed {cfg.query_seed}); "
        f"trial t draws K = {k} of them per instance without replacement with seed "
        f"{cfg.query_seed} + t, the same draw for every method. An instance with fewer valid "
        "goal images contributes all it has.",
        "A query scores 1 when the top-1 retrieved instance (max cosine over each instance's "
        "stored views, then argmax; SimView eqs. 2–3) is its own instance, else 0; AP = mean "
        "over the instance's queries; mAP = mean over instances (SimView §IV-C).",
        f"{cfg.trials} trials; a SimView row's trial t uses the model fine-tuned with seed "
        f"{cfg.finetune_seed} + (t mod {cfg.n_finetune_runs}). Tables give mean ± sample "
        "std over trials; the Average column averages the homes within each trial first.",
        "Top-k accuracy and the error shares are fractions of queries (per trial, then mean ± "
        "std). Memory = every observation crop of the exploration, all categories.",
        f"ARI: each instance's observations split in half (seed {cfg.ari_split_seed}); "
        "k-means (k = number of instances, "
        f"{cfg.ari_n_init} restarts) on the features of each half; adjusted Rand index against "
        "the instance ids. Fine-tuned models see only the train half.",
        "Latency (ms per query): for an embedding row, the wall-clock of embedding the whole "
        "query pool in batches plus retrieving it, divided by the pool size (measured when the "
        "memory was registered, on this machine).",
    ]
    if cfg.verify:
        lines += [
            f"Verification rows († in Table I) are scored on one subset of the pool: "
            f"{cfg.verify_queries_per_instance} queries per goal instance drawn with seed "
            f"{cfg.query_seed}; the verification table gives the same model's embedding-only "
            "mAP on the same queries. '+ verification': the model's max-cosine ranking, its top "
            f"{cfg.verify_top} instances re-ranked by score' = cos + min(inliers, 50)/50, inliers "
            f"= the most RANSAC-verified {cfg.verify_features.upper()} + LightGlue matches "
            f"between the query and the instance's {cfg.verify_views} stored crops of highest "
            f"cosine. '{KEYPOINT_LABEL}': no embedding; every instance ranked by the most "
            f"inliers over {cfg.verify_views} evenly spaced stored views. SimView rows use the "
            "run-0 model.",
            "Verification latency: the query's own keypoint extraction plus LightGlue + RANSAC "
            "for each of its pairs (each measured once and charged to every query using it), plus "
            "the model's embedding latency; features of stored crops are computed once per memory "
            "(like its vectors) and not charged — their total is in results.json.",
        ]
    if cfg.navigate:
        lines.append(
            f"Navigation: {cfg.nav_per_instance} InstanceImageNav-style episodes per goal instance "
            f"(seed {cfg.nav_seed}): a free start 1.5–15 m (geodesic) from the goal region, and a "
            "goal image drawn from the query pool. Retrieve (optionally verify) the goal crop's "
            "instance, plan A* on the free-space grid to the nearest free cell within 1 m of it "
            "that sees it, follow, stop. Success: stop within 1.0 m (horizontal) of the true "
            "object's surface with the object visible; SPL = S·ℓ/max(p, ℓ); SR and SPL pooled "
            "over episodes (docs/navigation.md). SimView rows use the run-0 model."
        )
    return lines


# ---------------------------------------------------------------------------------- homes


@dataclass(frozen=True)
class HomeSource:
    """Where one home's data comes from.

    Attributes:
        name: home name (unique in the run).
        path: the directory given.
        scene_dir: HM3D-layout scene directory, or None when only observations are given.
        obs_dir: an existing observation directory to use as is, or None (explore).
        query_dir: an existing query directory to use as is, or None (render from the scene).
    """

    name: str
    path: Path
    scene_dir: Path | None
    obs_dir: Path | None
    query_dir: Path | None


def _is_scene_dir(p: Path) -> bool:
    return p.is_dir() and any(p.glob("*.semantic.txt"))


def _scene_dir_of(obs_dir: Path) -> Path | None:
    ij = obs_dir / "instances.json"
    if not ij.is_file():
        return None
    try:
        sd = json.loads(ij.read_text()).get("scene_dir")
    except ValueError:
        return None
    return Path(sd) if sd and _is_scene_dir(Path(sd)) else None


def resolve_homes(paths: Sequence[Path]) -> list[HomeSource]:
    """Classify each ``--homes`` directory as a scene directory or a work directory.

    A scene directory holds ``NAME.glb`` + ``NAME.semantic.glb`` + ``NAME.semantic.txt``. A work
    directory (e.g. ``REPORT_DIR/work/<home>`` of an earlier run) holds ``explore/`` (an
    observation directory) and ``queries/`` (a query directory); an observation directory itself
    is accepted when its ``instances.json`` names a scene to render queries from.

    Raises:
        SimViewError: a path that is neither, a home without queries and no scene to make them,
            or the same directory twice.
    """
    if not paths:
        raise SimViewError("no --homes given; pass scene or work directories")
    out: list[HomeSource] = []
    seen_paths: set[Path] = set()
    names: set[str] = set()
    for raw in paths:
        p = Path(raw).expanduser().resolve()
        if p in seen_paths:
            raise SimViewError(f"--homes lists {p} twice")
        seen_paths.add(p)
        if not p.is_dir():
            raise SimViewError(f"home {raw} is not a directory")
        if _is_scene_dir(p):
            src = HomeSource(p.name, p, p, None, None)
        else:
            obs = (
                p / "explore"
                if (p / "explore" / "observations.parquet").is_file()
                else (p if (p / "observations.parquet").is_file() else None)
            )
            if obs is None:
                raise SimViewError(
                    f"home {p} is neither a scene directory (NAME.glb + NAME.semantic.glb + "
                    "NAME.semantic.txt) nor a work directory (explore/ + queries/)"
                )
            q = p / "queries" if (p / "queries" / "queries.parquet").is_file() else None
            scene_dir = _scene_dir_of(obs)
            if q is None and scene_dir is None:
                raise SimViewError(
                    f"home {p} has no queries (no {p / 'queries' / 'queries.parquet'}) and no "
                    "scene to render them from; run `simview queries SCENE_DIR --out "
                    f"{p / 'queries'}` or pass the scene directory"
                )
            name = p.parent.name if obs == p and p.name == "explore" else p.name
            src = HomeSource(name, p, scene_dir, obs, q)
        base, k = src.name, 2
        while src.name in names:
            src = dataclasses.replace(src, name=f"{base}-{k}")
            k += 1
        names.add(src.name)
        out.append(src)
    return out


def check_out_dir(out_dir: Path, overwrite: bool) -> Path:
    """Refuse an existing, non-empty report directory unless ``overwrite``.

    With ``overwrite`` the report files are replaced and the up-to-date stages cached under
    ``out_dir/work`` are reused.
    """
    out = Path(out_dir).expanduser().resolve()
    if out.exists() and not out.is_dir():
        raise SimViewError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise SimViewError(
            f"report directory {out} already exists; pass --overwrite to replace the report "
            "(cached stages under work/ are reused) or choose another --out"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise SimViewError(f"cannot write to report directory {out}: {e.strerror}") from None
    return out


# ---------------------------------------------------------------------------------- methods


@dataclass(frozen=True)
class MethodPlan:
    """One row of the methods table.

    Attributes:
        key: unique id (used in directory names).
        label: the row's method name.
        arch: architecture name.
        spec: encoder spec (pretrained / checkpoint) or backbone spec (simview).
        kind: ``"pretrained"``, ``"checkpoint"`` (a given ``simview:PATH``) or ``"simview"``.
        status: ``"ok"`` (run), ``"missing"`` (weights missing) or ``"skipped"`` (not run).
        note: why a row is not run (names the missing file).
    """

    key: str
    label: str
    arch: str
    spec: str
    kind: str
    status: str
    note: str = ""


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


#: Architectures of the registered encoders, so that a row whose weights are missing can name
#: its architecture without building the network (building the large ones takes seconds).
_KNOWN_ARCH = {
    "effnet-lite0": "EfficientNet-Lite0",
    "simsiam-rn50": "ResNet50",
    "simclr-rn50": "ResNet50",
    "dinov2-vitb14": "ViT-B/14",
    "clip-rn50": "CLIP-ModifiedResNet50",
    "clip-vitb16": "CLIP-ViT-B/16",
}


def _arch_of(name: str) -> str:
    if name in _KNOWN_ARCH:
        return _KNOWN_ARCH[name]
    try:
        from simview.models import build_encoder

        return str(build_encoder(name, load=False).arch)
    except Exception as e:  # architecture lookup is cosmetic; never fail the run on it
        log.debug("arch of %s unknown: %s", name, e)
        return ""


def plan_methods(cfg: EvalConfig) -> list[MethodPlan]:
    """The rows of the methods table: pretrained encoders, then SimView per backbone.

    Every listed encoder gets a row; one whose weights file is missing says which file.

    Raises:
        SimViewError: an unknown encoder name, or a backbone that is not a registry key.
    """
    from simview.models.registry import ENCODERS, SIMVIEW_PREFIX, encoder_names
    from simview.models.weights import find_weights

    known = encoder_names()
    names = list(cfg.encoders) if cfg.encoders is not None else known
    plans: list[MethodPlan] = []
    present: list[str] = []
    for name in names:
        if name.startswith(SIMVIEW_PREFIX):
            path = Path(name[len(SIMVIEW_PREFIX) :]).expanduser()
            ok = path.is_file()
            plans.append(
                MethodPlan(
                    key=f"ckpt-{_safe(path.stem)}",
                    label=f"fine-tuned checkpoint {path.name}",
                    arch="",
                    spec=f"{SIMVIEW_PREFIX}{path.resolve()}",
                    kind="checkpoint",
                    status="ok" if ok else "missing",
                    note="" if ok else f"checkpoint missing: {path}",
                )
            )
            continue
        if name not in known:
            raise SimViewError(
                f"unknown encoder {name!r} in --encoders; choose from "
                f"{', '.join(known)} or simview:PATH"
            )
        entry = ENCODERS.get(name)
        w = find_weights(entry.weights)
        arch = _arch_of(name)
        if w is None:
            status, note = "missing", f"weights missing: {entry.weights.filename}"
        elif cfg.run_encoders is not None and name not in cfg.run_encoders:
            status, note = "skipped", f"not run here; `simview evaluate --encoders {name}`"
        else:
            status, note = "ok", ""
            present.append(name)
        plans.append(
            MethodPlan(_safe(name), f"{name} (pretrained)", arch, name, "pretrained", status, note)
        )
    if cfg.finetune_preset:
        backbones = list(cfg.finetune_backbones) if cfg.finetune_backbones is not None else present
        for b in backbones:
            if b not in known:
                raise SimViewError(f"unknown backbone {b!r}; choose from {', '.join(known)}")
            w = find_weights(ENCODERS.get(b).weights)
            status = "ok" if w is not None else "missing"
            note = "" if w is not None else f"weights missing: {ENCODERS.get(b).weights.filename}"
            p = cfg.finetune_preset
            plans.append(
                MethodPlan(
                    key=f"simview-{_safe(b)}-{p}",
                    label=f"SimView ({b}, preset {p})",
                    arch=_arch_of(b),
                    spec=b,
                    kind="simview",
                    status=status,
                    note=note,
                )
            )
    return plans


# ---------------------------------------------------------------------------------- timing


@dataclass
class Timings:
    """Stage timings of a run (written to ``timings.json``)."""

    rows: list[dict[str, Any]] = field(default_factory=list)
    t0: float = field(default_factory=time.perf_counter)

    def add(self, home: str, stage: str, seconds: float, cached: bool) -> None:
        """Record one stage."""
        self.rows.append(
            {"home": home, "stage": stage, "seconds": round(seconds, 3), "cached": cached}
        )

    def per_stage(self) -> dict[str, float]:
        """Seconds per stage name, summed over homes."""
        out: dict[str, float] = {}
        for r in self.rows:
            out[r["stage"]] = round(out.get(r["stage"], 0.0) + r["seconds"], 3)
        return out

    def to_json(self, budgets: Sequence[tuple[str, float]]) -> dict[str, Any]:
        """The ``timings.json`` document."""
        per = self.per_stage()
        bud = dict(budgets)
        return {
            "total_s": round(time.perf_counter() - self.t0, 3),
            "per_stage_s": per,
            "budget_s": bud,
            "over_budget": [k for k, v in per.items() if k in bud and v > bud[k]],
            "stages": self.rows,
        }


# ---------------------------------------------------------------------------------- data


@dataclass(frozen=True)
class QueryPool:
    """A home's query pool, rows in table order.

    Attributes:
        query_dir: the query directory.
        query_id: (P,) int64.
        instance_id: (P,) int64 goal instance of each query.
        category: (P,) object str.
        crop: (P,) object str absolute crop paths (what is embedded).
        cam_xz: (P, 2) float64 query camera (x, z) in metres.
    """

    query_dir: Path
    query_id: np.ndarray
    instance_id: np.ndarray
    category: np.ndarray
    crop: np.ndarray
    cam_xz: np.ndarray


def read_pool(query_dir: Path) -> QueryPool:
    """Read a query directory's ``queries.parquet``.

    Raises:
        SimViewError: when the table is missing or has no rows.
    """
    import pyarrow.parquet as pq

    t = query_dir / "queries.parquet"
    if not t.is_file():
        raise SimViewError(f"{query_dir}: no queries.parquet; run `simview queries` for this home")
    tab = pq.read_table(t).to_pydict()
    if not tab.get("instance_id"):
        raise SimViewError(f"{t}: the query table is empty; this home has no queries to evaluate")
    crop = np.asarray([str((query_dir / c).resolve()) for c in tab["crop"]], object)
    n = len(crop)
    qid = np.asarray(tab.get("query_id", list(range(n))), np.int64)
    return QueryPool(
        query_dir=query_dir,
        query_id=qid,
        instance_id=np.asarray(tab["instance_id"], np.int64),
        category=np.asarray(tab.get("category", ["unknown"] * n), object),
        crop=crop,
        cam_xz=np.stack(
            [
                np.asarray(tab.get("pos_x", [np.nan] * n), float),
                np.asarray(tab.get("pos_z", [np.nan] * n), float),
            ],
            axis=1,
        ),
    )


@dataclass(frozen=True)
class PoolRanking:
    """Rankings of every pool query by one model.

    Attributes:
        ids: (P, R) int64 ranked instance ids (-1 pads).
        crops: (P, R) object str best-matching stored crop of each ranked instance.
    """

    ids: np.ndarray
    crops: np.ndarray


def rank_pool(memory: Any, qfeat: np.ndarray, ranked: int) -> PoolRanking:
    """Retrieve (SimView eqs. 2–3) for every pool query; keep the first ``ranked`` instances."""
    from simview.memory.retrieve import retrieve

    res = retrieve(memory, qfeat, top_k=1, n_instances=ranked)
    ids = np.full((len(res), ranked), -1, np.int64)
    crops = np.full((len(res), ranked), "", object)
    for q, r in enumerate(res):
        for j, ri in enumerate(r.instances[:ranked]):
            ids[q, j] = ri.instance_id
            crops[q, j] = ri.crop
    return PoolRanking(ids, crops)


def _dir_fp(d: Path, names: Sequence[str]) -> list[list[Any]]:
    return file_fingerprint([d / n for n in names])


# ---------------------------------------------------------------------------------- runner


@dataclass(frozen=True)
class EvalOutcome:
    """What :func:`evaluate` produced.

    Attributes:
        results: the ``results.json`` document.
        paths: name → written file (results, tables, report, timings).
    """

    results: dict[str, Any]
    paths: dict[str, Path]


class _Runner:
    """One evaluation run (state shared by the stages)."""

    def __init__(self, out: Path, cfg: EvalConfig, progress: Progress | None) -> None:
        self.out = out
        self.cfg = cfg
        self.work = out / "work"
        self.timings = Timings()
        self._say = progress or (lambda s: None)
        self.notes: list[str] = []

    def say(self, msg: str) -> None:
        log.info(msg)
        self._say(msg)

    def stage(
        self,
        home: str,
        stage: str,
        key_obj: Any,
        stamp: Path,
        outputs: Sequence[Path],
        fn: Callable[[], None],
    ) -> bool:
        """Run ``fn`` unless its outputs are fresh; returns True when reused."""
        key = stage_key(key_obj)
        t0 = time.perf_counter()
        if is_fresh(stamp, key, outputs):
            self.timings.add(home, stage, time.perf_counter() - t0, True)
            self.say(f"[{home}] {stage}: reusing {stamp.parent}")
            return True
        self.say(f"[{home}] {stage} ...")
        fn()
        dt = time.perf_counter() - t0
        write_stamp(stamp, key, key_obj, dt)
        self.timings.add(home, stage, dt, False)
        self.say(f"[{home}] {stage}: {dt:.1f} s")
        return False

    # -- stages -------------------------------------------------------------------------------
    def explore(self, h: HomeSource, w: Path) -> Path:
        if h.obs_dir is not None:
            return h.obs_dir
        from simview.observe.explore import ExploreConfig, explore
        from simview.scene.hm3d_io import load_scene

        assert h.scene_dir is not None
        cfg = self.cfg
        ecfg = ExploreConfig(
            spacing=cfg.explore_spacing,
            headings=cfg.explore_headings,
            width=cfg.explore_size[0],
            height=cfg.explore_size[1],
        )
        out = w / "explore"

        def run() -> None:
            scene = load_scene(h.scene_dir)  # type: ignore[arg-type]
            res = explore(scene, out, ecfg, scene_dir=h.scene_dir, overwrite=True)
            self.say(f"[{h.name}] {res.line()}")

        key = {
            "scene": file_fingerprint(sorted(h.scene_dir.iterdir())),
            "explore": dataclasses.asdict(ecfg),
        }
        self.stage(
            h.name, "explore", key, w / "explore.stamp.json", [out / "observations.parquet"], run
        )
        return out

    def queries(self, h: HomeSource, w: Path, obs_dir: Path) -> Path:
        if h.query_dir is not None:
            return h.query_dir
        from simview.observe.queries import QueryConfig, make_queries
        from simview.scene.hm3d_io import load_scene

        if h.scene_dir is None:
            raise SimViewError(f"home {h.name} has no queries and no scene to render them from")
        qcfg = QueryConfig(per_instance=self.cfg.query_pool, seed=self.cfg.query_seed)
        out = w / "queries"
        scene_dir = h.scene_dir

        def run() -> None:
            scene = load_scene(scene_dir)
            summary = make_queries(
                scene, out, qcfg, scene_dir=scene_dir, obs_dir=obs_dir, overwrite=True
            )
            short = summary.get("shortfall") or []
            if short:
                self.say(f"[{h.name}] queries: instances short of {qcfg.per_instance}: {short}")

        key = {
            "scene": file_fingerprint(sorted(scene_dir.iterdir())),
            "obs": _dir_fp(obs_dir, ["observations.parquet", "free_space.npy"]),
            "queries": dataclasses.asdict(qcfg),
        }
        self.stage(h.name, "queries", key, w / "queries.stamp.json", [out / "queries.parquet"], run)
        return out

    def split(self, h: HomeSource, w: Path, obs_dir: Path) -> tuple[Path, dict[str, np.ndarray]]:
        """Write the train-half observation directory; return it and the obs_id halves."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        seed = self.cfg.ari_split_seed
        out = w / f"split-{seed}"
        tab = pq.read_table(obs_dir / "observations.parquet")
        s = split_views(np.asarray(tab.column("instance_id").to_numpy()), seed)
        obs_ids = np.asarray(tab.column("obs_id").to_numpy(), np.int64)
        halves = {"train": obs_ids[s.train], "test": obs_ids[s.test]}

        def run() -> None:
            from simview.observe.table import write_table

            out.mkdir(parents=True, exist_ok=True)
            sub = tab.take(pa.array(s.train))
            crops = [str((obs_dir / c).resolve()) for c in sub.column("crop").to_pylist()]
            i = sub.column_names.index("crop")
            sub = sub.set_column(i, "crop", pa.array(crops, pa.string()))
            write_table(sub, out / "observations.parquet")
            for name in ("instances.json", "free_space.npy", "free_space.json"):
                if (obs_dir / name).is_file():
                    shutil.copyfile(obs_dir / name, out / name)
            doc = {"split_of": str(obs_dir), "seed": seed, "half": "train", "crops": sub.num_rows}
            write_atomic(out / "summary.json", json.dumps(doc, indent=1) + "\n")

        key = {"obs": _dir_fp(obs_dir, ["observations.parquet"]), "seed": seed}
        self.stage(
            h.name,
            "split",
            key,
            w / f"split-{seed}.stamp.json",
            [out / "observations.parquet"],
            run,
        )
        return out, halves

    def register(
        self,
        h: HomeSource,
        w: Path,
        key_name: str,
        spec: str,
        obs_dir: Path,
        pool: QueryPool | None,
        stage: str,
    ) -> tuple[Any, np.ndarray | None]:
        """Memory of the observations (+ features of the query pool) for one encoder."""
        from simview.memory import encoding
        from simview.memory.store import Memory

        mem_dir = w / "memory" / key_name
        qf_path = w / "qfeat" / f"{key_name}.npy"

        def run() -> None:
            enc = encoding.build_encoder(spec)
            mem = Memory.build(obs_dir, enc, encoder_spec=spec)
            mem.save(mem_dir)
            if pool is None:
                return
            t0 = time.perf_counter()
            q = encoding.embed(enc, list(pool.crop))
            _write_latency(qf_path, time.perf_counter() - t0, len(q), sample=False)
            qf_path.parent.mkdir(parents=True, exist_ok=True)
            tmp = qf_path.with_name(f".{qf_path.name}.tmp.npy")
            np.save(tmp, q.astype(np.float32))
            os.replace(tmp, qf_path)

        key = {
            "spec": spec,
            "weights": self._weights_fp(spec),
            "obs": _dir_fp(obs_dir, ["observations.parquet"]),
            "queries": None if pool is None else _dir_fp(pool.query_dir, ["queries.parquet"]),
        }
        outputs = [mem_dir / "header.json"] + ([qf_path] if pool is not None else [])
        self.stage(h.name, stage, key, w / "memory" / f"{key_name}.stamp.json", outputs, run)
        mem = Memory.load(mem_dir)
        if pool is None:
            return mem, None
        q = np.load(qf_path)
        if len(q) != len(pool.crop):
            raise SimViewError(
                f"{qf_path}: {len(q)} query features for {len(pool.crop)} queries; remove it"
            )
        return mem, q

    def embed_seconds(self, w: Path, key_name: str, spec: str, pool: QueryPool) -> float:
        """Seconds per query of embedding the pool with ``spec`` (recorded by :meth:`register`).

        A memory registered before latency was recorded gets it measured now on the first
        ``LATENCY_SAMPLE`` pool crops (one batch).
        """
        qf_path = w / "qfeat" / f"{key_name}.npy"
        lat = _read_latency(qf_path)
        if lat is None:
            from simview.memory import encoding

            enc = encoding.build_encoder(spec)
            crops = list(pool.crop[:LATENCY_SAMPLE])
            encoding.embed(enc, crops[:2])  # warm-up, as the main run is warm after its memory
            t0 = time.perf_counter()
            encoding.embed(enc, crops)
            _write_latency(qf_path, time.perf_counter() - t0, len(crops), sample=True)
            lat = _read_latency(qf_path)
            assert lat is not None
        return lat

    def _weights_fp(self, spec: str) -> Any:
        from simview.models.registry import ENCODERS, SIMVIEW_PREFIX
        from simview.models.weights import find_weights

        if spec.startswith(SIMVIEW_PREFIX):
            return file_fingerprint([Path(spec[len(SIMVIEW_PREFIX) :])])
        w = find_weights(ENCODERS.get(spec).weights)
        return file_fingerprint([w]) if w is not None else None

    def finetune(
        self,
        h: HomeSource,
        w: Path,
        backbone: str,
        preset: str,
        seed: int,
        train_dir: Path,
        tag: str = "",
    ) -> Path:
        from simview.train.config import FinetuneConfig
        from simview.train.fit import finetune

        cfg = self.cfg
        fcfg = FinetuneConfig(
            encoder=backbone,
            preset=preset,
            epochs=cfg.epochs,
            batch_size=cfg.batch_size,
            cached=cfg.cached if (cfg.cached is None or _partial(preset)) else False,
            bank_size=cfg.bank_size,
            max_per_instance=cfg.max_per_instance,
            seed=seed,
        )
        run_dir = w / "finetune" / f"{tag}{_safe(backbone)}-{preset}-s{seed}"
        ckpt = run_dir / "simview.pt"

        def run() -> None:
            if run_dir.exists():
                shutil.rmtree(run_dir)
            finetune(train_dir, fcfg, run_dir)

        key = {
            "train": _dir_fp(train_dir, ["observations.parquet"]),
            "weights": self._weights_fp(backbone),
            "config": fcfg.to_dict(),
        }
        self.stage(
            h.name, "finetune", key, run_dir.with_name(run_dir.name + ".stamp.json"), [ckpt], run
        )
        return ckpt

    # -- verification and navigation (issue 8) ------------------------------------------------
    def keypoint_config(self) -> Any:
        from simview.verify.keypoints import KeypointConfig

        return KeypointConfig(features=self.cfg.verify_features)

    def verify_config(self) -> Any:
        from simview.verify.rerank import VerifyConfig

        return VerifyConfig(top_n=self.cfg.verify_top, per_instance=self.cfg.verify_views)

    def new_matcher(self) -> Any:
        """A :class:`~simview.eval.verification.ChargedMatcher` for one home."""
        from simview.eval.verification import ChargedMatcher
        from simview.verify.keypoints import KeypointMatcher

        return ChargedMatcher(KeypointMatcher(self.keypoint_config(), self.work / FEATURE_CACHE))

    def verify_rows(
        self,
        h: HomeSource,
        w: Path,
        row_key: str,
        stage: str,
        key_obj: dict[str, Any],
        compute: Callable[[], Any],
    ) -> Any:
        """Run (or reuse) one verification row's rankings of the subset; returns them."""
        from simview.eval.verification import SubsetRanking

        out = w / "verify" / f"{_safe(row_key)}.json"

        def run() -> None:
            compute().save(out)

        key = {**key_obj, "keypoints": dataclasses.asdict(self.keypoint_config())}
        self.stage(h.name, stage, key, out.with_name(out.stem + ".stamp.json"), [out], run)
        return SubsetRanking.load(out)

    def episodes(self, h: HomeSource, w: Path, obs_dir: Path, query_dir: Path) -> Path:
        """InstanceImageNav episodes of a home, goal images from its query pool."""
        from simview.nav.episodes import EpisodeConfig, make_episodes

        ecfg = EpisodeConfig(per_instance=self.cfg.nav_per_instance, seed=self.cfg.nav_seed)
        out = w / "episodes"

        def run() -> None:
            if out.exists():  # ours: an earlier (maybe interrupted) run of this stage
                shutil.rmtree(out)
            doc = make_episodes(obs_dir, out, ecfg, queries_dir=query_dir)
            self.say(
                f"[{h.name}] episodes: {doc['episodes_total']} for "
                f"{doc['goal_instances'] - len(doc['skipped'])} of {doc['goal_instances']} "
                "goal instances"
            )

        key = {
            "obs": _dir_fp(obs_dir, ["observations.parquet", "free_space.npy", "free_space.json"]),
            "queries": _dir_fp(query_dir, ["queries.parquet"]),
            "scene": None
            if h.scene_dir is None
            else file_fingerprint(sorted(h.scene_dir.iterdir())),
            "episodes": dataclasses.asdict(ecfg),
        }
        self.stage(h.name, "episodes", key, w / "episodes.stamp.json", [out / "episodes.json"], run)
        return out

    def navigate(
        self, h: HomeSource, w: Path, key_name: str, mem_dir: Path, ep_dir: Path, verify: bool
    ) -> Path:
        """One ``simview navigate`` run of a home with one memory (optionally verified)."""
        from simview.nav.navigate import NavConfig, run_navigation

        cfg = self.cfg
        ncfg = NavConfig(
            verify=verify,
            verify_top=cfg.verify_top,
            verify_views=cfg.verify_views,
            features=cfg.verify_features,
            feature_cache=str(self.work / FEATURE_CACHE) if verify else None,
        )
        out = w / "nav" / _safe(key_name)

        def run() -> None:
            run_navigation([mem_dir], [ep_dir], out, ncfg, overwrite=True, progress=self.say)

        key = {
            "memory": _dir_fp(mem_dir, ["header.json", "vectors.npy", "observations.parquet"]),
            "episodes": _dir_fp(ep_dir, ["episodes.json", "regions.npz"]),
            "nav": dataclasses.asdict(ncfg),
        }
        self.stage(
            h.name,
            "navigate-verify" if verify else "navigate",
            key,
            out.with_name(out.name + ".stamp.json"),
            [out / "results.json", out / "episodes.jsonl"],
            run,
        )
        return out


#: Directory (under ``REPORT_DIR/work``) caching keypoint features of stored crops.
FEATURE_CACHE = "keypoint-features"
#: Pool crops embedded to measure the latency of a memory cached without it.
LATENCY_SAMPLE = 64


def _latency_path(qf_path: Path) -> Path:
    return qf_path.with_name(qf_path.stem + ".latency.json")


def _write_latency(qf_path: Path, seconds: float, n: int, *, sample: bool) -> None:
    doc = {
        "embed_s": round(seconds, 6),
        "queries": n,
        "per_query_s": seconds / max(n, 1),
        "measured_on": "a sample of the pool" if sample else "the whole pool, as registered",
    }
    write_atomic(_latency_path(qf_path), json.dumps(doc) + "\n")


def _read_latency(qf_path: Path) -> float | None:
    p = _latency_path(qf_path)
    try:
        return float(json.loads(p.read_text())["per_query_s"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _partial(preset: str) -> bool:
    from simview.train.presets import get_preset

    return get_preset(preset).partial


def _categories(memory: Any, pool: QueryPool) -> dict[int, str]:
    cats = {int(i): str(r.category) for i, r in memory.instances.items()}
    for i, c in zip(pool.instance_id.tolist(), pool.category.tolist(), strict=True):
        cats.setdefault(int(i), str(c))
    return cats


def _vectors_by_obs(memory: Any, obs_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Memory rows of the given obs_ids (source 0): (features (n, d), instance ids (n,))."""
    src_ids = np.asarray(memory.source_obs_id, np.int64)
    pos = {int(o): k for k, o in enumerate(src_ids.tolist())}
    rows = np.asarray([pos[int(o)] for o in obs_ids if int(o) in pos], np.int64)
    return np.asarray(memory.vectors[rows], np.float32), np.asarray(memory.instance_id[rows])


# ------------------------------------------------------------------ verification, navigation


@dataclass(frozen=True)
class VerifyRowPlan:
    """A verification row of the methods table.

    Attributes:
        key: unique id (``<model key>+verify`` or ``keypoints``).
        label: the row's method name.
        arch: architecture name.
        spec: encoder spec of the verified model ("" for the keypoint baseline).
        kind: ``"verify"`` or ``"keypoints"``.
        base_key: the model whose embedding-only numbers on the same subset go beside it (and,
            for ``"verify"``, whose ranking is re-ranked).
    """

    key: str
    label: str
    arch: str
    spec: str
    kind: str
    base_key: str


def plan_verify_rows(cfg: EvalConfig, run_plans: Sequence[MethodPlan]) -> list[VerifyRowPlan]:
    """Rows added by ``--verify``: pretrained / SimView models + verification, keypoints only."""
    if not cfg.verify:
        return []
    sim = [p for p in run_plans if p.kind == "simview"]
    pre = [p for p in run_plans if p.kind != "simview"]
    rows = []
    feats = f"{cfg.verify_features.upper()} + LightGlue"
    for kind, group in (("pretrained", pre), ("simview", sim)):
        if kind in cfg.verify_rows:
            rows += [
                VerifyRowPlan(
                    f"{p.key}+verify",
                    f"{p.label} + verification",
                    f"{p.arch} + {feats}",
                    p.spec,
                    "verify",
                    p.key,
                )  # fmt: skip
                for p in group
            ]
    if "keypoints" in cfg.verify_rows and (sim or pre):
        rows.append(VerifyRowPlan("keypoints", KEYPOINT_LABEL, feats, "", "keypoints",
                                  (sim or pre)[0].key))  # fmt: skip
    return rows


@dataclass(frozen=True)
class NavMethodPlan:
    """A method of the navigation table.

    Attributes:
        key: run directory name under ``work/<home>/nav/``.
        label: the row's method name (as in the methods table).
        plan_key: the model whose memory is navigated with.
        verify: re-rank by keypoint verification.
    """

    key: str
    label: str
    plan_key: str
    verify: bool


def plan_nav_methods(cfg: EvalConfig, run_plans: Sequence[MethodPlan]) -> list[NavMethodPlan]:
    """Navigation methods: every pretrained and SimView model; SimView + verification too."""
    if not cfg.navigate:
        return []
    out = [NavMethodPlan(p.key, p.label, p.key, False) for p in run_plans if p.kind != "simview"]
    sim = [p for p in run_plans if p.kind == "simview"]
    out += [NavMethodPlan(p.key, p.label, p.key, False) for p in sim]
    if cfg.verify:
        out += [
            NavMethodPlan(f"{p.key}+verify", f"{p.label} + verification", p.key, True) for p in sim
        ]
    return out


@dataclass
class _Extra:
    """What the issue-8 stages collect across homes."""

    latency: dict[str, dict[str, float]] = field(default_factory=dict)
    v_scores: dict[str, dict[str, RetrievalScores]] = field(default_factory=dict)
    v_base: dict[str, dict[str, RetrievalScores]] = field(default_factory=dict)
    v_latency: dict[str, dict[str, float]] = field(default_factory=dict)
    v_info: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    v_homes: dict[str, dict[str, Any]] = field(default_factory=dict)
    episodes: dict[str, Path] = field(default_factory=dict)
    nav_runs: dict[str, dict[str, Path]] = field(default_factory=dict)


def verification_subset(pool: QueryPool, cfg: EvalConfig) -> np.ndarray:
    """(S,) pool rows of the verification subset: K_v queries per instance, seed query_seed."""
    return sample_queries(pool.instance_id, cfg.verify_queries_per_instance, cfg.query_seed)


def _verify_home(
    r: _Runner,
    h: HomeSource,
    w: Path,
    obs_dir: Path,
    pool: QueryPool,
    v_plans: list[VerifyRowPlan],
    mems: dict[str, list[tuple[Any, PoolRanking]]],
    qfs: dict[str, np.ndarray],
    mem_keys: dict[str, str],
    cats: dict[int, str],
    extra: _Extra,
) -> None:
    """Verified / keypoint rankings of the home's verification subset, scored."""
    from simview.eval.verification import keypoint_subset, verify_subset

    cfg = r.cfg
    sub = verification_subset(pool, cfg)
    true = pool.instance_id[sub]
    vcfg = r.verify_config()
    matcher: list[Any] = []

    def get_matcher() -> Any:
        if not matcher:
            matcher.append(r.new_matcher())
        return matcher[0]

    def say_every(label: str) -> Callable[[int, int], None]:
        t0 = time.perf_counter()

        def f(done: int, total: int) -> None:
            if done % 10 == 0 or done == total:
                el = time.perf_counter() - t0
                r.say(
                    f"[{h.name}] {label}: {done}/{total} queries, {el:.0f} s "
                    f"(~{el / done * (total - done):.0f} s left)"
                )

        return f

    common = {
        "rows": sub.tolist(),
        "queries": _dir_fp(pool.query_dir, ["queries.parquet"]),
        "width": cfg.ranked,
    }
    for vp in v_plans:
        base_mem, base_rk = mems[vp.base_key][0]
        if vp.kind == "verify":
            q = qfs[vp.base_key]
            mem_dir = w / "memory" / mem_keys[vp.base_key]
            key = {
                **common,
                "memory": _dir_fp(mem_dir, ["header.json", "vectors.npy", "observations.parquet"]),
                "qfeat": file_fingerprint([w / "qfeat" / f"{mem_keys[vp.base_key]}.npy"]),
                "verify": dataclasses.asdict(vcfg),
            }

            def compute(m: Any = base_mem, q: np.ndarray = q, label: str = vp.label) -> Any:
                r.say(f"[{h.name}] verify {label}: {len(sub)} queries ...")
                return verify_subset(
                    m, list(pool.crop), q, sub, vcfg, get_matcher(), cfg.ranked,
                    progress=say_every(f"verify {label}"),
                )  # fmt: skip

            res = r.verify_rows(h, w, vp.key, "verify", key, compute)
            lat = extra.latency[vp.base_key][h.name] + float(np.mean(res.latency_s))
        else:
            key = {
                **common,
                "obs": _dir_fp(obs_dir, ["observations.parquet"]),
                "views": cfg.verify_views,
            }

            def compute_kp(m: Any = base_mem) -> Any:
                r.say(f"[{h.name}] {KEYPOINT_LABEL}: {len(sub)} queries ...")
                return keypoint_subset(
                    m, list(pool.crop), sub, cfg.verify_views, get_matcher(), cfg.ranked,
                    progress=say_every("keypoints"),
                )  # fmt: skip

            res = r.verify_rows(h, w, vp.key, "keypoints", key, compute_kp)
            lat = float(np.mean(res.latency_s))
        if not np.array_equal(res.rows, sub):
            raise SimViewError(f"{w / 'verify'}: cached rankings of other queries; remove it")
        extra.v_scores.setdefault(vp.key, {})[h.name] = score_rankings(true, res.ids, cats)
        extra.v_base.setdefault(vp.key, {})[h.name] = score_rankings(true, base_rk.ids[sub], cats)
        extra.v_latency.setdefault(vp.key, {})[h.name] = lat
        extra.v_info.setdefault(vp.key, {})[h.name] = {
            "queries": len(sub),
            "pairs_per_query": float(np.mean(res.pairs)),
            "wall_ms_per_query": float(np.mean(res.wall_s) * 1000.0),
            "charged_ms_per_query": float(np.mean(res.latency_s) * 1000.0),
            "top1_inliers_median": float(np.median(res.top1_inliers)),
        }
    if matcher:
        st = matcher[0].m.stats
        extra.v_homes[h.name] = {
            "stored_crops_described": len(matcher[0].stored),
            "features_extracted": int(st.extracted),
            "feature_seconds": round(float(st.extract_s), 3),
            "pairs_matched": int(st.pairs),
            "match_seconds": round(float(st.match_s), 3),
            "ransac_seconds": round(float(st.ransac_s), 3),
        }


def _nav_figures(
    r: _Runner, h: HomeSource, fig_dir: Path, n_plans: list[NavMethodPlan], extra: _Extra
) -> dict[str, dict[str, str]]:
    """Top-down maps of a sample of each method's successes and failures on one home."""
    from simview.nav.figures import navigation_section

    out: dict[str, dict[str, str]] = {}
    if r.cfg.nav_figures <= 0:
        return out
    for nm in n_plans:
        sec = navigation_section(
            [extra.nav_runs[nm.key][h.name]],
            fig_dir / "nav" / _safe(h.name) / _safe(nm.key),
            n_success=r.cfg.nav_figures,
            n_failure=r.cfg.nav_figures,
            seed=r.cfg.nav_seed,
        )
        for path, cap in sec.figures:
            tail = cap.split(", ", 1)[1] if ", " in cap else cap
            out[f"nav-{h.name}-{nm.key}-{path.stem}"] = {
                "path": str(path.relative_to(r.out)),
                "caption": f"{nm.label}, {tail}. Top-down map: free space (light), true goal "
                "region (green cells), true instance (green box), retrieved instance (red box "
                "when wrong), start (triangle), path (orange), stop (star).",
            }
    return out


def _add_issue8(
    results: dict[str, Any],
    cfg: EvalConfig,
    homes: list[str],
    plans: list[MethodPlan],
    v_plans: list[VerifyRowPlan],
    n_plans: list[NavMethodPlan],
    extra: _Extra,
) -> None:
    """Latency of every row, the verification rows and the navigation table, in place."""
    from simview.nav.navigate import read_run
    from simview.nav.navigate import summary as nav_summary

    def lat_record(per: dict[str, float]) -> dict[str, Any] | None:
        if not all(hn in per for hn in homes):
            return None
        ms = {hn: per[hn] * 1000.0 for hn in homes}
        return {"per_home": ms, "mean": float(np.mean(list(ms.values())))}

    for p, row in zip(plans, results["methods"], strict=True):
        if p.key in extra.latency:
            row["latency_ms"] = lat_record(extra.latency[p.key])
    labels = {p.key: p.label for p in plans}
    for vp in v_plans:
        sc, base = extra.v_scores[vp.key], extra.v_base[vp.key]
        results["methods"].append(
            {
                "method": vp.label,
                "arch": vp.arch,
                "encoder": vp.spec,
                "kind": vp.kind,
                "status": "ok",
                "note": "",
                "per_home": {hn: trial_stat([sc[hn]]) for hn in homes},
                "average": average_stat({hn: [sc[hn]] for hn in homes}),
                "ap_trial0": {hn: {str(k): v for k, v in sc[hn].ap.items()} for hn in homes},
                "subset": {
                    "queries_per_instance": cfg.verify_queries_per_instance,
                    "seed": cfg.query_seed,
                    "n_queries": {hn: sc[hn].n_queries for hn in homes},
                },
                "baseline": {
                    "method": labels[vp.base_key],
                    "per_home": {hn: trial_stat([base[hn]]) for hn in homes},
                    "average": average_stat({hn: [base[hn]] for hn in homes}),
                },
                "latency_ms": lat_record(extra.v_latency[vp.key]),
                "details": extra.v_info[vp.key],
            }
        )
    if v_plans:
        results["verification"] = {
            "top_n": cfg.verify_top,
            "per_instance": cfg.verify_views,
            "lambda": 1.0,
            "cap": 50,
            "features": cfg.verify_features,
            "queries_per_instance": cfg.verify_queries_per_instance,
            "seed": cfg.query_seed,
            "keypoint_work": extra.v_homes,
        }
    if not n_plans:
        return
    methods = []
    definitions: dict[str, Any] = {}
    for nm in n_plans:
        per_home: dict[str, Any] = {}
        recs_all: list[dict[str, Any]] = []
        for hn in homes:
            res, recs = read_run(extra.nav_runs[nm.key][hn])
            definitions = res.get("definitions", definitions)
            per_home[hn] = nav_summary(recs)
            recs_all += recs
        methods.append(
            {
                "method": nm.label,
                "navigation": "embedding+verify" if nm.verify else "embedding",
                "model": labels[nm.plan_key],
                "per_home": per_home,
                "overall": nav_summary(recs_all),
                "runs": {hn: str(extra.nav_runs[nm.key][hn]) for hn in homes},
            }
        )
    eps = {}
    for hn in homes:
        doc = json.loads((extra.episodes[hn] / "episodes.json").read_text())
        eps[hn] = {
            "episodes": doc["episodes_total"],
            "goal_instances": doc["goal_instances"],
            "skipped": len(doc["skipped"]),
            "dir": str(extra.episodes[hn]),
        }
    results["navigation"] = {
        "per_instance": cfg.nav_per_instance,
        "seed": cfg.nav_seed,
        "episodes": eps,
        "methods": methods,
        "definitions": {
            **definitions,
            "latency_ms": "per query, as `simview navigate` measures it: the batch's embedding + "
            "retrieval time per goal image, plus its verification wall-clock (stored-crop "
            "keypoint features read from work/keypoint-features when the evaluation cached "
            "them)",
        },
    }


def evaluate(
    homes: Sequence[Path],
    out_dir: Path,
    cfg: EvalConfig | None = None,
    *,
    overwrite: bool = False,
    progress: Progress | None = None,
    timings: Timings | None = None,
    extra_settings: dict[str, Any] | None = None,
) -> EvalOutcome:
    """Run the paper's evaluation on ``homes`` and write the report into ``out_dir``.

    Args:
        homes: scene directories (HM3D layout) or work directories (``explore/`` + ``queries/``).
        out_dir: report directory: ``report.html``, ``results.json``, ``tables.md``,
            ``timings.json``, ``figures/``, and the cached stages under ``work/``.
        cfg: settings (default :class:`EvalConfig`, the demo's).
        overwrite: allow an existing report directory (its up-to-date stages are reused).
        progress: called with one line per stage (the CLI prints them).
        timings: an existing timer to add to (the demo's, which also timed generation).
        extra_settings: more settings to record in ``results.json`` (the demo's seeds).

    Returns:
        :class:`EvalOutcome`.

    Raises:
        SimViewError: bad homes, encoders listed twice or unknown, an existing report directory
            without ``overwrite``, or a failing stage's own error.
    """
    cfg = cfg or EvalConfig()
    sources = resolve_homes(homes)
    out = check_out_dir(out_dir, overwrite)
    plans = plan_methods(cfg)
    r = _Runner(out, cfg, progress)
    if timings is not None:
        r.timings = timings
    run_plans = [p for p in plans if p.status == "ok"]
    if cfg.navigate:
        for h in sources:
            if h.scene_dir is None:
                raise SimViewError(
                    f"--navigate needs each home's scene (episodes are scored on it); home "
                    f"{h.name} ({h.path}) records none; pass its scene directory"
                )
    v_plans = plan_verify_rows(cfg, run_plans)
    n_plans = plan_nav_methods(cfg, run_plans)
    extra = _Extra()
    scores: dict[str, dict[str, list[RetrievalScores]]] = {p.key: {} for p in run_plans}
    pre_backbones = {p.spec for p in run_plans if p.kind == "pretrained"}
    ari_rows: dict[str, dict[str, dict[str, float]]] = {}
    figures: dict[str, dict[str, str]] = {}
    n_short: dict[str, dict[int, int]] = {}
    fig_dir = out / "figures"
    try:
        for hi, h in enumerate(sources):
            w = r.work / _safe(h.name)
            w.mkdir(parents=True, exist_ok=True)
            obs_dir = r.explore(h, w)
            query_dir = r.queries(h, w, obs_dir)
            pool = read_pool(query_dir)
            ids, counts = np.unique(pool.instance_id, return_counts=True)
            short = {
                int(i): int(c)
                for i, c in zip(ids, counts, strict=True)
                if c < cfg.queries_per_instance
            }
            if short:
                n_short[h.name] = short
            need_split = bool(cfg.ari_presets or cfg.ari_pretrained)
            split_dir, halves = r.split(h, w, obs_dir) if need_split else (obs_dir, {})
            draws = [
                sample_queries(pool.instance_id, cfg.queries_per_instance, cfg.query_seed + t)
                for t in range(cfg.trials)
            ]
            mems: dict[str, list[tuple[Any, PoolRanking]]] = {}
            qfs: dict[str, np.ndarray] = {}
            mem_keys: dict[str, str] = {}
            cats: dict[int, str] = {}
            t_score = 0.0
            for p in run_plans:
                if p.kind == "simview":
                    continue
                mem, q = r.register(h, w, p.key, p.spec, obs_dir, pool, "register")
                assert q is not None
                t0 = time.perf_counter()
                rk = rank_pool(mem, q, cfg.ranked)
                t_rank = time.perf_counter() - t0
                extra.latency.setdefault(p.key, {})[h.name] = r.embed_seconds(
                    w, p.key, p.spec, pool
                ) + t_rank / len(pool.crop)
                qfs[p.key], mem_keys[p.key] = q, p.key
                cats = cats or _categories(mem, pool)
                scores[p.key][h.name] = [
                    score_rankings(pool.instance_id[d], rk.ids[d], cats) for d in draws
                ]
                t_score += time.perf_counter() - t0
                mems[p.key] = [(mem, rk)]
            for p in run_plans:
                if p.kind != "simview":
                    continue
                assert cfg.finetune_preset is not None
                reuse = cfg.ari_reuse_main and cfg.finetune_preset in cfg.ari_presets and need_split
                train_dir = split_dir if reuse else obs_dir
                runs: list[tuple[Any, PoolRanking]] = []
                for k in range(cfg.n_finetune_runs):
                    seed = cfg.finetune_seed + k
                    ckpt = r.finetune(h, w, p.spec, cfg.finetune_preset, seed, train_dir)
                    spec = f"simview:{ckpt}"
                    mem, q = r.register(
                        h, w, f"{p.key}-s{seed}", spec, obs_dir, pool, "register-simview"
                    )
                    assert q is not None
                    t0 = time.perf_counter()
                    runs.append((mem, rank_pool(mem, q, cfg.ranked)))
                    t_rank = time.perf_counter() - t0
                    if k == 0:
                        extra.latency.setdefault(p.key, {})[h.name] = r.embed_seconds(
                            w, f"{p.key}-s{seed}", spec, pool
                        ) + t_rank / len(pool.crop)
                        qfs[p.key], mem_keys[p.key] = q, f"{p.key}-s{seed}"
                    cats = cats or _categories(mem, pool)
                    t_score += time.perf_counter() - t0
                t0 = time.perf_counter()
                scores[p.key][h.name] = [
                    score_rankings(pool.instance_id[d], runs[t % len(runs)][1].ids[d], cats)
                    for t, d in enumerate(draws)
                ]
                t_score += time.perf_counter() - t0
                mems[p.key] = runs
            r.timings.add(h.name, "score", t_score, False)
            # ---- ARI (appendix Table III)
            if need_split:
                _ari_home(
                    r,
                    h,
                    w,
                    cfg,
                    run_plans,
                    mems,
                    pre_backbones,
                    obs_dir,
                    split_dir,
                    halves,
                    ari_rows,
                )
            # ---- figures
            t0 = time.perf_counter()
            figures.update(
                _home_figures(r, h, hi, fig_dir, obs_dir, pool, draws[0], run_plans, mems)
            )
            r.timings.add(h.name, "figures", time.perf_counter() - t0, False)
            # ---- keypoint verification rows (issue 8)
            if v_plans:
                _verify_home(r, h, w, obs_dir, pool, v_plans, mems, qfs, mem_keys, cats, extra)
            # ---- navigation (issue 8)
            if n_plans:
                assert query_dir is not None
                ep_dir = r.episodes(h, w, obs_dir, query_dir)
                extra.episodes[h.name] = ep_dir
                for nm in n_plans:
                    run_dir = r.navigate(
                        h, w, nm.key, w / "memory" / mem_keys[nm.plan_key], ep_dir, nm.verify
                    )
                    extra.nav_runs.setdefault(nm.key, {})[h.name] = run_dir
                t0 = time.perf_counter()
                figures.update(_nav_figures(r, h, fig_dir, n_plans, extra))
                r.timings.add(h.name, "figures", time.perf_counter() - t0, False)
            del mems, qfs
    finally:
        write_atomic(
            out / "timings.json", json.dumps(r.timings.to_json(cfg.budgets), indent=1) + "\n"
        )
    results = _results(cfg, sources, plans, scores, ari_rows, figures, n_short, r, extra_settings)
    _add_issue8(results, cfg, [h.name for h in sources], plans, v_plans, n_plans, extra)
    paths = write_report(results, out)
    paths["timings"] = out / "timings.json"
    write_atomic(out / "timings.json", json.dumps(r.timings.to_json(cfg.budgets), indent=1) + "\n")
    return EvalOutcome(results, paths)


def _ari_home(
    r: _Runner,
    h: HomeSource,
    w: Path,
    cfg: EvalConfig,
    run_plans: list[MethodPlan],
    mems: dict[str, list[tuple[Any, PoolRanking]]],
    pre_backbones: set[str],
    obs_dir: Path,
    split_dir: Path,
    halves: dict[str, np.ndarray],
    ari_rows: dict[str, dict[str, dict[str, float]]],
) -> None:
    """ARI of k-means on the train / test halves for the pretrained and fine-tuned models."""
    backbones = [p.spec for p in run_plans if p.kind == "simview"] or sorted(pre_backbones)
    t_ari = 0.0

    def measure(label: str, memory: Any) -> None:
        nonlocal t_ari
        t0 = time.perf_counter()
        row: dict[str, float] = {}
        for half in ("train", "test"):
            x, y = _vectors_by_obs(memory, halves[half])
            try:
                row[half] = kmeans_ari(x, y, seed=cfg.ari_split_seed, n_init=cfg.ari_n_init)
            except ValueError as e:
                log.warning("ARI %s %s on %s: %s", label, half, h.name, e)
                row[half] = float("nan")
        ari_rows.setdefault(label, {})[h.name] = row
        t_ari += time.perf_counter() - t0

    for b in backbones:
        if cfg.ari_pretrained and b in pre_backbones and _safe(b) in mems:
            measure(f"{b} (pretrained)", mems[_safe(b)][0][0])
        for preset in cfg.ari_presets:
            main_key = f"simview-{_safe(b)}-{preset}"
            if cfg.ari_reuse_main and preset == cfg.finetune_preset and main_key in mems:
                measure(f"{b}, preset {preset}", mems[main_key][0][0])
                continue
            from simview.models.registry import ENCODERS
            from simview.models.weights import find_weights

            if find_weights(ENCODERS.get(b).weights) is None:
                continue
            ckpt = r.finetune(h, w, b, preset, cfg.finetune_seed, split_dir, tag="ari-")
            mem, _ = r.register(
                h,
                w,
                f"ari-{_safe(b)}-{preset}",
                f"simview:{ckpt}",
                obs_dir,
                None,
                "register-simview",
            )
            measure(f"{b}, preset {preset}", mem)
    r.timings.add(h.name, "ari", t_ari, False)


def _home_figures(
    r: _Runner,
    h: HomeSource,
    hi: int,
    fig_dir: Path,
    obs_dir: Path,
    pool: QueryPool,
    draw: np.ndarray,
    run_plans: list[MethodPlan],
    mems: dict[str, list[tuple[Any, PoolRanking]]],
) -> dict[str, dict[str, str]]:
    """The map of every home; neighbours and PCA figures of the first home."""
    from simview.eval import figures as F

    out: dict[str, dict[str, str]] = {}
    keys = [p.key for p in run_plans if p.key in mems]
    if not keys:
        return out
    labels = {p.key: p.label for p in run_plans}
    main = next((k for k in keys if k.startswith("simview-")), keys[0])
    mem0 = mems[main][0][0]
    rk0 = mems[main][0][1]
    # queries to show: one per instance, seeded, from trial 0's draw
    rng = np.random.default_rng(r.cfg.query_seed)
    inst = rng.permutation(np.unique(pool.instance_id[draw]))[: r.cfg.figure_queries]
    shown = [int(rng.choice(draw[pool.instance_id[draw] == i])) for i in inst]

    def cap(q: int) -> str:
        return f"{pool.category[q]} {pool.instance_id[q]}"

    if hi == 0:
        rows = []
        for q in shown:
            for k in keys:
                rk = mems[k][0][1]
                nb = tuple(
                    (
                        str(rk.crops[q, j]),
                        f"{mem0.instances[int(rk.ids[q, j])].category} {rk.ids[q, j]}"
                        if int(rk.ids[q, j]) in mem0.instances
                        else str(rk.ids[q, j]),
                        bool(rk.ids[q, j] == pool.instance_id[q]),
                    )
                    for j in range(min(3, rk.ids.shape[1]))
                    if rk.ids[q, j] >= 0
                )
                rows.append(F.NeighbourRow(labels[k], str(pool.crop[q]), cap(q), nb))
        if rows:
            p = F.neighbours_figure(rows, fig_dir / "neighbours.png")
            out["neighbours"] = {
                "path": str(p.relative_to(r.out)),
                "caption": f"{h.name}: top-3 retrieved instances (each shown by its best-matching "
                "stored view) for a few queries; green = the query's instance, red = a wrong one "
                "(cf. SimView Fig. 6). Fine-tuned rows use the run-0 model.",
            }
        pca = _pca_panels(mems, keys, labels, pool)
        if pca is not None:
            cat, panels = pca
            p = F.pca_figure(panels, fig_dir / "pca.png", title=f"{h.name}: {cat}")
            out["pca"] = {
                "path": str(p.relative_to(r.out)),
                "caption": f"{h.name}: observation features of every {cat} instance on their "
                "first three principal components, coloured by instance, pretrained vs "
                "fine-tuned (cf. SimView Fig. 7).",
            }
    # map
    try:
        mp = _map_figure(h, fig_dir / f"map-{_safe(h.name)}.png", obs_dir, pool, shown, mem0, rk0)
        out[f"map-{h.name}"] = {
            "path": str(mp[0].relative_to(r.out)),
            "caption": f"{h.name}: free space (light), exploration points (blue), instances "
            f"(squares, by category); for {len(shown)} queries, the camera (triangle), an arrow to "
            f"the instance {labels[main]} retrieved (green right, red wrong; dotted: the true "
            f"instance) and its navigation goal (star). {mp[1]}",
        }
    except SimViewError as e:
        log.warning("map of %s skipped: %s", h.name, e)
    return out


def _pca_panels(
    mems: dict[str, list[tuple[Any, PoolRanking]]],
    keys: list[str],
    labels: dict[str, str],
    pool: QueryPool,
) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]] | None:
    pre = next((k for k in keys if not k.startswith("simview-")), None)
    fin = next((k for k in keys if k.startswith("simview-")), None)
    use = [k for k in (pre, fin) if k is not None]
    if not use:
        return None
    mem = mems[use[0]][0][0]
    # the goal category with the most instances in the memory
    by_cat: dict[str, set[int]] = {}
    goal = set(pool.category.tolist())
    for i in np.unique(np.asarray(mem.instance_id)).tolist():
        c = mem.instances[int(i)].category
        if c in goal:
            by_cat.setdefault(c, set()).add(int(i))
    if not by_cat:
        return None
    cat = max(sorted(by_cat), key=lambda c: len(by_cat[c]))
    panels = {}
    rng = np.random.default_rng(0)
    for k in use:
        m = mems[k][0][0]
        iid = np.asarray(m.instance_id)
        rows = np.flatnonzero(np.isin(iid, sorted(by_cat[cat])))
        keep = []
        for i in sorted(by_cat[cat]):
            r_i = rows[iid[rows] == i]
            keep.append(rng.permutation(r_i)[:60] if len(r_i) > 60 else r_i)
        sel = np.sort(np.concatenate(keep))
        if len(sel) >= 2:
            panels[labels[k]] = (np.asarray(m.vectors[sel], np.float32), iid[sel])
    return (cat, panels) if panels else None


def _map_figure(
    h: HomeSource,
    path: Path,
    obs_dir: Path,
    pool: QueryPool,
    shown: list[int],
    memory: Any,
    rk: PoolRanking,
) -> tuple[Path, str]:
    import pyarrow.parquet as pq

    from simview.eval import figures as F

    free = extent = None
    fs = None
    if (obs_dir / "free_space.npy").is_file():
        from simview.observe.freespace import FreeSpace

        fs = FreeSpace.load(obs_dir)
        rows, cols = np.asarray(fs.grid).shape
        extent = (
            fs.origin_x,
            fs.origin_x + cols * fs.cell,
            fs.origin_z,
            fs.origin_z + rows * fs.cell,
        )
        free = np.asarray(fs.grid, bool)
    tab = pq.read_table(
        obs_dir / "observations.parquet", columns=["point_id", "pos_x", "pos_z"]
    ).to_pydict()
    pts = np.unique(
        np.stack([np.asarray(tab["pos_x"], float), np.asarray(tab["pos_z"], float)], 1).round(3),
        axis=0,
    )
    inst = [
        (i, rec.category, rec.centroid[0], rec.centroid[2])
        for i, rec in sorted(memory.instances.items())
        if rec.centroid is not None and rec.category not in ("wall", "floor", "ceiling", "door")
    ]
    cen = {i: (x, z) for i, _, x, z in inst}
    note = ""
    goal_fn = None
    from simview.memory.query import goal_context

    ctx, why = goal_context(memory)
    if ctx is not None:
        from simview.memory.goal import navigation_goal

        def goal_fn(iid: int) -> tuple[float, float] | None:
            g = navigation_goal(ctx.scene, ctx.free_space, iid, ctx.renderer)
            return None if g is None else (g[0], g[2])
    else:
        note = f"Navigation goals not drawn: {why}."
    qs = []
    for q in shown:
        t, j = int(pool.instance_id[q]), int(rk.ids[q, 0])
        if t not in cen or j not in cen or not np.all(np.isfinite(pool.cam_xz[q])):
            continue
        g = goal_fn(j) if goal_fn is not None else None
        qs.append(
            F.MapQuery(
                camera_xz=(float(pool.cam_xz[q, 0]), float(pool.cam_xz[q, 1])),
                true_xz=cen[t],
                retrieved_xz=cen[j],
                goal_xz=g,
                correct=t == j,
                label=f"q{pool.query_id[q]}",
            )
        )
    p = F.home_map_figure(
        path, free=free, extent=extent, instances=inst, points_xz=pts, queries=qs, title=h.name
    )
    return p, note


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
    }


def _results(
    cfg: EvalConfig,
    sources: list[HomeSource],
    plans: list[MethodPlan],
    scores: dict[str, dict[str, list[RetrievalScores]]],
    ari_rows: dict[str, dict[str, dict[str, float]]],
    figures: dict[str, dict[str, str]],
    n_short: dict[str, dict[int, int]],
    r: _Runner,
    extra: dict[str, Any] | None,
) -> dict[str, Any]:
    homes = [h.name for h in sources]
    methods = []
    for p in plans:
        row: dict[str, Any] = {
            "method": p.label,
            "arch": p.arch,
            "encoder": p.spec,
            "kind": p.kind,
            "status": p.status,
            "note": p.note,
            "per_home": {},
            "average": None,
        }
        if p.status == "ok" and p.key in scores and all(hn in scores[p.key] for hn in homes):
            row["per_home"] = {hn: trial_stat(scores[p.key][hn]) for hn in homes}
            row["average"] = average_stat({hn: scores[p.key][hn] for hn in homes})
            row["ap_trial0"] = {
                hn: {str(k): v for k, v in scores[p.key][hn][0].ap.items()} for hn in homes
            }
        methods.append(row)
    ari = None
    if ari_rows:
        rows = []
        for label, per in ari_rows.items():
            ok = all(hn in per for hn in homes)
            avg = {
                half: float(np.nanmean([per[hn][half] for hn in homes])) if ok else float("nan")
                for half in ("train", "test")
            }
            rows.append(
                {
                    "model": label,
                    "status": "ok" if ok else "partial",
                    "note": "",
                    "per_home": per,
                    "average": avg,
                }
            )
        ari = {"split_seed": cfg.ari_split_seed, "rows": rows}
    settings = {
        k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(cfg).items()
    }
    settings["n_finetune_runs"] = cfg.n_finetune_runs
    if extra:
        settings.update(extra)
    return {
        "format": "simview-results/1",
        "created": time.strftime("%Y-%m-%d %H:%M:%S %z"),
        "simview_version": __version__,
        "machine": _machine(),
        "settings": settings,
        "protocol": protocol_lines(cfg),
        "differences_from_paper": differences_from_paper(cfg),
        "homes": homes,
        "home_sources": {h.name: str(h.path) for h in sources},
        "instances_short_of_queries": {
            hn: {str(k): v for k, v in d.items()} for hn, d in n_short.items()
        },
        "methods": methods,
        "ari": ari,
        "figures": figures,
        "timings": r.timings.per_stage(),
    }
