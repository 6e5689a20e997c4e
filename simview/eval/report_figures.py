"""The report's figures from one home's models and scores (SimView Figs. 6-7, maps).

Neighbours and PCA figures of the first home, a top-down map of every home, and the episode
maps of navigation; drawn with :mod:`simview.eval.figures` (matplotlib on use). No torch.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from simview.errors import SimViewError
from simview.eval import figures as F
from simview.eval.cache import safe_name
from simview.eval.config import EvalConfig, NavSettings
from simview.eval.homes import HomeSource
from simview.eval.plan import MethodPlan, NavMethodPlan
from simview.eval.pool import QueryPool
from simview.eval.scoring import ModelRun, PoolRanking
from simview.memory.store import Memory
from simview.nav.figures import navigation_section
from simview.nav.goal import goal_context
from simview.observe.freespace import FreeSpace
from simview.observe.table import read_observations

log = logging.getLogger(__name__)

__all__ = ["home_figures", "nav_figures"]


def home_figures(
    home: HomeSource,
    report_dir: Path,
    obs_dir: Path,
    pool: QueryPool,
    draw: np.ndarray,
    run_plans: Sequence[MethodPlan],
    models: Mapping[str, Sequence[ModelRun]],
    cfg: EvalConfig,
    *,
    first: bool,
) -> dict[str, dict[str, str]]:
    """The map of every home; neighbours and PCA figures of the ``first`` home.

    Args:
        home: the home.
        report_dir: the report directory (figures go to ``figures/``, paths relative to it).
        obs_dir: the home's observation directory.
        pool: its query pool.
        draw: pool rows of trial 0 (the queries shown are drawn from them).
        run_plans: the methods run.
        models: method key → its models on this home (run 0 first).
        cfg: the figure queries and the query seed.
        first: whether this is the first home.

    Returns:
        figure name → ``{"path", "caption"}``.
    """
    fig_dir = report_dir / "figures"
    out: dict[str, dict[str, str]] = {}
    keys = [p.key for p in run_plans if p.key in models]
    if not keys:
        return out
    labels = {p.key: p.label for p in run_plans}
    main = next((k for k in keys if k.startswith("simview-")), keys[0])
    mem0 = models[main][0].memory
    rk0 = models[main][0].ranking
    # queries to show: one per instance, seeded, from trial 0's draw
    rng = np.random.default_rng(cfg.queries.seed)
    inst = rng.permutation(np.unique(pool.instance_id[draw]))[: cfg.figure_queries]
    shown = [int(rng.choice(draw[pool.instance_id[draw] == i])) for i in inst]

    def cap(q: int) -> str:
        return f"{pool.category[q]} {pool.instance_id[q]}"

    if first:
        rows = []
        for q in shown:
            for k in keys:
                rk = models[k][0].ranking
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
                "path": str(p.relative_to(report_dir)),
                "caption": f"{home.name}: top-3 retrieved instances (each shown by its "
                "best-matching stored view) for a few queries; green = the query's instance, "
                "red = a wrong one (cf. SimView Fig. 6). Fine-tuned rows use the run-0 model.",
            }
        pca = _pca_panels(models, keys, labels, pool)
        if pca is not None:
            cat, panels = pca
            p = F.pca_figure(panels, fig_dir / "pca.png", title=f"{home.name}: {cat}")
            out["pca"] = {
                "path": str(p.relative_to(report_dir)),
                "caption": f"{home.name}: observation features of every {cat} instance on their "
                "first three principal components, coloured by instance, pretrained vs "
                "fine-tuned (cf. SimView Fig. 7).",
            }
    # map
    try:
        mp = _map_figure(
            home, fig_dir / f"map-{safe_name(home.name)}.png", obs_dir, pool, shown, mem0, rk0
        )
        out[f"map-{home.name}"] = {
            "path": str(mp[0].relative_to(report_dir)),
            "caption": f"{home.name}: free space (light), exploration points (blue), instances "
            f"(squares, by category); for {len(shown)} queries, the camera (triangle), an arrow to "
            f"the instance {labels[main]} retrieved (green right, red wrong; dotted: the true "
            f"instance) and its navigation goal (star). {mp[1]}",
        }
    except SimViewError as e:
        log.warning("map of %s skipped: %s", home.name, e)
    return out


def _pca_panels(
    models: Mapping[str, Sequence[ModelRun]],
    keys: Sequence[str],
    labels: Mapping[str, str],
    pool: QueryPool,
) -> tuple[str, dict[str, tuple[np.ndarray, np.ndarray]]] | None:
    """Features of the most frequent goal category, pretrained vs fine-tuned (Fig. 7)."""
    pre = next((k for k in keys if not k.startswith("simview-")), None)
    fin = next((k for k in keys if k.startswith("simview-")), None)
    use = [k for k in (pre, fin) if k is not None]
    if not use:
        return None
    mem = models[use[0]][0].memory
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
        m = models[k][0].memory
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
    home: HomeSource,
    path: Path,
    obs_dir: Path,
    pool: QueryPool,
    shown: list[int],
    memory: Memory,
    rk: PoolRanking,
) -> tuple[Path, str]:
    """Top-down map of one home with a few queries and what they retrieved; (path, note)."""
    free = extent = None
    if (obs_dir / "free_space.npy").is_file():
        fs = FreeSpace.load(obs_dir)
        rows, cols = np.asarray(fs.grid).shape
        extent = (
            fs.origin_x,
            fs.origin_x + cols * fs.cell,
            fs.origin_z,
            fs.origin_z + rows * fs.cell,
        )
        free = np.asarray(fs.grid, bool)
    pts = _exploration_points(obs_dir)
    inst = [
        (i, rec.category, rec.centroid[0], rec.centroid[2])
        for i, rec in sorted(memory.instances.items())
        if rec.centroid is not None and rec.category not in ("wall", "floor", "ceiling", "door")
    ]
    cen = {i: (x, z) for i, _, x, z in inst}
    note = ""
    goal_fn = None
    ctx, why = goal_context(memory)
    if ctx is not None:

        def goal_fn(iid: int) -> tuple[float, float] | None:
            g = ctx.goal(iid)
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
        path, free=free, extent=extent, instances=inst, points_xz=pts, queries=qs, title=home.name
    )
    return p, note


def nav_figures(
    home: HomeSource,
    report_dir: Path,
    n_plans: Sequence[NavMethodPlan],
    nav_runs: Mapping[str, Path],
    cfg: NavSettings,
) -> dict[str, dict[str, str]]:
    """Top-down maps of a sample of each method's successes and failures on one home.

    Args:
        home: the home.
        report_dir: the report directory (figures go to ``figures/nav/``).
        n_plans: the navigation methods.
        nav_runs: navigation method key → its run directory on this home.
        cfg: maps per method (``figures``) and their seed.
    """
    out: dict[str, dict[str, str]] = {}
    if cfg.figures <= 0:
        return out
    fig_dir = report_dir / "figures"
    for nm in n_plans:
        sec = navigation_section(
            [nav_runs[nm.key]],
            fig_dir / "nav" / safe_name(home.name) / safe_name(nm.key),
            n_success=cfg.figures,
            n_failure=cfg.figures,
            seed=cfg.seed,
        )
        for path, cap in sec.figures:
            tail = cap.split(", ", 1)[1] if ", " in cap else cap
            out[f"nav-{home.name}-{nm.key}-{path.stem}"] = {
                "path": str(path.relative_to(report_dir)),
                "caption": f"{nm.label}, {tail}. Top-down map: free space (light), true goal "
                "region (green cells), true instance (green box), retrieved instance (red box "
                "when wrong), start (triangle), path (orange), stop (star).",
            }
    return out


def _exploration_points(obs_dir: Path) -> np.ndarray:
    """(N, 2) distinct exploration points (x, z) of an observation directory.

    The figures' only read of ``observations.parquet``.
    """
    tab = read_observations(obs_dir, columns=["point_id", "pos_x", "pos_z"])
    xz = np.stack(
        [np.asarray(tab.values("pos_x"), float), np.asarray(tab.values("pos_z"), float)], 1
    )
    return np.unique(
        xz.round(3),
        axis=0,
    )
