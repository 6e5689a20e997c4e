"""Turn ``results.json`` into tables (Markdown, HTML) and a self-contained ``report.html``.

The report is rendered from the results dictionary only, so every number in ``tables.md`` and
``report.html`` is a number of ``results.json``. No torch.

``results.json`` (``format = "simview-results/1"``)::

    {"format", "created", "simview_version", "machine": {...}, "settings": {...},
     "protocol": [str], "differences_from_paper": [str], "homes": [name, ...],
     "methods": [{"method", "arch", "encoder",
                  "kind": "pretrained" | "checkpoint" | "simview" | "verify" | "keypoints",
                  "status": "ok" | "missing" | "skipped", "note",
                  "per_home": {home: STAT}, "average": STAT | null,
                  "latency_ms": {"per_home": {home: ms}, "mean": ms} | null,
                  # homes whose goals include identical objects (eval.twins), absent if none:
                  "identical_sets": {"goals": {home: n}, "per_home": {home: PARTS},
                                     "average": PARTS},
                  # verify / keypoints rows only (scored on the verification subset):
                  "subset": {"queries_per_instance", "seed", "n_queries": {home: n}},
                  "baseline": {"method", "per_home": {home: STAT}, "average": STAT},
                  "details": {home: {...}}}],
     "verification": {"top_n", "per_instance", "lambda", "cap", "features", ...} | absent,
     "navigation": {"per_instance", "seed", "episodes": {home: {"episodes", ...}},
                    "methods": [{"method", "navigation", "model",
                                 "per_home": {home: NAV}, "overall": NAV, "runs"}],
                    "definitions": {...}} | absent,
     "ari": {"split_seed", "rows": [{"model", "status", "note",
                                     "per_home": {home: {"train", "test"}},
                                     "average": {"train", "test"}}]} | null,
     "figures": {name: {"path", "caption"}}, "timings": {stage: seconds}}

    STAT = {"map" | "top1" | "top3" | "top5" | "same_category" | "other_category":
                {"mean", "std", "values": [one per trial]},
            "n_queries", "n_instances"}

    PARTS = {"twins" | "others" [| "twins_object" | "others_object"]: STAT}
      (each trial's queries whose goal is in an identical set, and the rest; *_object: the
      object-only ranking of a method that ranked with context features)

    NAV = {"episodes", "success", "spl", "final_distance", "retrieval_top1", "latency_ms"}

A STAT's ``average`` is computed per trial over the homes, then mean ± std over trials. A
verification row has one "trial" (its fixed subset): its cells show the value without ± and its
label is marked †. NAV's ``overall`` pools the episodes of every home.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from simview.eval.aggregate import fmt_mean_std
from simview.eval.report_conditions import condition_tables
from simview.eval.report_twins import identical_sets_table
from simview.io import atomic_write

__all__ = [
    "RESULTS_FORMAT",
    "Table",
    "built_map_table",
    "fmt_mean_std",
    "markdown_tables",
    "methods_table",
    "navigation_table",
    "read_results",
    "render_html",
    "segmentation_table",
    "tables",
    "verification_table",
    "write_report",
]

RESULTS_FORMAT = "simview-results/1"
#: Metric keys of a STAT record and their column titles.
METRICS = {
    "map": "mAP",
    "top1": "top-1",
    "top3": "top-3",
    "top5": "top-5",
    "same_category": "same category",
    "other_category": "other category",
}
DASH = "—"
#: Marks the rows scored on the verification subset.
SUBSET_MARK = " †"


def _fmt(value: float | None, digits: int = 3) -> str:
    if value is None or math.isnan(float(value)):
        return DASH
    return f"{float(value):.{digits}f}"


@dataclass(frozen=True)
class Table:
    """A rendered table: title, column headers, rows of cell strings, footnote."""

    key: str
    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""


def _method_label(m: dict[str, Any]) -> str:
    if m.get("status", "ok") != "ok":
        return f"{m['method']} ({m.get('note') or m['status']})"
    return str(m["method"]) + (SUBSET_MARK if m.get("subset") else "")


def _stat_cell(m: dict[str, Any], stat: dict[str, Any] | None, metric: str) -> str:
    """A STAT cell: ``mean ± std``, or the bare value for a subset (single-"trial") row."""
    ms = (stat or {}).get(metric)
    if m.get("subset"):
        return _fmt(None if not ms else ms.get("mean"))
    return fmt_mean_std(ms)


def _latency_cell(m: dict[str, Any], home: str | None = None) -> str:
    lat = m.get("latency_ms") or {}
    v = lat.get("mean") if home is None else (lat.get("per_home") or {}).get(home)
    return _fmt(v, 1) if m.get("status", "ok") == "ok" else DASH


def _per_instance(v: dict[str, Any]) -> str:
    k = v.get("queries_per_instance", "?")
    return f"{k} {'query' if k == 1 else 'queries'} per instance"


def _subset_note(results: dict[str, Any]) -> str:
    v = results.get("verification")
    if not v or not any(m.get("subset") for m in results["methods"]):
        return ""
    return (
        f" † scored on the verification subset ({_per_instance(v)}, one draw): a single "
        "value, not a mean over trials; the verification table "
        "compares it with the embedding-only score on the same queries."
    )


def methods_table(results: dict[str, Any], metric: str = "map") -> Table:
    """Table I layout: method, architecture, one column per home, average, latency."""
    homes = list(results["homes"])
    rows = []
    for m in results["methods"]:
        ok = m.get("status", "ok") == "ok"
        cells = [_stat_cell(m, m["per_home"].get(h), metric) if ok else DASH for h in homes]
        avg = _stat_cell(m, m.get("average"), metric) if ok else DASH
        rows.append((_method_label(m), str(m.get("arch", "")), *cells, avg, _latency_cell(m)))
    trials = results.get("settings", {}).get("trials", "?")
    return Table(
        key=f"methods_{metric}",
        title=f"Table I — {METRICS[metric]} per home (mean ± std over {trials} trials)",
        header=("Method", "Architecture", *homes, "Average", "ms/query"),
        rows=tuple(rows),
        note="A query scores 1 when its top-1 instance is its own; AP = mean over an "
        "instance's queries; mAP = mean over instances (SimView §IV-C). ms/query: mean over "
        "homes of the wall-clock per query (embedding + retrieval; + keypoint matching for "
        "verification rows) on this machine." + _subset_note(results),
    )


def verification_table(results: dict[str, Any], metric: str = "map") -> Table | None:
    """Verified (or keypoint) score beside the embedding-only score on the same queries."""
    rows_in = [m for m in results["methods"] if m.get("baseline") and m.get("status") == "ok"]
    if not rows_in:
        return None
    homes = list(results["homes"])
    header: list[str] = ["Method", "Compared with"]
    for h in homes:
        header += [h, f"{h} embedding"]
    header += ["Average", "Average embedding", "ms/query", "embedding ms/query"]
    lat = {m["method"]: m.get("latency_ms") for m in results["methods"]}
    rows = []
    for m in rows_in:
        b = m["baseline"]
        cells = [str(m["method"]), str(b["method"])]
        for h in homes:
            cells += [
                _fmt((m["per_home"].get(h) or {}).get(metric, {}).get("mean")),
                _fmt((b["per_home"].get(h) or {}).get(metric, {}).get("mean")),
            ]
        cells += [
            _fmt((m.get("average") or {}).get(metric, {}).get("mean")),
            _fmt((b.get("average") or {}).get(metric, {}).get("mean")),
            _fmt((m.get("latency_ms") or {}).get("mean"), 1),
            _fmt((lat.get(b["method"]) or {}).get("mean"), 1),
        ]
        rows.append(tuple(cells))
    v = results.get("verification") or {}
    n = {h: max(m["subset"]["n_queries"].get(h, 0) for m in rows_in) for h in homes}
    return Table(
        key=f"verification_{metric}",
        title=f"Keypoint verification — {METRICS[metric]} on the same queries ({_per_instance(v)})",
        header=tuple(header),
        rows=tuple(rows),
        note=f"Queries per home: {', '.join(f'{h} {n[h]}' for h in homes)} (seed "
        f"{v.get('seed', '?')}). '<h> embedding' = the compared model's max-cosine ranking on "
        f"the same queries. Verification: top {v.get('top_n', '?')} instances × "
        f"{v.get('per_instance', '?')} crops, {str(v.get('features', '?')).upper()} + LightGlue "
        f"+ RANSAC, score' = cos + {v.get('lambda', '?')}·min(inliers, {v.get('cap', '?')})/"
        f"{v.get('cap', '?')}. Latency counts the query's own keypoint work (stored-crop "
        "features are computed once per memory).",
    )


NAV_HEADER = (
    "Method",
    "Home",
    "Episodes",
    "SR",
    "SPL",
    "Final dist (m)",
    "Retrieval top-1",
    "ms/query",
)


def navigation_table(results: dict[str, Any]) -> Table | None:
    """SR, SPL and final distance per method and home (+ all homes pooled)."""
    nav = results.get("navigation")
    if not nav or not nav.get("methods"):
        return None
    rows = []
    for m in nav["methods"]:
        for home, s in [*m["per_home"].items(), ("all homes", m["overall"])]:
            rows.append(
                (
                    str(m["method"]),
                    home,
                    str(s.get("episodes", 0)),
                    _fmt(s.get("success")),
                    _fmt(s.get("spl")),
                    _fmt(s.get("final_distance"), 2),
                    _fmt(s.get("retrieval_top1")),
                    _fmt(s.get("latency_ms"), 1),
                )
            )
    d = nav.get("definitions") or {}
    return Table(
        key="navigation",
        title=f"Navigation — InstanceImageNav, {nav.get('per_instance', '?')} episodes per goal "
        "instance (SR, SPL)",
        header=NAV_HEADER,
        rows=tuple(rows),
        note=f"Success: {d.get('success', '?')}. SPL: {d.get('spl', '?')}. Final dist: "
        f"{d.get('final_distance', '?')}. 'all homes' pools the episodes. ms/query: "
        f"{d.get('latency_ms', '?')}.",
    )


def _average_table(
    results: dict[str, Any], key: str, title: str, metrics: Sequence[str], note: str
) -> Table:
    rows = []
    for m in results["methods"]:
        ok = m.get("status", "ok") == "ok"
        cells = [_stat_cell(m, m.get("average"), k) if ok else DASH for k in metrics]
        rows.append((_method_label(m), str(m.get("arch", "")), *cells))
    return Table(
        key=key,
        title=title,
        header=("Method", "Architecture", *(METRICS[k] for k in metrics)),
        rows=tuple(rows),
        note=note + _subset_note(results),
    )


def ari_table(results: dict[str, Any]) -> Table | None:
    """Appendix Table III: ARI of k-means (k = #instances) on train / test views, per home."""
    ari = results.get("ari")
    if not ari or not ari.get("rows"):
        return None
    homes = list(results["homes"])
    header: list[str] = ["Model"]
    for h in homes:
        header += [f"{h} train", f"{h} test"]
    header += ["Average train", "Average test"]
    rows = []
    for r in ari["rows"]:
        ok = r.get("status", "ok") == "ok"
        label = str(r["model"]) if ok else f"{r['model']} ({r.get('note') or r['status']})"
        cells: list[str] = [label]
        for h in homes:
            ph = r["per_home"].get(h, {}) if ok else {}
            cells += [_fmt(ph.get("train")), _fmt(ph.get("test"))]
        avg = r.get("average") or {} if ok else {}
        cells += [_fmt(avg.get("train")), _fmt(avg.get("test"))]
        rows.append(tuple(cells))
    return Table(
        key="ari",
        title="Table III — adjusted Rand index of k-means clusters (k = number of instances)",
        header=tuple(header),
        rows=tuple(rows),
        note=f"Each instance's observations split in half (seed {ari.get('split_seed')}); "
        "fine-tuned models are trained on the train half only; test = held-out views.",
    )


def built_map_table(results: dict[str, Any]) -> Table | None:
    """Each method's mAP, top-1 and navigation on the ground-truth and the built map (or None)."""
    bm = results.get("built_map")
    if not bm:
        return None
    gt_rows = {m["method"]: m for m in results["methods"] if m.get("status", "ok") == "ok"}
    gt_nav = {
        m["method"]: m.get("overall") or {}
        for m in (results.get("navigation") or {}).get("methods", [])
        if m.get("navigation", "embedding") == "embedding"
    }
    built_nav = {k: v.get("overall") or {} for k, v in (bm.get("navigation") or {}).items()}
    rows = []
    for r in bm["methods"]:
        gt = gt_rows.get(r["method"], {})
        for label, m, nav in (
            ("ground-truth map", gt, gt_nav.get(r["method"], {})),
            ("built map", r, built_nav.get(r["method"], {})),
        ):
            avg = m.get("average") if m else None
            rows.append(
                (
                    str(r["method"]),
                    label,
                    fmt_mean_std(avg["map"]) if avg else DASH,
                    fmt_mean_std(avg["top1"]) if avg else DASH,
                    _fmt(nav.get("success")) if nav else DASH,
                    _fmt(nav.get("spl")) if nav else DASH,
                )
            )
    return Table(
        key="built_map",
        title="Built map — retrieval and navigation on the map built from the robot's own "
        "RGB-D frames, beside the ground-truth map (average over homes)",
        header=("Method", "Map", "mAP", "top-1", "nav SR", "nav SPL"),
        rows=tuple(rows),
        note="Built map: TSDF fusion of the exploration's RGB-D frames, class-agnostic "
        "segmentation (docs/mapping.md); a query is right when its top-1 built instance is "
        "matched to the query's ground-truth instance. Same queries and trials as the "
        "ground-truth rows (mAP, top-1: mean ± std over trials). Navigation (with --navigate): "
        "the same episodes; on the built map the goal region of the retrieved built instance "
        "is computed on the built mesh, success on the true scene; episodes of all homes pooled.",
    )


def segmentation_table(results: dict[str, Any]) -> Table | None:
    """Segmentation quality of the built maps per home (None: no built map)."""
    bm = results.get("built_map")
    if not bm:
        return None
    rows = []
    for h in bm["homes"]:
        s = bm["segmentation"][h]
        mp = bm["maps"][h]
        cats = mp.get("instances_per_category") or {}
        rows.append(
            (
                h,
                str(cats.get("object", 0)),
                str(s["goal_instances"]),
                f"{s['mean_best_iou']:.3f}" if s["mean_best_iou"] is not None else DASH,
                str(s["over_segmented"]),
                str(s["under_segmented"]),
                str(s["missed"]),
                f"{mp['frames_fused']}/{mp['frames']}",
                f"{mp['fusion_frames_per_s']:.1f}",
                f"{mp['segment_seconds']:.0f}",
            )
        )
    return Table(
        key="built_map_segmentation",
        title="Built map — segmentation quality per home (goal instances)",
        header=("Home", "built objects", "goal instances", "mean best IoU", "over-seg.",
                "under-seg.", "missed", "frames fused", "fusion frames/s", "segment s"),
        rows=tuple(rows),
        note="Each built face takes the ground-truth instance of the nearest ground-truth "
        "surface point (within 6 cm). Best IoU over the built surface; over-segmented: more "
        "than one built object matched to the instance; under-segmented: the built instance "
        "holding most of it lies more than 25% on other instances; missed: no built instance "
        "matched to it.",
    )  # fmt: skip


def tables(results: dict[str, Any]) -> list[Table]:
    """Every table of the report, in order."""
    out = [
        methods_table(results, "map"),
        _average_table(
            results,
            "topk",
            "Top-k accuracy, average over homes (mean ± std over trials)",
            ("top1", "top3", "top5"),
            "Fraction of queries whose instance is among the first k retrieved instances.",
        ),
        _average_table(
            results,
            "errors",
            "Table II — where the top-1 answers go, average over homes",
            ("same_category", "other_category"),
            "Fraction of queries whose top-1 is another instance of the same category, "
            "or an instance of another category (the rest are correct).",
        ),
    ]
    tv = verification_table(results)
    if tv is not None:
        out.insert(1, tv)
    ti = identical_sets_table(results)
    if ti is not None:
        out.append(Table(*ti))
    t3 = ari_table(results)
    if t3 is not None:
        out.append(t3)
    tn = navigation_table(results)
    if tn is not None:
        out.append(tn)
    out.extend(Table(*t) for t in condition_tables(results))
    out += [t for t in (built_map_table(results), segmentation_table(results)) if t is not None]
    return out


def _md_escape(cell: str) -> str:
    return cell.replace("|", "\\|")


def markdown_tables(results: dict[str, Any]) -> str:
    """All tables as GitHub Markdown."""
    parts = []
    for t in tables(results):
        parts.append(f"### {t.title}\n")
        parts.append("| " + " | ".join(_md_escape(h) for h in t.header) + " |")
        parts.append("|" + "|".join("---" for _ in t.header) + "|")
        for row in t.rows:
            parts.append("| " + " | ".join(_md_escape(c) for c in row) + " |")
        if t.note:
            parts.append(f"\n{t.note}")
        parts.append("")
    return "\n".join(parts)


def _html_table(t: Table) -> str:
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>" for row in t.rows)
    note = f'<p class="note">{e(t.note)}</p>' if t.note else ""
    return (
        f'<h2>{e(t.title)}</h2><table id="{e(t.key)}"><thead><tr>{head}</tr></thead>'
        f"<tbody>{body}</tbody></table>{note}"
    )


_CSS = """
body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #bbb;padding:.25em .6em;text-align:right}
th:first-child,td:first-child,th:nth-child(2),td:nth-child(2){text-align:left}
th{background:#eee}.note{color:#555;font-size:.85em}
figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{color:#444;font-size:.9em}code{background:#f4f4f4;padding:0 .2em}
"""


def render_html(results: dict[str, Any], figure_dir: Path | None = None) -> str:
    """A self-contained HTML page: tables, settings, figures embedded as base64 PNG data URIs.

    Args:
        results: the results dictionary.
        figure_dir: directory that ``results["figures"][*]["path"]`` are relative to.

    Returns:
        The HTML text.
    """
    e = html.escape
    out = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>SimView evaluation</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>SimView evaluation report</h1>",
        f"<p>Created {e(str(results.get('created', '')))} with simview "
        f"{e(str(results.get('simview_version', '')))} on "
        f"{e(json.dumps(results.get('machine', {})))}.</p>",
        f"<p>Homes: {e(', '.join(results['homes']))}.</p>",
    ]
    for t in tables(results):
        out.append(_html_table(t))
    if results.get("protocol"):
        out.append("<h2>Protocol</h2><ul>")
        out += [f"<li>{e(p)}</li>" for p in results["protocol"]]
        out.append("</ul>")
    if results.get("differences_from_paper"):
        out.append("<h2>What differs from the paper's settings</h2><ul>")
        out += [f"<li>{e(p)}</li>" for p in results["differences_from_paper"]]
        out.append("</ul>")
    figs = results.get("figures") or {}
    if figs:
        out.append("<h2>Figures</h2>")
    for name, fig in figs.items():
        p = Path(fig["path"])
        if figure_dir is not None and not p.is_absolute():
            p = figure_dir / p
        if not p.is_file():
            out.append(f"<p>figure {e(name)} missing: {e(str(p))}</p>")
            continue
        data = base64.b64encode(p.read_bytes()).decode()
        out.append(
            f"<figure id='fig-{e(name)}'><img alt='{e(name)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{e(fig.get('caption', name))}</figcaption></figure>"
        )
    if results.get("credits"):
        out.append("<h2>Furniture models</h2>")
        for c in results["credits"]:
            lines = "\n".join(c["attribution"])
            out.append(f"<details><summary>{e(c['home'])}</summary><pre>{e(lines)}</pre></details>")
    out.append("<h2>Settings</h2><pre>")
    out.append(e(json.dumps(results.get("settings", {}), indent=2, sort_keys=True)))
    out.append("</pre>")
    if results.get("timings"):
        out.append("<h2>Stage timings (s)</h2><table><tbody>")
        out += [
            f"<tr><td>{e(k)}</td><td>{float(v):.1f}</td></tr>"
            for k, v in results["timings"].items()
        ]
        out.append("</tbody></table>")
    out.append("</body></html>")
    return "\n".join(out)


def write_report(results: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """Write ``results.json``, ``tables.md`` and ``report.html`` into ``out_dir`` (atomically).

    Figure paths in ``results["figures"]`` are relative to ``out_dir``.

    Returns:
        name → path of each file written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = dict(results)
    results.setdefault("format", RESULTS_FORMAT)
    paths = {
        "results": atomic_write(
            out_dir / "results.json", json.dumps(results, indent=2, allow_nan=True) + "\n"
        ),
        "tables": atomic_write(out_dir / "tables.md", markdown_tables(results)),
        "report": atomic_write(out_dir / "report.html", render_html(results, out_dir)),
    }
    return paths


def read_results(path: Path) -> dict[str, Any]:
    """Load a ``results.json`` (the file or its directory)."""
    p = Path(path)
    if p.is_dir():
        p = p / "results.json"
    data: dict[str, Any] = json.loads(p.read_text())
    if data.get("format") != RESULTS_FORMAT:
        raise ValueError(f"{p}: not a {RESULTS_FORMAT} file (format={data.get('format')!r})")
    return data
