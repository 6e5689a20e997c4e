"""The records of ``results.json`` (format ``simview-results/1``, docs/contracts.md).

:func:`build_results` turns the per-home scores into a :class:`Results`; each record's
``to_json`` gives its part of the document. No torch.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview import __version__
from simview.eval.aggregate import average_stat, trial_stat
from simview.eval.config import EvalConfig, differences_from_paper, protocol_lines, settings_record
from simview.eval.homes import HomeSource
from simview.eval.plan import MethodPlan, NavMethodPlan, VerifyRowPlan
from simview.eval.report import RESULTS_FORMAT
from simview.eval.scoring import (
    AriScore,
    HomeScores,
    IdenticalSetScores,
    MethodScores,
    VerifyScores,
)
from simview.nav.navigate import read_run
from simview.nav.navigate import summary as nav_summary

__all__ = [
    "AriResult",
    "MethodResult",
    "NavMethodResult",
    "NavigationResult",
    "Results",
    "VerifyResult",
    "build_results",
    "machine",
]

#: How ``simview navigate`` measures the latency in the navigation table.
NAV_LATENCY = (
    "per query, as `simview navigate` measures it: the batch's embedding + "
    "retrieval time per goal image, plus its verification wall-clock (stored-crop "
    "keypoint features read from work/keypoint-features when the evaluation cached "
    "them)"
)


def _latency(per_home_s: Mapping[str, float], homes: Sequence[str]) -> dict[str, Any] | None:
    """Milliseconds per query per home and their mean; None unless every home has one."""
    if not all(h in per_home_s for h in homes):
        return None
    ms = {h: per_home_s[h] * 1000.0 for h in homes}
    return {"per_home": ms, "mean": float(np.mean(list(ms.values())))}


@dataclass(frozen=True)
class MethodResult:
    """One row of the methods table (Table I): a planned method and its scores per home."""

    plan: MethodPlan
    scores: Mapping[str, MethodScores]
    homes: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """The row of ``results.json`` ``methods``."""
        p, sc, homes = self.plan, self.scores, self.homes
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
        if p.status == "ok" and all(h in sc for h in homes):
            row["per_home"] = {h: trial_stat(sc[h].trials) for h in homes}
            row["average"] = average_stat({h: sc[h].trials for h in homes})
            row["ap_trial0"] = {
                h: {str(k): v for k, v in sc[h].trials[0].ap.items()} for h in homes
            }
        if sc:
            row["latency_ms"] = _latency({h: s.latency_s for h, s in sc.items()}, homes)
        same = _identical_sets({h: sc[h].identical for h in homes if h in sc})
        if p.status == "ok" and same is not None:
            row["identical_sets"] = same
        return row


#: The parts of ``identical_sets`` in a method row (:class:`IdenticalSetScores` fields).
_SET_PARTS = ("twins", "others", "twins_object", "others_object")


def _identical_sets(per_home: Mapping[str, IdenticalSetScores | None]) -> dict[str, Any] | None:
    """A method's Table II on identical sets: per home with any, and their average per part.

    ``{"goals": {home: n}, "per_home": {home: {part: STAT}}, "average": {part: STAT}}``; a
    part is present where it has scores (``*_object`` only for a ranking with context), its
    average over the homes that have it. None when no home has a goal in an identical set.
    """
    have = {h: s for h, s in per_home.items() if s is not None}
    if not have:
        return None
    out: dict[str, Any] = {"goals": {h: s.goals for h, s in have.items()}, "per_home": {}}
    for h, s in have.items():
        out["per_home"][h] = {k: trial_stat(getattr(s, k)) for k in _SET_PARTS if getattr(s, k)}
    avg: dict[str, Any] = {}
    for k in _SET_PARTS:
        parts = {h: getattr(s, k) for h, s in have.items() if getattr(s, k)}
        if parts:
            avg[k] = average_stat(parts)
    out["average"] = avg
    return out


@dataclass(frozen=True)
class VerifyResult:
    """A verification row of the methods table, scored on the verification subset."""

    plan: VerifyRowPlan
    baseline_label: str
    scores: Mapping[str, VerifyScores]
    homes: tuple[str, ...]
    queries_per_instance: int
    seed: int

    def to_json(self) -> dict[str, Any]:
        """The row of ``results.json`` ``methods`` (with ``subset`` and ``baseline``)."""
        vp, homes = self.plan, self.homes
        sc = {h: self.scores[h].scores for h in homes}
        base = {h: self.scores[h].baseline for h in homes}
        return {
            "method": vp.label,
            "arch": vp.arch,
            "encoder": vp.spec,
            "kind": vp.kind,
            "status": "ok",
            "note": "",
            "per_home": {h: trial_stat([sc[h]]) for h in homes},
            "average": average_stat({h: [sc[h]] for h in homes}),
            "ap_trial0": {h: {str(k): v for k, v in sc[h].ap.items()} for h in homes},
            "subset": {
                "queries_per_instance": self.queries_per_instance,
                "seed": self.seed,
                "n_queries": {h: sc[h].n_queries for h in homes},
            },
            "baseline": {
                "method": self.baseline_label,
                "per_home": {h: trial_stat([base[h]]) for h in homes},
                "average": average_stat({h: [base[h]] for h in homes}),
            },
            "latency_ms": _latency({h: self.scores[h].latency_s for h in homes}, homes),
            "details": {h: self.scores[h].details for h in homes},
        }


@dataclass(frozen=True)
class AriResult:
    """One row of the ARI table (appendix Table III)."""

    model: str
    per_home: Mapping[str, AriScore]
    homes: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """The row of ``results.json`` ``ari.rows``."""
        ok = all(h in self.per_home for h in self.homes)
        avg = {
            half: float(np.nanmean([getattr(self.per_home[h], half) for h in self.homes]))
            if ok
            else float("nan")
            for half in ("train", "test")
        }
        return {
            "model": self.model,
            "status": "ok" if ok else "partial",
            "note": "",
            "per_home": {h: s.to_json() for h, s in self.per_home.items()},
            "average": avg,
        }


@dataclass(frozen=True)
class NavMethodResult:
    """One method of the navigation table: SR, SPL, … per home and pooled over homes."""

    plan: NavMethodPlan
    model: str
    per_home: Mapping[str, dict[str, Any]]
    overall: dict[str, Any]
    runs: Mapping[str, Path]

    def to_json(self) -> dict[str, Any]:
        """The entry of ``results.json`` ``navigation.methods``."""
        return {
            "method": self.plan.label,
            "navigation": "embedding+verify" if self.plan.verify else "embedding",
            "model": self.model,
            "per_home": dict(self.per_home),
            "overall": self.overall,
            "runs": {h: str(p) for h, p in self.runs.items()},
        }


@dataclass(frozen=True)
class NavigationResult:
    """The navigation table and its episodes."""

    per_instance: int
    seed: int
    episodes: Mapping[str, dict[str, Any]]
    methods: tuple[NavMethodResult, ...]
    definitions: Mapping[str, Any]

    def to_json(self) -> dict[str, Any]:
        """``results.json`` ``navigation``."""
        return {
            "per_instance": self.per_instance,
            "seed": self.seed,
            "episodes": dict(self.episodes),
            "methods": [m.to_json() for m in self.methods],
            "definitions": {**self.definitions, "latency_ms": NAV_LATENCY},
        }


@dataclass(frozen=True)
class Results:
    """Everything ``results.json`` records of one evaluation run."""

    created: str
    machine: Mapping[str, Any]
    settings: Mapping[str, Any]
    protocol: tuple[str, ...]
    differences_from_paper: tuple[str, ...]
    home_sources: Mapping[str, Path]
    short: Mapping[str, Mapping[int, int]]
    methods: tuple[MethodResult | VerifyResult, ...]
    ari_split_seed: int
    ari: tuple[AriResult, ...]
    figures: Mapping[str, dict[str, str]]
    timings: Mapping[str, float]
    verification: dict[str, Any] | None = None
    navigation: NavigationResult | None = None

    def to_json(self) -> dict[str, Any]:
        """The ``results.json`` document."""
        doc: dict[str, Any] = {
            "format": RESULTS_FORMAT,
            "created": self.created,
            "simview_version": __version__,
            "machine": dict(self.machine),
            "settings": dict(self.settings),
            "protocol": list(self.protocol),
            "differences_from_paper": list(self.differences_from_paper),
            "homes": list(self.home_sources),
            "home_sources": {h: str(p) for h, p in self.home_sources.items()},
            "instances_short_of_queries": {
                h: {str(k): v for k, v in d.items()} for h, d in self.short.items()
            },
            "methods": [m.to_json() for m in self.methods],
            "ari": {"split_seed": self.ari_split_seed, "rows": [r.to_json() for r in self.ari]}
            if self.ari
            else None,
            "figures": dict(self.figures),
            "timings": dict(self.timings),
        }
        if self.verification is not None:
            doc["verification"] = self.verification
        if self.navigation is not None:
            doc["navigation"] = self.navigation.to_json()
        return doc


def machine() -> dict[str, Any]:
    """The machine the run was timed on."""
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


def _ari_rows(scores: Sequence[HomeScores], homes: tuple[str, ...]) -> tuple[AriResult, ...]:
    per: dict[str, dict[str, AriScore]] = {}
    for hs in scores:
        for label, s in hs.ari.items():
            per.setdefault(label, {})[hs.home] = s
    return tuple(AriResult(label, p, homes) for label, p in per.items())


def _navigation(
    cfg: EvalConfig,
    n_plans: Sequence[NavMethodPlan],
    scores: Sequence[HomeScores],
    labels: Mapping[str, str],
) -> NavigationResult:
    """The navigation table, read from each method's ``simview navigate`` runs."""
    methods = []
    definitions: dict[str, Any] = {}
    for nm in n_plans:
        per_home: dict[str, Any] = {}
        recs_all: list[dict[str, Any]] = []
        for hs in scores:
            res, recs = read_run(hs.nav_runs[nm.key])
            definitions = res.get("definitions", definitions)
            per_home[hs.home] = nav_summary(recs)
            recs_all += recs
        runs = {hs.home: hs.nav_runs[nm.key] for hs in scores}
        methods.append(
            NavMethodResult(nm, labels[nm.plan_key], per_home, nav_summary(recs_all), runs)
        )
    eps = {}
    for hs in scores:
        assert hs.episodes_dir is not None
        doc = json.loads((hs.episodes_dir / "episodes.json").read_text())
        eps[hs.home] = {
            "episodes": doc["episodes_total"],
            "goal_instances": doc["goal_instances"],
            "skipped": len(doc["skipped"]),
            "dir": str(hs.episodes_dir),
        }
    return NavigationResult(cfg.nav.per_instance, cfg.nav.seed, eps, tuple(methods), definitions)


