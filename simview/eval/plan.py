"""The rows of an evaluation: methods, verification rows and navigation methods.

This module must import without torch: :mod:`simview.models` (which imports torch) is reached
in :func:`_models` only, on use. Encoder specs are parsed by
:meth:`simview.models.EncoderSpec.parse` and architectures and weight files come from the
registry (:func:`simview.models.encoder_arch`, :func:`simview.models.weights_file`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import cast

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


def _models() -> ModuleType:
    """:mod:`simview.models`, imported on use: it imports torch, and planning must not."""
    import simview.models as models

    return models


def checkpoint_of(spec: str) -> Path | None:
    """The checkpoint of a ``simview:PATH`` spec (absolute), None for a registry key."""
    return cast(Path | None, _models().EncoderSpec.parse(spec).checkpoint)


def checkpoint_spec(ckpt: Path) -> str:
    """The encoder spec of a fine-tuned checkpoint."""
    models = _models()
    return str(models.EncoderSpec.parse(f"{models.SIMVIEW_PREFIX}{ckpt}"))


def weights_file(name: str) -> tuple[Path | None, str]:
    """A registered encoder's weights: (the file found or None, the expected file name)."""
    models = _models()
    return models.weights_file(name), models.ENCODERS.get(name).weights.filename


def _arch_of(name: str) -> str:
    """The architecture of a registered encoder, from the registry (no network is built)."""
    return str(_models().encoder_arch(name))


def plan_methods(cfg: EvalConfig) -> list[MethodPlan]:
    """The rows of the methods table: pretrained encoders, then SimView per backbone.

    Every listed encoder gets a row; one whose weights file is missing says which file.

    Raises:
        SimViewError: an unknown encoder name, or a backbone that is not a registry key.
    """
    known = _models().encoder_names()
    names = list(cfg.encoders) if cfg.encoders is not None else known
    plans: list[MethodPlan] = []
    present: list[str] = []
    for name in names:
        parsed = _models().EncoderSpec.parse(name) if name.startswith("simview:") else None
        if parsed is not None and parsed.checkpoint is not None:
            ok = parsed.checkpoint.is_file()
            plans.append(
                MethodPlan(
                    key=parsed.safe_key,
                    label=f"fine-tuned checkpoint {parsed.checkpoint.name}",
                    arch="",
                    spec=str(parsed),
                    kind="checkpoint",
                    status="ok" if ok else "missing",
                    note="" if ok else f"checkpoint missing: {parsed.checkpoint}",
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
