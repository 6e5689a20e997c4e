"""Report tables of the query conditions and the open set (``results["query_conditions"]``).

Rows are plain tuples ``(key, title, header, rows, note)``; :mod:`simview.eval.report` wraps
them in its ``Table``. Rendered from the results dictionary only (:mod:`simview.eval.conditions`
writes it).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["CONDITION_TITLES", "condition_tables"]

#: Column titles of the conditions.
CONDITION_TITLES = {
    "rendered-crop": "rendered crop (paper)",
    "rendered-whole": "rendered whole image",
    "phone-crop": "phone crop",
    "phone-whole": "phone whole photo",
}

_Row = tuple[str, ...]
_Raw = tuple[str, str, _Row, tuple[_Row, ...], str]


def _f(v: Any, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{float(v):.{digits}f}"


def _ms(d: dict[str, Any] | None) -> str:
    if not d or d.get("mean") is None or math.isnan(float(d["mean"])):
        return "—"
    return f"{float(d['mean']):.3f} ± {float(d['std']):.3f}"


def condition_tables(results: dict[str, Any]) -> list[_Raw]:
    """The conditions table (mAP, average and per home) and the open-set table; [] when absent."""
    qc = results.get("query_conditions")
    if not qc or not qc.get("methods"):
        return []
    conds = list(qc["conditions"])
    st = qc["settings"]
    head = ("Method", *(CONDITION_TITLES.get(c, c) for c in conds))
    avg_rows = tuple(
        (m["method"], *(_f(m["average"][c]["map"]) for c in conds)) for m in qc["methods"]
    )
    home_rows = tuple(
        (f"{m['method']} · {h}", *(_f(v["conditions"][c]["map"]) for c in conds))
        for m in qc["methods"]
        for h, v in m["homes"].items()
    )
    note = (
        f"mAP on one seeded subset of each home's pool ({st['per_instance']} queries per goal "
        f"instance, seed {st['seed']}); a SimView row uses its run-0 model. Whole image: no "
        "mask; each instance scored by its best of the candidate regions (docs/queries.md). "
        "Phone: the phone camera model applied to the same rendered goal images "
        f"(seed {st['phone']['seed']})."
    )
    out: list[_Raw] = [
        (
            "conditions",
            "Query conditions — mAP, average over homes",
            head,
            avg_rows,
            note,
        ),
        ("conditions_homes", "Query conditions — mAP per home", head, home_rows, ""),
    ]
    open_rows = []
    for m in qc["methods"]:
        for c, s in m.get("open_set", {}).items():
            open_rows.append(
                (
                    m["method"],
                    CONDITION_TITLES.get(c, c),
                    _ms(s["auroc"]),
                    _ms(s["precision"]),
                    _ms(s["recall"]),
                    _ms(s["found_right"]),
                    _ms(s["threshold"]),
                )
            )
    if open_rows:
        out.append(
            (
                "open_set",
                "Not in this home — open-set detection (found = confidence ≥ the operating point)",
                ("Method", "query", "AUROC", "precision", "recall", "found & right", "threshold"),
                tuple(open_rows),
                f"{st['trials']} trials per home; each removes {st['removed_share']:.0%} of the "
                f"goal instances from the memory and mixes in {st['other_per_home']} queries of "
                "each other home. Positive = the object is in the memory. Calibrated from the "
                "memory's own held-out views (held-out-blocks/1, docs/queries.md), operating "
                "point confidence 0.5; 'found & right' = share of positives found with the "
                "right top-1. Mean ± std over trials of the mean over homes.",
            )
        )
    return out
