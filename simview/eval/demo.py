"""``simview demo`` (``make demo``): the main job on the embedded default world.

Generates the default procedural homes (seeds 0, 1, 2), then runs :func:`simview.eval.run.evaluate`
with :func:`~simview.eval.config.demo_config` (explore, query pool, register with
``effnet-lite0``, fine-tune SimView preset b, 10 trials, ARI, figures, report). Sized to finish
within 40 minutes on a 2-core CPU; ``timings.json`` records every stage against its budget.
Re-running on the same directory reuses every stage that is up to date.

``simview demo --navigate`` adds InstanceImageNav episodes and navigation (SR, SPL) for the
pretrained and SimView memories (about 50 s per home on the 2-core machine, so not in the default
40-minute demo); ``--verify`` adds the keypoint-verification rows and SimView + verification
navigation (tens of minutes: seconds per query on a CPU). Both reuse the demo's cached stages, so
they can be run after a plain demo on the same directory.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from simview import __version__
from simview.errors import SimViewError
from simview.eval.cache import Progress, Timings, is_fresh, stage_key, write_stamp
from simview.eval.config import EvalConfig, demo_config
from simview.eval.run import EvalOutcome, HomeRunner, evaluate
from simview.io import atomic_write
from simview.scene.assets.library import default_furniture
from simview.scene.generate import generate_home
from simview.scene.hm3d_io import write_scene
from simview.scene.home_config import HomeConfig

if TYPE_CHECKING:
    from simview.eval.built import BuiltMapSettings

__all__ = ["DEMO_MARKER", "DEMO_SEEDS", "generate_homes", "run_demo"]

#: Seeds of the demo's homes.
DEMO_SEEDS = (0, 1, 2)
#: Seeds of the demo whose homes have two storeys (real homes have several floors).
DEMO_TWO_STOREYS = (2,)
#: File that marks a directory as a demo's own output (so a re-run may reuse it).
DEMO_MARKER = "demo.json"


def _scene_files(d: Path) -> list[Path]:
    return sorted(p for p in d.glob("*") if p.is_file() and not p.name.startswith("."))


def generate_homes(
    out: Path,
    seeds: Sequence[int],
    timings: Timings,
    progress: Progress | None = None,
    *,
    furniture: str = "procedural",
    two_storeys: Sequence[int] = (),
) -> list[Path]:
    """Generate (or reuse) one home per seed under ``out/homes/home-<seed>``.

    Args:
        out: the demo directory.
        seeds: home seeds.
        timings: the timer the generation is added to.
        progress: called with one line per home.
        furniture: ``"sh3d"`` (Sweet Home 3D models) or ``"procedural"``.
        two_storeys: seeds whose homes get a second storey.

    Returns:
        The scene directories, in seed order.
    """
    say = progress or (lambda s: None)
    dirs = []
    for seed in seeds:
        d = out / "homes" / f"home-{seed}"
        stamp = out / "homes" / f"home-{seed}.stamp.json"
        home_cfg = HomeConfig(furniture=furniture, storeys=2 if seed in two_storeys else 1)
        what = {"seed": seed, "furniture": furniture, "storeys": home_cfg.storeys}
        key = stage_key({**what, "simview": __version__})
        t0 = time.perf_counter()
        if is_fresh(stamp, key, [d]) and any(d.glob("*.semantic.txt")):
            timings.add(d.name, "generate", time.perf_counter() - t0, True)
            say(f"[{d.name}] generate: reusing {d}")
        else:
            say(f"[{d.name}] generate (seed {seed}, {furniture}, {home_cfg.storeys} storey(s)) ...")
            scene = generate_home(seed, home_cfg)
            write_scene(scene, d)
            dt = time.perf_counter() - t0
            write_stamp(stamp, key, {**what, "files": [p.name for p in _scene_files(d)]}, dt)
            timings.add(d.name, "generate", dt, False)
            say(f"[{d.name}] generate: {dt:.1f} s")
        dirs.append(d)
    return dirs


def run_demo(
    out_dir: Path,
    *,
    seeds: Sequence[int] = DEMO_SEEDS,
    furniture: str | None = None,
    two_storeys: Sequence[int] = DEMO_TWO_STOREYS,
    cfg: EvalConfig | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
    runner: HomeRunner | None = None,
    built_map: BuiltMapSettings | None = None,
) -> EvalOutcome:
    """Generate the default homes and evaluate them; write the report into ``out_dir``.

    Args:
        out_dir: demo directory (``homes/``, ``work/``, ``report.html``, ``results.json``, …).
            An existing directory is reused when it is an earlier demo's (``demo.json``);
            any other non-empty directory is refused unless ``overwrite``.
        seeds: home seeds.
        furniture: ``"sh3d"`` or ``"procedural"``; None: sh3d when the library is there
            (``simview assets fetch``), else procedural with a one-line warning.
        two_storeys: seeds whose homes have two storeys.
        cfg: evaluation settings (default :func:`demo_config`).
        overwrite: allow a non-empty directory that is not a demo's.
        progress: called with one line per stage.
        runner: how the homes are evaluated (default: here, one after the other).
        built_map: also build each home's map from its frames and score it (``--map built``).

    Raises:
        SimViewError: a directory in the way, or a stage's own error.
    """
    out = Path(out_dir).expanduser().resolve()
    if not seeds:
        raise SimViewError("the demo needs at least one home seed")
    if len(set(seeds)) != len(seeds):
        raise SimViewError(f"--seeds lists a seed twice: {list(seeds)}")
    ours = (out / DEMO_MARKER).is_file()
    if out.exists() and not out.is_dir():
        raise SimViewError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not (ours or overwrite):
        raise SimViewError(
            f"{out} exists and is not a demo directory; pass --overwrite or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    cfg = cfg or demo_config()
    furniture = furniture or default_furniture()
    marker: dict[str, Any] = {
        "seeds": list(seeds),
        "furniture": furniture,
        "two_storeys": list(two_storeys),
        "simview_version": __version__,
    }
    atomic_write(out / DEMO_MARKER, json.dumps(marker) + "\n")
    timings = Timings()
    homes = generate_homes(
        out, seeds, timings, progress, furniture=furniture, two_storeys=two_storeys
    )
    return evaluate(
        homes,
        out,
        cfg,
        overwrite=True,
        progress=progress,
        timings=timings,
        runner=runner,
        built_map=built_map,
        extra_settings={
            "demo_seeds": list(seeds),
            "demo_furniture": furniture,
            "demo_two_storeys": [s for s in seeds if s in two_storeys],
        },
    )
