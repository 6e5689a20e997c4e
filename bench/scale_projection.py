"""The projection of docs/scale.md: the paper's nine-home evaluation and a 1,000-home fleet.

Stage rates are measured on this project's machine (2-core AMD EPYC, idle; docs/benchmarks.md,
sections named beside each constant) and scaled linearly in what each stage is proportional to.
``--timings`` takes a demo's ``timings.json`` for the fleet at the demo's settings (default: the
2026-12-15 idle demo's stage totals over its three homes).

Usage: ``python bench/scale_projection.py [--timings DEMO/timings.json] [--nodes 9 32 126]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

# --- measured rates (docs/benchmarks.md) ---
EXPLORE_PAPER_S = 331.0  # Exploration: home:0 at 0.30 m, 12 headings, 640x480, idle
CROPS = 19_545  # Exploration: crops of that run
QUERY_S_PER_RENDER = 627.0 / (3 * 480)  # The demo: query pool 627 s, 3 homes × 480 renders
GOALS = 16  # Exploration: goal instances of home:0
NAIVE_S_PER_CROP_EPOCH = 22.26 / 742  # Fine-tuning: naive blocks5.2, 742 crops
CACHED_SPEEDUP = 3.59  # Fine-tuning: cached vs naive per epoch
BANK_S_PER_CROP = 65.0 / 742  # Fine-tuning: bank of 8 views, 742 crops
EMBED_PER_S = 18.2  # Embedding: whole pipeline from PNG files, 2 threads
DEMO_STAGES = {  # The demo, 2026-12-15 idle (sh3d), totals over 3 homes
    "explore": 108.0, "register": 141.0, "finetune": 465.0, "register-simview": 143.0,
}  # fmt: skip
DEMO_HOMES = 3

# --- the paper's protocol (simview.eval.config.paper_config) ---
POOL, TRIALS, EPOCHS, ARI_PRESETS = 100, 10, 100, 4


def paper_home() -> dict[str, float]:
    """Seconds per stage of one home at paper settings on one machine."""
    run = CROPS * EPOCHS * NAIVE_S_PER_CROP_EPOCH
    embed = CROPS / EMBED_PER_S
    memories = 1 + TRIALS + ARI_PRESETS
    return {
        "explore": EXPLORE_PAPER_S,
        "queries": GOALS * POOL * QUERY_S_PER_RENDER,
        "finetune": TRIALS * run + ARI_PRESETS * run / 2,
        "register": memories * embed,
        "query features": (1 + TRIALS) * GOALS * POOL / EMBED_PER_S,
        "_one_run": run,
        "_one_register": embed + GOALS * POOL / EMBED_PER_S,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timings", type=Path, default=None, help="a demo's timings.json")
    ap.add_argument("--nodes", type=int, nargs="+", default=[9, 32, 126])
    args = ap.parse_args()
    h = paper_home()
    total = sum(v for k, v in h.items() if not k.startswith("_"))
    print("| stage, one home at paper settings | seconds |\n|---|---:|")
    for k, v in h.items():
        if not k.startswith("_"):
            print(f"| {k} | {v:,.0f} |")
    print(f"| **total** | **{total:,.0f}** ({total / 86400:.1f} days) |\n")
    nine = 9 * total
    path = h["explore"] + h["queries"] + h["_one_run"] + h["_one_register"]
    print(f"nine homes, one machine: {nine:,.0f} s = {nine / 86400:.0f} days")
    print(f"critical path of a home (explore, queries, one fine-tune, its register): {path:,.0f} s"
          f" = {path / 3600:.1f} h")  # fmt: skip
    for m in args.nodes:
        t = max(nine / m, path)
        print(f"  {m} nodes: {t:,.0f} s = {t / 3600:.1f} h = {t / 86400:.2f} days")
    stages = DEMO_STAGES
    homes = DEMO_HOMES
    if args.timings is not None:
        doc = json.loads(args.timings.read_text())
        stages = {k: doc["per_stage_s"].get(k, 0.0) for k in DEMO_STAGES}
        homes = len({r["home"] for r in doc["stages"]})
    per = sum(stages.values()) / homes
    print(f"\nfleet, demo settings: {per:,.0f} s per home (explore, register, fine-tune, register)")
    for m in (1, 100, 1000):
        t = max(1000 * per / m, per)
        print(f"  1,000 homes on {m} nodes: {t:,.0f} s = {t / 3600:.1f} h")
    paper = h["explore"] + h["_one_run"] + 2 * CROPS / EMBED_PER_S
    cached = (
        h["explore"] + h["_one_run"] / CACHED_SPEEDUP + CROPS * BANK_S_PER_CROP
        + 2 * CROPS / EMBED_PER_S
    )  # fmt: skip
    print(f"fleet, paper settings, one naive fine-tune: {paper:,.0f} s = {paper / 3600:.1f} h per"
          f" home; cached: {cached / 3600:.1f} h")  # fmt: skip
    for m in (1, 100, 1000):
        t = max(1000 * paper / m, paper)
        print(f"  1,000 homes on {m} nodes: {t / 86400:.1f} days")


if __name__ == "__main__":
    main()
