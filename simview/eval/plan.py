"""The rows of an evaluation: methods, verification rows and navigation methods.

This module must import without torch: the encoder registry (which imports torch) is reached
in :func:`_registry` only, on use. :func:`_registry`, :func:`checkpoint_of` and
:func:`checkpoint_spec` are the only places the evaluation reads the registry or parses a
``simview:PATH`` spec.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from simview.errors import SimViewError
from simview.eval.cache import safe_name
from simview.eval.config import KEYPOINT_LABEL, EvalConfig

log = logging.getLogger(__name__)

__all__ = [
    "MethodPlan",
    "NavMethodPlan",
    "VerifyRowPlan",
    "checkpoint_of",
    "checkpoint_spec",
    "plan_methods",
    "plan_nav_methods",
    "plan_verify_rows",
    "weights_file",
]

#: Prefix of an encoder spec that names a fine-tuned checkpoint (``simview:PATH``); the same
#: as :data:`simview.models.registry.SIMVIEW_PREFIX`, repeated so that planning needs no torch
#: (tests/eval/test_plan.py checks that they agree).
SIMVIEW_PREFIX = "simview:"


@dataclass(frozen=True)
class MethodPlan:
    """One row of the methods table.

    Attributes:
        key: unique id (used in directory names).
        label: the row's method name.
        arch: architecture name.
        spec: encoder spec (pretrained / checkpoint) or backbone spec (simview).
        kind: ``"pretrained"``, ``"checkpoint"`` (a given ``simview:PATH``) or ``"simview"``.
        status: ``"ok"`` (run), ``"missing"`` (weights missing) or ``"skipped"`` (not run).
        note: why a row is not run (names the missing file).
    """

    key: str
    label: str
    arch: str
    spec: str
    kind: str
    status: str
    note: str = ""


def _registry() -> tuple[ModuleType, ModuleType]:
    """The encoder registry and the weights finder (import torch, so reached on use only)."""
    from simview.models import registry, weights

    return registry, weights


def checkpoint_of(spec: str) -> Path | None:
    """The checkpoint of a ``simview:PATH`` spec (``~`` expanded), None for a registry key."""
    if not spec.startswith(SIMVIEW_PREFIX):
        return None
    return Path(spec[len(SIMVIEW_PREFIX) :]).expanduser()


def checkpoint_spec(ckpt: Path) -> str:
    """The encoder spec of a fine-tuned checkpoint."""
    return f"{SIMVIEW_PREFIX}{ckpt}"


def weights_file(name: str) -> tuple[Path | None, str]:
    """A registered encoder's weights: (the file found or None, the expected file name)."""
    registry, weights = _registry()
    spec = registry.ENCODERS.get(name).weights
    return weights.find_weights(spec), spec.filename


#: Architectures of the registered encoders, so that a row whose weights are missing can name
#: its architecture without building the network (building the large ones takes seconds).
_KNOWN_ARCH = {
    "effnet-lite0": "EfficientNet-Lite0",
    "simsiam-rn50": "ResNet50",
    "simclr-rn50": "ResNet50",
    "dinov2-vitb14": "ViT-B/14",
    "clip-rn50": "CLIP-ModifiedResNet50",
    "clip-vitb16": "CLIP-ViT-B/16",
}


def _arch_of(name: str) -> str:
    if name in _KNOWN_ARCH:
        return _KNOWN_ARCH[name]
    try:
        from simview.models import build_encoder  # torch, as _registry

        return str(build_encoder(name, load=False).arch)
    except Exception as e:  # architecture lookup is cosmetic; never fail the run on it
        log.debug("arch of %s unknown: %s", name, e)
        return ""


