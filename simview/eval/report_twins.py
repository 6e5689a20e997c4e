"""The report's Table II on identical objects (``results["methods"][i]["identical_sets"]``).

Twins are the goals that share their category and furniture models with another instance of
their home (:func:`simview.eval.twins.identical_sets`); the table shows, per method, the
same-category share and mAP of the twins' queries and of the others. Rows are plain tuples
``(key, title, header, rows, note)``; :mod:`simview.eval.report` wraps them in its ``Table``.
"""

from __future__ import annotations

from typing import Any

from simview.eval.aggregate import fmt_mean_std

__all__ = ["identical_sets_table"]

_Row = tuple[str, ...]
_Raw = tuple[str, str, _Row, tuple[_Row, ...], str]


def identical_sets_table(results: dict[str, Any]) -> _Raw | None:
    """Table II on identical objects: twins' and others' same-category share and mAP.

    One row per method with ``identical_sets`` (and a row of its object-only ranking first when
    it ranked with context features); the average over the homes whose goals include
    identical objects. None when no method has them (procedural homes, no scenes).
    """
    rows = []
    goals: dict[str, int] = {}
    for m in results["methods"]:
        same = m.get("identical_sets")
        if m.get("status", "ok") != "ok" or not same:
            continue
        goals.update(same.get("goals") or {})
        avg = same.get("average") or {}
        kinds = [("_object", " — object only"), ("", " — object + context")]
        if "twins_object" not in avg:
            kinds = [("", "")]
        for suffix, what in kinds:
            tw, ot = avg.get("twins" + suffix), avg.get("others" + suffix)
            cells = [
                fmt_mean_std((tw or {}).get("same_category")),
                fmt_mean_std((tw or {}).get("map")),
                fmt_mean_std((ot or {}).get("same_category")),
                fmt_mean_std((ot or {}).get("map")),
            ]
            rows.append((str(m["method"]) + what, str(m.get("arch", "")), *cells))
    if not rows:
        return None
    homes = ", ".join(f"{h} {n}" for h, n in goals.items())
    return (
        "identical_sets",
        "Table II on identical objects — goals with an identical twin in the home, and the "
        "others (average over the homes that have them)",
        ("Method", "Architecture", "twins: same category", "twins: mAP", "others: same category",
         "others: mAP"),
        tuple(rows),
        "Twins: queries whose goal shares its category and furniture models with another "
        "instance of the home (a dining chair of a set, one of a pair of nightstands; "
        f"goal instances in such sets: {homes}). Same category: the top-1 is another instance of "
        "the goal's category (Table II). Each trial's draw is split by its goals; mAP over each "
        "part's instances. docs/context.md tells twins apart by their surroundings.",
    )  # fmt: skip
