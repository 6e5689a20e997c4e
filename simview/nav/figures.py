"""Navigation figures and the report section (matplotlib Agg, PNG).

:func:`episode_map` draws one episode top-down: free space, the true goal region (green cells),
the true instance's footprint (green box), the retrieved instance's footprint (red box when it is
another instance), the start (blue triangle with its heading), the path (orange) and the stop /
goal (star). :func:`navigation_section` returns the navigation table rows of one or more runs and
such maps for a sample of successes and failures, for the evaluation report to embed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.errors import SimViewError
from simview.nav.navigate import read_run
from simview.observe.freespace import FreeSpace


def _plt() -> Any:
    # matplotlib is slow to import and needs its backend chosen first: only when drawing.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _box(ax: Any, ins: dict[str, Any] | None, colour: str, label: str) -> None:
    if ins is None:
        return
    from matplotlib.patches import Rectangle

    lo, hi = ins["bounds_min"], ins["bounds_max"]
    ax.add_patch(
        Rectangle(
            (lo[0], lo[2]),
            hi[0] - lo[0],
            hi[2] - lo[2],
            fill=False,
            edgecolor=colour,
            linewidth=1.8,
            label=label,
        )
    )


def episode_map(record: dict[str, Any], ep_dir: Path, path: Path, *, dpi: int = 110) -> Path:
    """Top-down map of one navigated episode.

    Args:
        record: one line of a run's ``episodes.jsonl``.
        ep_dir: the episode directory it came from (free space of the record's floor, regions,
            instance bounds).
        path: PNG to write.
        dpi: resolution.

    Returns:
        ``path``.
    """
    plt = _plt()
    fs = FreeSpace.load(ep_dir, floor=int(record.get("floor", 0)))  # the episode's floor
    doc = json.loads((Path(ep_dir) / "episodes.json").read_text())
    inst = {int(i["id"]): i for i in doc.get("instances", [])}
    rows, cols = fs.shape
    extent = (fs.origin_x, fs.origin_x + cols * fs.cell, fs.origin_z + rows * fs.cell, fs.origin_z)
    fig, ax = plt.subplots(figsize=(5.2, 5.2 * rows / max(cols, 1) + 0.6))
    ax.imshow(np.where(fs.grid, 0.96, 0.45), cmap="gray", vmin=0, vmax=1, extent=extent)
    tid = int(record["goal_instance_id"])
    with np.load(Path(ep_dir) / "regions.npz") as z:
        reg = np.asarray(z[str(tid)]) if str(tid) in z.files else np.zeros((0, 2), int)
    if len(reg):
        x, zz = fs.cell_to_world(reg[:, 0], reg[:, 1])
        ax.scatter(x, zz, s=2, c="#8fd18f", marker="s", linewidths=0, label="true goal region")
    _box(ax, inst.get(tid), "#1a9a1a", f"true {record['goal_category']} #{tid}")
    rid = int(record["retrieved_instance_id"])
    if rid != tid and rid in inst:
        _box(ax, inst.get(rid), "#d62728", f"retrieved {inst[rid]['category']} #{rid}")
    p = np.asarray(record["path"], float).reshape(-1, 2)
    if len(p) > 1:
        ax.plot(p[:, 0], p[:, 1], "-", color="#ff7f0e", linewidth=1.8, label="path")
    sx, _, sz = record["start_position"]
    ax.plot([sx], [sz], marker="^", color="#1f77b4", markersize=9, linestyle="", label="start")
    fx, _, fz = record["final_position"]
    ax.plot(
        [fx], [fz], marker="*", color="#9467bd", markersize=13, linestyle="", label="goal / stop"
    )
    ok = "success" if record["success"] else "failure"
    ax.set_title(
        f"{record['home']} ep {record['episode_id']} ({record['method']}): {ok}, "
        f"SPL {record['spl']:.2f}, d={record['final_distance']:.2f} m",
        fontsize=8,
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.legend(fontsize=6, loc="best", framealpha=0.8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=dpi)
    plt.close(fig)
    tmp.replace(path)
    return path


@dataclass(frozen=True)
class NavSection:
    """What the report embeds for navigation.

    Attributes:
        header: column names of the navigation table.
        rows: one row per (method, home) plus one "all homes" row per method, as strings.
        results: (method label, home or "all") → the numbers behind each row.
        figures: (PNG path, caption) for the sampled episode maps.
    """

    header: tuple[str, ...]
    rows: list[tuple[str, ...]]
    results: dict[tuple[str, str], dict[str, Any]]
    figures: list[tuple[Path, str]]


HEADER = ("method", "encoder", "home", "episodes", "SR", "SPL", "final dist (m)", "latency (ms)")


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def navigation_section(
    run_dirs: Sequence[Path],
    fig_dir: Path,
    *,
    n_success: int = 2,
    n_failure: int = 2,
    seed: int = 0,
) -> NavSection:
    """Table rows and episode maps of navigation runs, for the report.

    Args:
        run_dirs: ``simview navigate`` run directories (one per method).
        fig_dir: where the episode maps are written (``nav_<run>_ep<home>_<id>.png``).
        n_success: successful episodes drawn per run.
        n_failure: failed episodes drawn per run.
        seed: seed of the sample.

    Returns:
        :class:`NavSection`.

    Raises:
        SimViewError: a run directory without results.
    """
    rows: list[tuple[str, ...]] = []
    results: dict[tuple[str, str], dict[str, Any]] = {}
    figures: list[tuple[Path, str]] = []
    for k, rd in enumerate(run_dirs):
        res, recs = read_run(Path(rd))
        label = str(res["method"])
        enc = ",".join(res.get("encoder", []))
        for home, s in list(res["homes"].items()) + [("all", res["overall"])]:
            results[(f"{label} [{enc}]", home)] = s
            rows.append(
                (
                    label,
                    enc,
                    home,
                    str(s.get("episodes", 0)),
                    _fmt(s.get("success")),
                    _fmt(s.get("spl")),
                    _fmt(s.get("final_distance"), 2),
                    _fmt(s.get("latency_ms"), 1),
                )
            )
        rng = np.random.default_rng([seed, k])
        ep_dirs = {h: Path(v["episodes_dir"]) for h, v in res["homes"].items()}
        for want, n in ((True, n_success), (False, n_failure)):
            pool = [r for r in recs if bool(r["success"]) == want]
            if not pool or n <= 0:
                continue
            for j in sorted(rng.choice(len(pool), size=min(n, len(pool)), replace=False).tolist()):
                r = pool[j]
                name = f"nav_{k}_{label.replace('+', '_')}_{r['home']}_ep{r['episode_id']}.png"
                p = episode_map(r, ep_dirs[r["home"]], Path(fig_dir) / name)
                cap = (
                    f"{label} ({enc}), {r['home']} episode {r['episode_id']}: "
                    f"{'success' if want else 'failure'}; goal {r['goal_category']} "
                    f"#{r['goal_instance_id']}, retrieved #{r['retrieved_instance_id']}, "
                    f"path {r['path_m']:.1f} m vs shortest {r['shortest_m']:.1f} m"
                )
                figures.append((p, cap))
    if not rows:
        raise SimViewError("no navigation run given")
    return NavSection(HEADER, rows, results, figures)
