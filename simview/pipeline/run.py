"""``simview pipeline``: explore, register, fine-tune and re-register a home as one run.

Stages and what each leaves in ``DIR`` (docs/pipeline.md):

1. **explore + register** (streamed): :func:`simview.observe.explore.explore` renders; each
   crop that :class:`~simview.observe.prune.Pruner` keeps goes to a
   :class:`~simview.pipeline.stream.StreamEmbedder` thread while the renderers go on. Leaves
   ``explore/`` (the observation directory, every crop), ``trunk/`` (the frozen part's output of
   every kept crop) and ``memory/`` (the pretrained memory of the kept crops, queryable now).
2. **fine-tune**: :func:`simview.train.fit.finetune` on ``explore/`` into ``finetune/``
   (checkpoint every epoch; ``simview.pt`` at the end).
3. **re-register**: the fine-tuned encoder's tail on ``trunk/`` (no decoding, no frozen
   layers) into ``simview-memory/``.

``timings.json`` is rewritten after each stage. Every stage's output is written atomically and
checked before the next starts, so running the same command again after a kill resumes: done
stages are skipped, fine-tuning continues from its last epoch, and a stage killed half-way is
redone from its start.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from simview import validate
from simview.errors import SimViewError
from simview.io import output_lock, prepare_out_dir, write_json
from simview.memory.encoding import build_encoder, signature_of
from simview.memory.files import load_memory_dir
from simview.memory.store import Memory
from simview.models import load_finetuned, ort
from simview.observe.explore import ExploreConfig, explore
from simview.observe.prune import PruneConfig, Pruner
from simview.observe.table import ObservationRecord
from simview.pipeline.stream import StreamEmbedder
from simview.pipeline.trunk import (
    TRUNK_DTYPES,
    TrunkInfo,
    TrunkWriter,
    frozen_sha256,
    read_trunk,
)
from simview.scene.types import Scene
from simview.train.config import FinetuneConfig
from simview.train.fit import finetune
from simview.train.presets import get_preset

log = logging.getLogger(__name__)

#: Trunk rows per forward pass of the tail when re-registering: the stored parts (a
#: registration batch each) are joined up to this many (on two threads 1.03 ms a row at 128
#: against 1.18 at 32; 2-core AMD EPYC, 2026-12-18).
TAIL_BATCH = 128

PIPELINE_JSON = "pipeline.json"
TIMINGS_JSON = "timings.json"


@dataclass(frozen=True)
class PipelineConfig:
    """Everything a pipeline run does.

    Attributes:
        explore: exploration settings (the CLI's default: the demo's; ``--paper``: the paper's).
        finetune: fine-tuning settings; its ``encoder`` is also the pretrained memory's encoder.
        prune: near-duplicate thresholds, or None to embed every crop.
        batch_size: crops per forward pass while registering.
        queue_size: crops waiting for the embedder at most.
        threads_during: torch threads of the embedder while exploration renders.
        trunk_dtype: ``float16`` or ``float32`` trunk outputs.
        render_nice: nice value added to the render workers, so the embedding (and the
            exploring main thread) win a contested core; scheduling only, not part of the
            settings a resumed run must match.
    """

    explore: ExploreConfig = field(default_factory=ExploreConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    prune: PruneConfig | None = field(default_factory=PruneConfig)
    batch_size: int = 32
    queue_size: int = 512
    threads_during: int = 1
    trunk_dtype: str = "float16"
    render_nice: int = 10

    def __post_init__(self) -> None:
        """Refuse settings the trunk reuse cannot serve, with one line."""
        if not get_preset(self.finetune.preset).partial:
            raise SimViewError(
                f"simview pipeline re-registers on the frozen layers' stored outputs, so the "
                f"fine-tuning preset must freeze them (b or d), not {self.finetune.preset!r}"
            )
        if self.trunk_dtype not in TRUNK_DTYPES:
            raise SimViewError(f"trunk dtype must be one of {', '.join(TRUNK_DTYPES)}")
        validate.integer(self.batch_size, "--batch-size", min_value=1)
        validate.integer(self.queue_size, "queue size", min_value=1)
        validate.integer(self.threads_during, "embedding threads", min_value=1)
        validate.integer(self.render_nice, "render workers' nice value", min_value=0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (what a resumed run must agree with)."""
        return json.loads(
            json.dumps(
                {
                    "explore": self.explore.key(),
                    "finetune": self.finetune.to_dict() | {"progress": None},
                    "prune": None if self.prune is None else asdict(self.prune),
                    "batch_size": self.batch_size,
                    "trunk_dtype": self.trunk_dtype,
                }
            )
        )


@dataclass(frozen=True)
class PipelineResult:
    """What a run left: the two memories and its timings.

    Attributes:
        out: the run directory.
        memory: the pretrained memory directory.
        simview_memory: the fine-tuned memory directory.
        timings: the ``timings.json`` document.
    """

    out: Path
    memory: Path
    simview_memory: Path
    timings: dict[str, Any]


# ---------------------------------------------------------------------------- stage 1


@dataclass(frozen=True)
class StreamResult:
    """Stage 1's numbers.

    Attributes:
        crops: crops explored.
        embedded: crops embedded (kept by the pruner).
        seconds_rendered: from start until the render workers had rendered the last frame.
        seconds_explore: from start until the exploration had taken every frame's rows.
        seconds: from start until the pretrained memory was saved.
        trunk_bytes: bytes of trunk outputs stored.
    """

    crops: int
    embedded: int
    seconds_rendered: float
    seconds_explore: float
    seconds: float
    trunk_bytes: int


def stream_register(
    scene: Scene,
    out: Path,
    cfg: PipelineConfig,
    *,
    scene_dir: Path | None = None,
    progress: bool = False,
) -> StreamResult:
    """Stage 1: explore into ``out/explore`` while embedding into ``out/memory`` + ``out/trunk``.

    Raises:
        SimViewError: as :func:`~simview.observe.explore.explore` and memory saving do.
    """
    t0 = time.perf_counter()
    spec = cfg.finetune.encoder
    encoder = build_encoder(spec, weights=cfg.finetune.weights)
    point = cfg.finetune.freeze_until or encoder.default_freeze
    frozen, _ = encoder.split(point)
    trunk = TrunkWriter(
        out / "trunk",
        dtype=cfg.trunk_dtype,
        freeze_until=point,
        encoder=spec,
        frozen_sha=frozen_sha256(frozen),
    )
    emb = StreamEmbedder(
        encoder,
        point,
        trunk,
        batch_size=cfg.batch_size,
        queue_size=cfg.queue_size,
        threads_during=cfg.threads_during,
        threads_after=max(1, torch.get_num_threads()),
    )
    pruner = Pruner(cfg.prune) if cfg.prune is not None else None
    count = 0

    def on_frame(where: Path, recs: list[ObservationRecord], crops: list[np.ndarray]) -> None:
        nonlocal count
        for r, pixels in zip(recs, crops, strict=True):
            if pruner is None or pruner.offer(r):
                emb.put(count, pixels)
            count += 1

    try:
        res = explore(
            scene,
            out / "explore",
            cfg.explore,
            scene_dir=scene_dir,
            overwrite=True,
            progress=progress,
            on_frame=on_frame,
            on_rendered=emb.exploration_done,
            worker_nice=cfg.render_nice,
        )
        t_explore = time.perf_counter() - t0
        emb.exploration_done()
        ids, feats = emb.close()
        info = trunk.finish()
    except BaseException:
        emb.close_quietly()
        trunk.abort()
        raise
    mem = Memory.from_vectors(
        res.out_dir,
        signature_of(encoder),
        feats,
        obs_ids=ids,
        encoder_spec=spec,
        weights=cfg.finetune.weights,
        precision="fp32",
    )
    mem.save(out / "memory")
    rendered = (emb.rendered_at or t0 + t_explore) - t0
    return StreamResult(
        res.crops, len(ids), rendered, t_explore, time.perf_counter() - t0, info.nbytes()
    )


# ---------------------------------------------------------------------------- stage 3


def tail_features(encoder: Any, info: TrunkInfo) -> tuple[np.ndarray, np.ndarray]:
    """Run the trained tail of ``encoder`` on a trunk store.

    Args:
        encoder: the fine-tuned ``Encoder``; its frozen part must be the trunk's.
        info: the trunk store.

    Returns:
        (obs_ids (M,), L2-normalised features (M, dim) float32), trunk order.

    Raises:
        SimViewError: the encoder's frozen part differs from the one the trunk was made with.
    """
    frozen, tail = encoder.eval().to(memory_format=torch.channels_last).split(info.freeze_until)
    if frozen_sha256(frozen) != info.frozen_sha256:
        raise SimViewError(
            f"{encoder.name}: its layers up to {info.freeze_until} differ from those that made "
            f"{info.path}; re-register it from the crops (simview register --encoder ...)"
        )
    ids: list[np.ndarray] = []
    feats: list[np.ndarray] = []
    run = ort.inference(tail)  # ONNX Runtime when installed (simview.models.ort)
    waiting: list[tuple[np.ndarray, np.ndarray]] = []

    def flush() -> None:
        # a copy in float32: the parts are mapped read-only
        x = torch.from_numpy(np.concatenate([np.asarray(p, np.float32) for _, p in waiting]))
        f = run(x.contiguous(memory_format=torch.channels_last)).float()
        feats.append((f / f.norm(dim=1, keepdim=True).clamp_min(1e-12)).numpy())
        ids.extend(pid for pid, _ in waiting)
        waiting.clear()

    with torch.inference_mode():
        for pid, part in info.iter_parts():
            waiting.append((pid, part))
            if sum(len(p) for p, _ in waiting) >= TAIL_BATCH:
                flush()
        if waiting:
            flush()
    return np.concatenate(ids), np.concatenate(feats)


def tail_register(out: Path, checkpoint: Path) -> Memory:
    """Stage 3: the fine-tuned memory of the kept crops from ``out/trunk``."""
    enc = load_finetuned(checkpoint)
    info = read_trunk(out / "trunk")
    ids, feats = tail_features(enc, info)
    return Memory.from_vectors(
        out / "explore",
        signature_of(enc),
        feats,
        obs_ids=ids,
        encoder_spec=f"simview:{checkpoint.resolve()}",
        precision="fp32",
    )


# ---------------------------------------------------------------------------- the run


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """Keys (``section.key`` one level down) whose values differ between two settings dicts."""
    out = []
    for k in sorted(set(a) | set(b)):
        x, y = a.get(k), b.get(k)
        if isinstance(x, dict) and isinstance(y, dict):
            out += [f"{k}.{j}" for j in sorted(set(x) | set(y)) if x.get(j) != y.get(j)]
        elif x != y:
            out.append(k)
    return out


def _done_memory(path: Path) -> bool:
    try:
        load_memory_dir(path, mmap=True)
    except SimViewError:
        return False
    return True


def run_pipeline(
    scene: Scene,
    out: Path | str,
    cfg: PipelineConfig,
    *,
    scene_dir: Path | None = None,
    progress: bool = False,
) -> PipelineResult:
    """Run (or resume) every stage into ``out``; see the module docstring.

    Raises:
        SimViewError: ``out`` holds a run of another configuration, or a stage's error.
    """
    out = prepare_out_dir(out, reuse=True, what="pipeline directory").resolve()
    with output_lock(out / "pipeline", "pipeline directory"):
        return _run_locked(scene, out, cfg, scene_dir, progress)


def _run_locked(
    scene: Scene, out: Path, cfg: PipelineConfig, scene_dir: Path | None, progress: bool
) -> PipelineResult:
    conf = cfg.to_dict()
    pj = out / PIPELINE_JSON
    if pj.is_file():
        old = json.loads(pj.read_text())
        if old != conf:
            diff = _differences(old, conf)
            raise SimViewError(
                f"{out} holds a pipeline run of other settings ({PIPELINE_JSON}: "
                f"{', '.join(diff)}); rerun with the same options or choose a new --out"
            )
    elif any(p.name != ".pipeline.lock" and not p.name.startswith(".") for p in out.iterdir()):
        raise SimViewError(f"{out} is not empty and holds no pipeline run; choose a new --out")
    else:
        write_json(pj, conf)
    tj = out / TIMINGS_JSON
    timings: dict[str, Any] = json.loads(tj.read_text()) if tj.is_file() else {"stages": {}}
    stages: dict[str, Any] = timings["stages"]
    t0 = time.perf_counter()
    resumed = bool(stages)

    def save(name: str, rec: dict[str, Any]) -> None:
        stages[name] = {**rec, "resumed_run": resumed}
        spent = sum(float(s["seconds"]) for s in stages.values())
        timings["seconds_total"] = round(spent, 3)
        write_json(tj, timings)

    # 1. explore + register
    if not (_done_memory(out / "memory") and (out / "trunk" / "trunk.json").is_file()):
        s = stream_register(scene, out, cfg, scene_dir=scene_dir, progress=progress)
        timings["to_memory"] = round(s.seconds, 3)
        save(
            "explore_register",
            {
                "seconds": round(s.seconds, 3),
                "seconds_rendered": round(s.seconds_rendered, 3),
                "seconds_explore": round(s.seconds_explore, 3),
                "seconds_drain": round(s.seconds - s.seconds_explore, 3),
                "crops": s.crops,
                "embedded": s.embedded,
                "pruned": s.crops - s.embedded,
                "trunk_bytes": s.trunk_bytes,
            },
        )
    # 2. fine-tune
    run_dir = out / "finetune"
    ckpt = run_dir / "simview.pt"
    # (a stage whose output is complete but whose timing was not written is run again; for
    # these two that is cheap: a finished fine-tuning only re-exports)
    if not (ckpt.is_file() and (run_dir / "summary.json").is_file() and "finetune" in stages):
        t = time.perf_counter()
        ckpt = finetune(out / "explore", cfg.finetune, run_dir, resume=True)
        summ = json.loads((run_dir / "summary.json").read_text())
        save(
            "finetune",
            {
                "seconds": round(time.perf_counter() - t, 3),
                "bank_seconds": summ["bank_seconds"],
                "crops": summ["crops"],
                "epochs": cfg.finetune.epochs,
            },
        )
    # 3. re-register on the trunk
    sm = out / "simview-memory"
    if not (_done_memory(sm) and "reregister" in stages):
        t = time.perf_counter()
        mem = tail_register(out, ckpt)
        mem.save(sm)
        save("reregister", {"seconds": round(time.perf_counter() - t, 3), "vectors": len(mem)})
        timings["to_simview_memory"] = round(sum(float(stages[k]["seconds"]) for k in stages), 3)
        write_json(tj, timings)
    log.info("pipeline %s done in %.1f s (this call)", out, time.perf_counter() - t0)
    return PipelineResult(out, out / "memory", sm, timings)