def build_results(
    cfg: EvalConfig,
    sources: Sequence[HomeSource],
    plans: Sequence[MethodPlan],
    v_plans: Sequence[VerifyRowPlan],
    n_plans: Sequence[NavMethodPlan],
    scores: Sequence[HomeScores],
    figures: Mapping[str, dict[str, str]],
    timings: Mapping[str, float],
    extra_settings: Mapping[str, Any] | None = None,
) -> Results:
    """The run's :class:`Results` from its plans and per-home scores (in home order).

    Args:
        cfg: the run's settings.
        sources: the homes.
        plans: every row of the methods table.
        v_plans: the verification rows.
        n_plans: the navigation methods.
        scores: each home's scores.
        figures: figure name → ``{"path", "caption"}``.
        timings: seconds per stage.
        extra_settings: more settings to record (the demo's seeds).
    """
    homes = tuple(h.name for h in sources)
    labels = {p.key: p.label for p in plans}
    rows: list[MethodResult | VerifyResult] = [
        MethodResult(p, {hs.home: hs.methods[p.key] for hs in scores if p.key in hs.methods}, homes)
        for p in plans
    ]
    q = cfg.queries
    rows += [
        VerifyResult(vp, labels[vp.base_key], {hs.home: hs.verify[vp.key] for hs in scores},
                     homes, cfg.verify.queries_per_instance, q.seed)
        for vp in v_plans
    ]  # fmt: skip
    verification = None
    if v_plans:
        v = cfg.verify
        verification = {
            "top_n": v.top,
            "per_instance": v.views,
            "lambda": 1.0,
            "cap": 50,
            "features": v.features,
            "queries_per_instance": v.queries_per_instance,
            "seed": q.seed,
            "keypoint_work": {
                hs.home: hs.keypoint_work.to_json() for hs in scores if hs.keypoint_work
            },
        }
    settings = settings_record(cfg)
    settings.update(extra_settings or {})
    return Results(
        created=time.strftime("%Y-%m-%d %H:%M:%S %z"),
        machine=machine(),
        settings=settings,
        protocol=tuple(protocol_lines(cfg)),
        differences_from_paper=tuple(differences_from_paper(cfg)),
        home_sources={h.name: h.path for h in sources},
        short={hs.home: hs.short for hs in scores if hs.short},
        methods=tuple(rows),
        ari_split_seed=cfg.ari.split_seed,
        ari=_ari_rows(scores, homes),
        figures=figures,
        timings=timings,
        verification=verification,
        navigation=_navigation(cfg, n_plans, scores, labels) if n_plans else None,
    )
