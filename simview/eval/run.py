"""The paper's experiment end to end: explore → queries → register → fine-tune → retrieve → report.

``simview evaluate`` and ``simview demo`` call :func:`evaluate`. For every home it runs (or
reuses) each stage of :mod:`simview.eval.stages` under ``REPORT_DIR/work/<home>/``, scores it
(:mod:`simview.eval.scoring`), draws its figures (:mod:`simview.eval.report_figures`), and at
the end writes the report from :func:`simview.eval.results.build_results`.

The protocol (SimView §IV-C): trial t draws K queries per goal instance from the pool with seed
``query seed + t`` (the same draw for every method), and uses the SimView model fine-tuned with
seed ``finetune seed + (t mod runs)``; each query scores 1 when its top-1 retrieved instance is
its own; AP per instance, mAP over instances; mean ± std over trials. Latency (ms per query) of
an embedding row: the wall-clock of embedding the whole pool (batched) plus retrieving it,
divided by the pool size. Verification rows are scored on one seeded subset of the pool, beside
the embedding-only numbers of the same model on the same subset.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.eval import stages
from simview.eval.built import BuiltHome, BuiltMapSettings, built_results, evaluate_built
from simview.eval.cache import Progress, StageCache, Timings, file_fingerprint, safe_name
from simview.eval.conditions import evaluate_conditions
from simview.eval.config import KEYPOINT_LABEL, EvalConfig
from simview.eval.homes import HomeSource, check_out_dir, resolve_homes
from simview.eval.plan import (
    MethodPlan,
    NavMethodPlan,
    VerifyRowPlan,
    checkpoint_spec,
    plan_methods,
    plan_nav_methods,
    plan_verify_rows,
    weights_file,
)
from simview.eval.pool import QueryPool, read_pool, trial_draws, verification_subset
from simview.eval.report import write_report
from simview.eval.report_figures import home_figures, nav_figures
from simview.eval.results import build_results
from simview.eval.scoring import (
    AriScore,
    HomeScores,
    KeypointWork,
    MethodScores,
    ModelRun,
    PoolRanking,
    VerifyScores,
    ari_score,
    categories,
    identical_set_scores,
    rank_pool,
    score_subset,
    score_trials,
    short_of_queries,
)
from simview.eval.verification import ChargedMatcher, SubsetRanking, keypoint_subset, verify_subset
from simview.io import atomic_write
from simview.memory.store import Memory

__all__ = ["EvalOutcome", "HomeJob", "HomeRunner", "evaluate", "run_homes"]

_MEMORY_FILES = ["header.json", "vectors.npy", "observations.parquet"]


@dataclass(frozen=True)
class EvalOutcome:
    """What :func:`evaluate` produced.

    Attributes:
        results: the ``results.json`` document.
        paths: name → written file (results, tables, report, timings).
    """

    results: dict[str, Any]
    paths: dict[str, Path]


def evaluate(
    homes: Sequence[Path],
    out_dir: Path,
    cfg: EvalConfig | None = None,
    *,
    overwrite: bool = False,
    progress: Progress | None = None,
    timings: Timings | None = None,
    extra_settings: dict[str, Any] | None = None,
    built_map: BuiltMapSettings | None = None,
    runner: HomeRunner | None = None,
) -> EvalOutcome:
    """Run the paper's evaluation on ``homes`` and write the report into ``out_dir``.

    Args:
        homes: scene directories (HM3D layout) or work directories (``explore/`` + ``queries/``).
        out_dir: report directory: ``report.html``, ``results.json``, ``tables.md``,
            ``timings.json``, ``figures/``, and the cached stages under ``work/``.
        cfg: settings (default :class:`~simview.eval.config.EvalConfig`, the demo's).
        overwrite: allow an existing report directory (its up-to-date stages are reused).
        progress: called with one line per stage (the CLI prints them).
        timings: an existing timer to add to (the demo's, which also timed generation).
        extra_settings: more settings to record in ``results.json`` (the demo's seeds).
        built_map: also build each home's map from its own RGB-D frames and score every method
            on it (:mod:`simview.eval.built`; ``results.json`` ``built_map``); None: not.
        runner: runs every home's stages and scores (default :func:`run_homes`, one home after
            the other here; :class:`simview.eval.cluster.RayRunner`: Ray tasks).

    Raises:
        SimViewError: bad homes, encoders listed twice or unknown, an existing report directory
            without ``overwrite``, or a failing stage's own error.
    """
    cfg = cfg or EvalConfig()
    sources = resolve_homes(homes)
    out = check_out_dir(out_dir, overwrite)
    plans = plan_methods(cfg)
    run_plans = [p for p in plans if p.status == "ok"]
    if cfg.nav.enabled:
        _check_scenes(sources)
    v_plans = plan_verify_rows(cfg, run_plans)
    n_plans = plan_nav_methods(cfg, run_plans)
    cache = StageCache(out / "work", timings or Timings(), progress)
    scores: list[HomeScores] = []
    built: list[BuiltHome] = []
    figures: dict[str, dict[str, str]] = {}
    try:
        for s, f in (runner or run_homes)(
            HomeJob(tuple(sources), cfg, tuple(run_plans), tuple(v_plans), tuple(n_plans), out),
            cache,
        ):
            scores.append(s)
            figures.update(f)
        if built_map is not None:
            built = [evaluate_built(h, cache, cfg, built_map, run_plans) for h in sources]
        # Query conditions and the open set need every home's pool (other homes' objects).
        conditions = (
            evaluate_conditions(sources, cache, cfg, run_plans) if cfg.conditions.enabled else None
        )
    finally:
        _write_timings(out, cache.timings, cfg)
    per_stage = cache.timings.per_stage()
    results = build_results(
        cfg, sources, plans, v_plans, n_plans, scores, figures, per_stage, extra_settings
    ).to_json()
    if conditions is not None:
        results["query_conditions"] = conditions
    if built_map is not None:
        results["built_map"] = built_results(built, run_plans, built_map)
    credits = _credits(sources)
    if credits:
        results["credits"] = credits
    paths = write_report(results, out)
    paths["timings"] = _write_timings(out, cache.timings, cfg)
    return EvalOutcome(results, paths)


@dataclass(frozen=True)
class HomeJob:
    """What a :data:`HomeRunner` needs to evaluate every home.

    Attributes:
        sources: the homes, in report order.
        cfg: the run's settings.
        run_plans: the methods run; v_plans: verification rows; n_plans: navigation methods.
        report_dir: the report directory (figures are drawn into it).
    """

    sources: tuple[HomeSource, ...]
    cfg: EvalConfig
    run_plans: tuple[MethodPlan, ...]
    v_plans: tuple[VerifyRowPlan, ...]
    n_plans: tuple[NavMethodPlan, ...]
    report_dir: Path

    def home(self, i: int, cache: StageCache) -> tuple[HomeScores, dict[str, dict[str, str]]]:
        """Every stage, score and figure of home ``i`` (its stages run or reused in ``cache``)."""
        return _evaluate_home(
            self.sources[i], cache, self.cfg, self.run_plans, self.v_plans, self.n_plans,
            self.report_dir, first=i == 0,
        )  # fmt: skip


#: Runs a :class:`HomeJob`: (scores, figures) of each home in order, timings added to the cache.
HomeRunner = Callable[[HomeJob, StageCache], list[tuple[HomeScores, dict[str, dict[str, str]]]]]


def run_homes(
    job: HomeJob, cache: StageCache
) -> list[tuple[HomeScores, dict[str, dict[str, str]]]]:
    """The default runner: each home here, one after the other."""
    return [job.home(i, cache) for i in range(len(job.sources))]


def _credits(sources: Sequence[HomeSource]) -> list[dict[str, Any]]:
    """Each home's ``ATTRIBUTION.txt`` (models from furniture libraries and their licenses)."""
    out = []
    for h in sources:
        f = h.scene_dir / "ATTRIBUTION.txt" if h.scene_dir is not None else None
        if f is not None and f.is_file():
            out.append({"home": h.name, "attribution": f.read_text(encoding="utf-8").splitlines()})
    return out


def _write_timings(out: Path, timings: Timings, cfg: EvalConfig) -> Path:
    doc = timings.to_json(cfg.budgets)
    return atomic_write(out / "timings.json", json.dumps(doc, indent=1) + "\n")


def _check_scenes(sources: Sequence[HomeSource]) -> None:
    for h in sources:
        if h.scene_dir is None:
            raise SimViewError(
                f"--navigate needs each home's scene (episodes are scored on it); home "
                f"{h.name} ({h.path}) records none; pass its scene directory"
            )


def _evaluate_home(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    run_plans: Sequence[MethodPlan],
    v_plans: Sequence[VerifyRowPlan],
    n_plans: Sequence[NavMethodPlan],
    report_dir: Path,
    *,
    first: bool,
) -> tuple[HomeScores, dict[str, dict[str, str]]]:
    """Every stage, score and figure of one home."""
    obs_dir = stages.explore(home, cache, cfg.explore)
    query_dir = stages.queries(home, cache, cfg.queries, obs_dir)
    pool = read_pool(query_dir)
    split_dir, halves = obs_dir, {}
    if cfg.ari.needed:
        halves = stages.observation_halves(obs_dir, cfg.ari.split_seed)
        split_dir = stages.split(home, cache, cfg.ari.split_seed, obs_dir)
    draws = trial_draws(pool, cfg)
    twins = stages.identical_sets(home, cache)
    models, methods, cats = _retrieval(
        home, cache, cfg, run_plans, obs_dir, split_dir, pool, draws, twins
    )
    ari: dict[str, AriScore] = {}
    if cfg.ari.needed:
        ari = _ari(home, cache, cfg, run_plans, models, obs_dir, split_dir, halves)
    t0 = time.perf_counter()
    figures = home_figures(
        home, report_dir, obs_dir, pool, draws[0], run_plans, models, cfg, first=first
    )
    cache.timings.add(home.name, "figures", time.perf_counter() - t0, False)
    verify: dict[str, VerifyScores] = {}
    work = None
    if v_plans:
        verify, work = _verification(
            home, cache, cfg, obs_dir, pool, v_plans, models, methods, cats
        )
    ep_dir = None
    nav_runs: dict[str, Path] = {}
    if n_plans:
        ep_dir = stages.episodes(home, cache, cfg.nav, obs_dir, query_dir)
        for nm in n_plans:
            mem_dir = cache.home_dir(home) / "memory" / models[nm.plan_key][0].mem_key
            nav_runs[nm.key] = stages.navigate(
                home, cache, cfg.verify, nm.key, mem_dir, ep_dir, nm.verify
            )
        t0 = time.perf_counter()
        figures.update(nav_figures(home, report_dir, n_plans, nav_runs, cfg.nav))
        cache.timings.add(home.name, "figures", time.perf_counter() - t0, False)
    short = short_of_queries(pool, cfg.queries.per_trial)
    scores = HomeScores(home.name, short, methods, ari, verify, work, ep_dir, nav_runs)
    return scores, figures


def _registered(
    home: HomeSource,
    cache: StageCache,
    name: str,
    spec: str,
    obs_dir: Path,
    pool: QueryPool,
    stage: str,
) -> tuple[Memory, np.ndarray, np.ndarray | None]:
    """Register (or reuse) a memory and the pool's features (and context features); load them."""
    mem_dir = stages.register(home, cache, name, spec, obs_dir, pool, stage)
    qf = stages.read_query_features(home, cache, name, pool)
    return Memory.load(mem_dir), qf, stages.read_query_context(home, cache, name, pool)


def _retrieval(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    run_plans: Sequence[MethodPlan],
    obs_dir: Path,
    split_dir: Path,
    pool: QueryPool,
    draws: Sequence[np.ndarray],
    twins: Mapping[int, int],
) -> tuple[dict[str, list[ModelRun]], dict[str, MethodScores], dict[int, str]]:
    """Memories, rankings and trial scores of every method on one home (pretrained first).

    ``twins``: the home's identical sets; each method is also scored on the queries whose goal
    is in one and on the others (Table II on identical sets; with context features, the
    object-only ranking too).

    Returns:
        (method key → its models, run 0 first; method key → its scores; instance categories).
    """
    models: dict[str, list[ModelRun]] = {}
    methods: dict[str, MethodScores] = {}
    cats: dict[int, str] = {}
    t_score = 0.0
    n = len(pool.crop)
    for p in run_plans:
        if p.kind == "simview":
            continue
        mem, q, qc = _registered(home, cache, p.key, p.spec, obs_dir, pool, "register")
        t0 = time.perf_counter()
        rk = rank_pool(mem, q, cfg.ranked, qc)
        t_rank = time.perf_counter() - t0
        latency = stages.embed_seconds(home, cache, p.key, p.spec, pool) + t_rank / n
        cats = cats or categories(mem, pool)
        obj = [rank_pool(mem, q, cfg.ranked)] if _with_context(mem, qc) else None
        methods[p.key] = MethodScores(
            score_trials(pool, draws, [rk], cats),
            latency,
            identical_set_scores(pool, draws, [rk], cats, twins, obj),
        )
        t_score += time.perf_counter() - t0
        models[p.key] = [ModelRun(mem, rk, p.key)]
    preset = cfg.finetune.preset
    for p in run_plans:
        if p.kind != "simview":
            continue
        assert preset is not None  # plan_methods plans SimView rows only with a preset
        reuse = cfg.ari.reuse_main and preset in cfg.ari.presets and cfg.ari.needed
        train_dir = split_dir if reuse else obs_dir
        runs: list[ModelRun] = []
        objects: list[PoolRanking] = []
        latency = 0.0
        for k in range(cfg.n_finetune_runs):
            seed = cfg.finetune.seed + k
            ckpt = stages.finetune(home, cache, cfg.finetune, p.spec, preset, seed, train_dir)
            spec, name = checkpoint_spec(ckpt), f"{p.key}-s{seed}"
            mem, q, qc = _registered(home, cache, name, spec, obs_dir, pool, "register-simview")
            t0 = time.perf_counter()
            rk = rank_pool(mem, q, cfg.ranked, qc)
            t_rank = time.perf_counter() - t0
            if k == 0:
                latency = stages.embed_seconds(home, cache, name, spec, pool) + t_rank / n
            cats = cats or categories(mem, pool)
            if _with_context(mem, qc):
                objects.append(rank_pool(mem, q, cfg.ranked))
            t_score += time.perf_counter() - t0
            runs.append(ModelRun(mem, rk, name))
        t0 = time.perf_counter()
        rks = [r.ranking for r in runs]
        trials = score_trials(pool, draws, rks, cats)
        same = identical_set_scores(pool, draws, rks, cats, twins, objects or None)
        methods[p.key] = MethodScores(trials, latency, same)
        t_score += time.perf_counter() - t0
        models[p.key] = runs
    cache.timings.add(home.name, "score", t_score, False)
    return models, methods, cats


def _with_context(memory: Memory, qctx: np.ndarray | None) -> bool:
    """Whether :func:`rank_pool` ranked with context features (then object only differs)."""
    return qctx is not None and memory.context is not None


def _ari(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    run_plans: Sequence[MethodPlan],
    models: Mapping[str, Sequence[ModelRun]],
    obs_dir: Path,
    split_dir: Path,
    halves: Mapping[str, np.ndarray],
) -> dict[str, AriScore]:
    """ARI of k-means on the train / test halves for the pretrained and fine-tuned models."""
    pre_backbones = {p.spec for p in run_plans if p.kind == "pretrained"}
    backbones = [p.spec for p in run_plans if p.kind == "simview"] or sorted(pre_backbones)
    out: dict[str, AriScore] = {}
    mem_root = cache.home_dir(home) / "memory"

    def measure(label: str, memory: Memory, mem_dir: Path) -> None:
        def compute() -> tuple[float, float]:
            got = ari_score(memory, halves, cfg.ari, label, home.name)
            return got.train, got.test

        out[label] = AriScore(
            *stages.ari_row(home, cache, cfg.ari, label, mem_dir, obs_dir, compute)
        )

    for b in backbones:
        if cfg.ari.pretrained and b in pre_backbones and safe_name(b) in models:
            run = models[safe_name(b)][0]
            measure(f"{b} (pretrained)", run.memory, mem_root / run.mem_key)
        for preset in cfg.ari.presets:
            main_key = f"simview-{safe_name(b)}-{preset}"
            if cfg.ari.reuse_main and preset == cfg.finetune.preset and main_key in models:
                run = models[main_key][0]
                measure(f"{b}, preset {preset}", run.memory, mem_root / run.mem_key)
                continue
            if weights_file(b)[0] is None:
                continue
            ckpt = stages.finetune(
                home, cache, cfg.finetune, b, preset, cfg.finetune.seed, split_dir, tag="ari-"
            )
            name = f"ari-{safe_name(b)}-{preset}"
            spec = checkpoint_spec(ckpt)
            mem_dir = stages.register(home, cache, name, spec, obs_dir, None, "register-simview")
            measure(f"{b}, preset {preset}", Memory.load(mem_dir), mem_dir)
    return out


def _verification(
    home: HomeSource,
    cache: StageCache,
    cfg: EvalConfig,
    obs_dir: Path,
    pool: QueryPool,
    v_plans: Sequence[VerifyRowPlan],
    models: Mapping[str, Sequence[ModelRun]],
    methods: Mapping[str, MethodScores],
    cats: Mapping[int, str],
) -> tuple[dict[str, VerifyScores], KeypointWork | None]:
    """Verified / keypoint rankings of the home's verification subset, scored."""
    vcfg = cfg.verify
    sub = verification_subset(pool, cfg)
    rerank = stages.verify_config(vcfg)
    work_dir = cache.home_dir(home)
    matcher: list[ChargedMatcher] = []

    def get_matcher() -> ChargedMatcher:
        if not matcher:
            matcher.append(stages.new_matcher(cache, vcfg))
        return matcher[0]

    def say_every(label: str) -> Callable[[int, int], None]:
        t0 = time.perf_counter()

        def f(done: int, total: int) -> None:
            if done % 10 == 0 or done == total:
                el = time.perf_counter() - t0
                cache.say(
                    f"[{home.name}] {label}: {done}/{total} queries, {el:.0f} s "
                    f"(~{el / done * (total - done):.0f} s left)"
                )

        return f

    common = {
        "rows": sub.tolist(),
        "queries": file_fingerprint([pool.query_dir / "queries.parquet"]),
        "width": cfg.ranked,
    }
    out: dict[str, VerifyScores] = {}
    for vp in v_plans:
        base = models[vp.base_key][0]
        if vp.kind == "verify":
            q = stages.read_query_features(home, cache, base.mem_key, pool)
            key = {
                **common,
                "memory": file_fingerprint(
                    [work_dir / "memory" / base.mem_key / n for n in _MEMORY_FILES]
                ),
                "qfeat": file_fingerprint([work_dir / "qfeat" / f"{base.mem_key}.npy"]),
                "verify": dataclasses.asdict(rerank),
            }

            def compute(
                m: Memory = base.memory, q: np.ndarray = q, label: str = vp.label
            ) -> SubsetRanking:
                cache.say(f"[{home.name}] verify {label}: {len(sub)} queries ...")
                return verify_subset(
                    m, list(pool.crop), q, sub, rerank, get_matcher(), cfg.ranked,
                    progress=say_every(f"verify {label}"),
                )  # fmt: skip

            res = stages.verify_row(home, cache, vcfg, vp.key, "verify", key, compute)
            base_latency = methods[vp.base_key].latency_s
        else:
            key = {
                **common,
                "obs": file_fingerprint([obs_dir / "observations.parquet"]),
                "views": vcfg.views,
            }

            def compute_kp(m: Memory = base.memory) -> SubsetRanking:
                cache.say(f"[{home.name}] {KEYPOINT_LABEL}: {len(sub)} queries ...")
                return keypoint_subset(
                    m, list(pool.crop), sub, vcfg.views, get_matcher(), cfg.ranked,
                    progress=say_every("keypoints"),
                )  # fmt: skip

            res = stages.verify_row(home, cache, vcfg, vp.key, "keypoints", key, compute_kp)
            base_latency = 0.0
        if not np.array_equal(res.rows, sub):
            where = work_dir / "verify"
            raise SimViewError(f"{where}: cached rankings of other queries; remove it")
        out[vp.key] = score_subset(res, base.ranking, pool, cats, base_latency)
    work = None
    if matcher:
        m = matcher[0]
        st = m.m.stats
        work = KeypointWork(
            stored_crops_described=len(m.stored),
            features_extracted=int(st.extracted),
            feature_seconds=round(float(st.extract_s), 3),
            pairs_matched=int(st.pairs),
            match_seconds=round(float(st.match_s), 3),
            ransac_seconds=round(float(st.ransac_s), 3),
        )
    return out, work