def plan_methods(cfg: EvalConfig) -> list[MethodPlan]:
    """The rows of the methods table: pretrained encoders, then SimView per backbone.

    Every listed encoder gets a row; one whose weights file is missing says which file.

    Raises:
        SimViewError: an unknown encoder name, or a backbone that is not a registry key.
    """
    known = _registry()[0].encoder_names()
    names = list(cfg.encoders) if cfg.encoders is not None else known
    plans: list[MethodPlan] = []
    present: list[str] = []
    for name in names:
        path = checkpoint_of(name)
        if path is not None:
            ok = path.is_file()
            plans.append(
                MethodPlan(
                    key=f"ckpt-{safe_name(path.stem)}",
                    label=f"fine-tuned checkpoint {path.name}",
                    arch="",
                    spec=checkpoint_spec(path.resolve()),
                    kind="checkpoint",
                    status="ok" if ok else "missing",
                    note="" if ok else f"checkpoint missing: {path}",
                )
            )
            continue
        if name not in known:
            raise SimViewError(
                f"unknown encoder {name!r} in --encoders; choose from "
                f"{', '.join(known)} or simview:PATH"
            )
        found, filename = weights_file(name)
        arch = _arch_of(name)
        if found is None:
            status, note = "missing", f"weights missing: {filename}"
        elif cfg.run_encoders is not None and name not in cfg.run_encoders:
            status, note = "skipped", f"not run here; `simview evaluate --encoders {name}`"
        else:
            status, note = "ok", ""
            present.append(name)
        plans.append(
            MethodPlan(safe_name(name), f"{name} (pretrained)", arch, name, "pretrained", status,
                       note)
        )  # fmt: skip
    preset = cfg.finetune.preset
    if preset:
        backbones = list(cfg.finetune.backbones) if cfg.finetune.backbones is not None else present
        for b in backbones:
            if b not in known:
                raise SimViewError(f"unknown backbone {b!r}; choose from {', '.join(known)}")
            found, filename = weights_file(b)
            plans.append(
                MethodPlan(
                    key=f"simview-{safe_name(b)}-{preset}",
                    label=f"SimView ({b}, preset {preset})",
                    arch=_arch_of(b),
                    spec=b,
                    kind="simview",
                    status="ok" if found is not None else "missing",
                    note="" if found is not None else f"weights missing: {filename}",
                )
            )
    return plans


@dataclass(frozen=True)
class VerifyRowPlan:
    """A verification row of the methods table.

    Attributes:
        key: unique id (``<model key>+verify`` or ``keypoints``).
        label: the row's method name.
        arch: architecture name.
        spec: encoder spec of the verified model ("" for the keypoint baseline).
        kind: ``"verify"`` or ``"keypoints"``.
        base_key: the model whose embedding-only numbers on the same subset go beside it (and,
            for ``"verify"``, whose ranking is re-ranked).
    """

    key: str
    label: str
    arch: str
    spec: str
    kind: str
    base_key: str


def plan_verify_rows(cfg: EvalConfig, run_plans: Sequence[MethodPlan]) -> list[VerifyRowPlan]:
    """Rows added by ``--verify``: pretrained / SimView models + verification, keypoints only."""
    if not cfg.verify.enabled:
        return []
    sim = [p for p in run_plans if p.kind == "simview"]
    pre = [p for p in run_plans if p.kind != "simview"]
    rows = []
    feats = f"{cfg.verify.features.upper()} + LightGlue"
    for kind, group in (("pretrained", pre), ("simview", sim)):
        if kind in cfg.verify.rows:
            rows += [
                VerifyRowPlan(
                    f"{p.key}+verify",
                    f"{p.label} + verification",
                    f"{p.arch} + {feats}",
                    p.spec,
                    "verify",
                    p.key,
                )  # fmt: skip
                for p in group
            ]
    if "keypoints" in cfg.verify.rows and (sim or pre):
        rows.append(VerifyRowPlan("keypoints", KEYPOINT_LABEL, feats, "", "keypoints",
                                  (sim or pre)[0].key))  # fmt: skip
    return rows


@dataclass(frozen=True)
class NavMethodPlan:
    """A method of the navigation table.

    Attributes:
        key: run directory name under ``work/<home>/nav/``.
        label: the row's method name (as in the methods table).
        plan_key: the model whose memory is navigated with.
        verify: re-rank by keypoint verification.
    """

    key: str
    label: str
    plan_key: str
    verify: bool


def plan_nav_methods(cfg: EvalConfig, run_plans: Sequence[MethodPlan]) -> list[NavMethodPlan]:
    """Navigation methods: every pretrained and SimView model; SimView + verification too."""
    if not cfg.nav.enabled:
        return []
    out = [NavMethodPlan(p.key, p.label, p.key, False) for p in run_plans if p.kind != "simview"]
    sim = [p for p in run_plans if p.kind == "simview"]
    out += [NavMethodPlan(p.key, p.label, p.key, False) for p in sim]
    if cfg.verify.enabled:
        out += [
            NavMethodPlan(f"{p.key}+verify", f"{p.label} + verification", p.key, True) for p in sim
        ]
    return out
