"""The report's figures as PNG files (matplotlib, Agg back end). No torch.

- :func:`neighbours_figure` — top-3 retrieved instances of a few queries per method, wrong
  instances framed red, right ones green (SimView Fig. 6).
- :func:`pca_figure` — features of one category projected on their first three principal
  components, coloured by instance, one panel per model (SimView Fig. 7).
- :func:`home_map_figure` — top-down map of a home: free space, exploration points, instance
  positions, and for a few queries the retrieved instance and its navigation goal.

Each function takes plain records and arrays, writes one PNG atomically and returns its path.
Map coordinates: world x to the right, world z downwards (the free-space grid's rows are z).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from simview.images import open_rgb
from simview.io import atomic_path

__all__ = [
    "MapQuery",
    "NeighbourRow",
    "home_map_figure",
    "neighbours_figure",
    "pca3",
    "pca_figure",
]

_RED = "#d62728"
_GREEN = "#2ca02c"


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path, dpi: int) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        _plt().close(fig)
    return path


def _load_rgb(path: str | Path | None, size: int = 128) -> np.ndarray:
    """An image as (size, size, 3) uint8; a grey tile when the file is missing."""
    from PIL import Image

    if path is None or not Path(path).is_file():
        return np.full((size, size, 3), 128, np.uint8)
    im = Image.fromarray(open_rgb(Path(path), what="figure image"))
    im.thumbnail((size, size))
    canvas = Image.new("RGB", (size, size))
    canvas.paste(im, ((size - im.width) // 2, (size - im.height) // 2))
    return np.asarray(canvas)


@dataclass(frozen=True)
class NeighbourRow:
    """One row of the neighbours figure: a query and one method's top retrieved instances.

    Attributes:
        method: method label shown at the left.
        query_image: path of the query crop.
        query_label: caption of the query (e.g. ``"chair 12"``).
        neighbours: per rank, (crop path of the best-matching stored view, caption, correct).
    """

    method: str
    query_image: str
    query_label: str
    neighbours: tuple[tuple[str, str, bool], ...]


def neighbours_figure(rows: Sequence[NeighbourRow], path: Path, *, top: int = 3) -> Path:
    """Query | top-``top`` retrieved instances per row; wrong ones framed red (SimView Fig. 6).

    Args:
        rows: one :class:`NeighbourRow` per (query, method).
        path: output PNG.
        top: neighbours shown per row.

    Returns:
        ``path``.
    """
    if not rows:
        raise ValueError("neighbours_figure needs at least one row")
    plt = _plt()
    n = len(rows)
    fig, axes = plt.subplots(n, top + 1, figsize=(1.9 * (top + 1), 2.0 * n), squeeze=False)
    for r, row in enumerate(rows):
        ax = axes[r, 0]
        ax.imshow(_load_rgb(row.query_image))
        ax.set_title(f"query: {row.query_label}", fontsize=7)
        ax.set_ylabel(row.method, fontsize=7, rotation=0, ha="right", va="center")
        ax.set_xticks([])
        ax.set_yticks([])
        for c in range(top):
            ax = axes[r, c + 1]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(row.neighbours):
                ax.axis("off")
                continue
            crop, label, ok = row.neighbours[c]
            ax.imshow(_load_rgb(crop))
            ax.set_title(f"#{c + 1} {label}", fontsize=7, color=_GREEN if ok else _RED)
            for side in ax.spines.values():
                side.set_edgecolor(_GREEN if ok else _RED)
                side.set_linewidth(4)
    fig.tight_layout()
    return _save(fig, path, dpi=90)


def pca3(features: np.ndarray) -> np.ndarray:
    """Project features on their first three principal components.

    Args:
        features: (N, d) float.

    Returns:
        (N, 3) float64 scores (fewer columns are zero-padded when rank < 3).
    """
    x = np.asarray(features, np.float64)
    if x.ndim != 2 or len(x) == 0:
        raise ValueError(f"features must be (N, d) with N > 0, got {x.shape}")
    x = x - x.mean(axis=0, keepdims=True)
    u, s, _ = np.linalg.svd(x, full_matrices=False)
    scores = u[:, :3] * s[:3]
    if scores.shape[1] < 3:
        scores = np.pad(scores, ((0, 0), (0, 3 - scores.shape[1])))
    return scores


def pca_figure(
    panels: Mapping[str, tuple[np.ndarray, np.ndarray]], path: Path, *, title: str = ""
) -> Path:
    """3D PCA scatter of features coloured by instance, one panel per model (SimView Fig. 7).

    Args:
        panels: panel title → (features (N, d), instance ids (N,)).
        path: output PNG.
        title: figure title (e.g. the category).

    Returns:
        ``path``.
    """
    if not panels:
        raise ValueError("pca_figure needs at least one panel")
    plt = _plt()
    fig = plt.figure(figsize=(4.2 * len(panels), 4.2))
    all_ids = sorted({int(i) for _, ids in panels.values() for i in np.unique(ids)})
    n_col = 10 if len(all_ids) <= 10 else 20
    cmap = plt.get_cmap(f"tab{n_col}")
    colour = {iid: cmap(k % n_col) for k, iid in enumerate(all_ids)}
    for p, (name, (feats, ids)) in enumerate(panels.items()):
        ax = fig.add_subplot(1, len(panels), p + 1, projection="3d")
        z = pca3(feats)
        ids = np.asarray(ids)
        for iid in np.unique(ids):
            m = ids == iid
            ax.scatter(z[m, 0], z[m, 1], z[m, 2], s=6, color=colour[int(iid)], label=str(iid))
        ax.set_title(name, fontsize=9)
        ax.set_xticklabels([])
        ax.set_yticklabels([])
        ax.set_zticklabels([])  # type: ignore[attr-defined]
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, title="instance", fontsize=6, loc="center right", markerscale=2)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi=90)


@dataclass(frozen=True)
class MapQuery:
    """One query drawn on the map.

    Attributes:
        camera_xz: (x, z) of the query camera in metres.
        true_xz: (x, z) of the instance the query shows.
        retrieved_xz: (x, z) of the retrieved instance.
        goal_xz: (x, z) navigation goal for the retrieved instance, or None when none was found.
        correct: whether the retrieved instance is the query's.
        label: short caption.
    """

    camera_xz: tuple[float, float]
    true_xz: tuple[float, float]
    retrieved_xz: tuple[float, float]
    goal_xz: tuple[float, float] | None
    correct: bool
    label: str


def home_map_figure(
    path: Path,
    *,
    free: np.ndarray | None,
    extent: tuple[float, float, float, float] | None,
    instances: Sequence[tuple[int, str, float, float]],
    points_xz: np.ndarray,
    queries: Sequence[MapQuery] = (),
    title: str = "",
) -> Path:
    """Top-down map of a home with instances, exploration points and retrieved goals.

    Args:
        path: output PNG.
        free: (rows = z, cols = x) bool free-space grid, or None.
        extent: (x_min, x_max, z_min, z_max) in metres covered by ``free``.
        instances: (id, category, x, z) per instance to mark.
        points_xz: (P, 2) exploration points (x, z).
        queries: queries to draw: camera → retrieved instance (green if right, red if wrong),
            with the navigation goal as a star.
        title: figure title.

    Returns:
        ``path``.
    """
    plt = _plt()
    if extent is not None:
        aspect = (extent[3] - extent[2]) / max(extent[1] - extent[0], 1e-6)
    else:
        pts0 = np.asarray(points_xz, np.float64).reshape(-1, 2)
        span = np.ptp(pts0, axis=0) if len(pts0) else np.ones(2)
        aspect = float(span[1] / max(span[0], 1e-6))
    fig, ax = plt.subplots(figsize=(8.5, float(np.clip(6.0 * aspect, 2.5, 9.0)) + 0.8))
    if free is not None and extent is not None:
        ax.imshow(
            np.asarray(free, bool),
            extent=(extent[0], extent[1], extent[3], extent[2]),
            origin="upper",
            cmap="Greys_r",
            vmin=-1.5,
            vmax=1,
            interpolation="nearest",
        )
    pts = np.asarray(points_xz, np.float64).reshape(-1, 2)
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], s=3, c="#1f77b4", label="exploration points", zorder=2)
    cats = sorted({c for _, c, _, _ in instances})
    n_col = 10 if len(cats) <= 10 else 20
    cmap = plt.get_cmap(f"tab{n_col}")
    for k, cat in enumerate(cats):
        sel = [(i, x, z) for i, c, x, z in instances if c == cat]
        ax.scatter(
            [x for _, x, _ in sel],
            [z for _, _, z in sel],
            s=30,
            marker="s",
            color=cmap(k % n_col),
            edgecolors="k",
            linewidths=0.5,
            label=cat,
            zorder=3,
        )
        for iid, x, z in sel:
            ax.annotate(str(iid), (x, z), fontsize=6, xytext=(3, 3), textcoords="offset points")
    for q in queries:
        col = _GREEN if q.correct else _RED
        ax.plot(*q.camera_xz, marker="^", color=col, markersize=6, zorder=4)
        ax.annotate(
            "",
            xy=q.retrieved_xz,
            xytext=q.camera_xz,
            arrowprops={"arrowstyle": "->", "color": col, "lw": 1.2},
            zorder=4,
        )
        if not q.correct:
            ax.plot(
                [q.camera_xz[0], q.true_xz[0]],
                [q.camera_xz[1], q.true_xz[1]],
                ls=":",
                color="k",
                lw=0.8,
                zorder=4,
            )
        if q.goal_xz is not None:
            ax.plot(*q.goal_xz, marker="*", color=col, markersize=11, mec="k", mew=0.5, zorder=5)
            ax.plot(
                [q.goal_xz[0], q.retrieved_xz[0]],
                [q.goal_xz[1], q.retrieved_xz[1]],
                color=col,
                lw=0.6,
                zorder=4,
            )
        ax.annotate(
            q.label, q.camera_xz, fontsize=6, color=col, xytext=(3, -8), textcoords="offset points"
        )
    if queries:
        ax.plot([], [], marker="^", ls="", color="k", label="query camera (→ retrieved)")
        ax.plot([], [], marker="*", ls="", color="k", label="navigation goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path, dpi=90)
