"""``simview:PATH``: reading SimView fine-tuned checkpoints (docs/contracts.md).

The file is a ``torch.save`` dict with ``format="simview-finetune/1"`` (:data:`FINETUNE_FORMAT`,
written by :func:`simview.train.fit.finetune`), ``base`` (a registry key), ``encoder`` (the
Encoder state dict) and the heads; it is read with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from simview.errors import SimViewError
from simview.models.base import Encoder
from simview.models.registry import ENCODERS
from simview.models.spec import SIMVIEW_PREFIX
from simview.models.weights import load_exact, sha256_file

#: The ``format`` of a fine-tuned checkpoint.
FINETUNE_FORMAT = "simview-finetune/1"

#: Entries of a checkpoint kept in ``Encoder.extras``.
FINETUNE_EXTRAS = (
    "projector",
    "predictor",
    "classifier",
    "instance_ids",
    "config",
    "epoch",
    "base",
    "base_weights_sha256",
)


def read_finetuned(path: Path | str) -> tuple[Path, Mapping[str, Any]]:
    """Read and check a fine-tuned checkpoint, without building its encoder.

    Args:
        path: the checkpoint (``~`` expanded).

    Returns:
        (absolute path, the checkpoint dict); its ``base`` is a registered encoder key.

    Raises:
        SimViewError: missing file, wrong format, missing entries, unknown base.
    """
    path = Path(path).expanduser()
    if not path.is_file():
        raise SimViewError(f"fine-tuned checkpoint not found: {path}")
    path = path.resolve()
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001
        raise SimViewError(f"cannot read fine-tuned checkpoint {path}: {e}") from None
    if not isinstance(obj, Mapping) or "format" not in obj:
        raise SimViewError(f"{path} is not a SimView fine-tuned checkpoint (no 'format' key)")
    fmt = str(obj["format"])
    if fmt != FINETUNE_FORMAT:
        raise SimViewError(
            f"{path} has format {fmt!r}; this simview reads {FINETUNE_FORMAT!r} "
            "(re-export it with a matching simview version)"
        )
    for key in ("base", "encoder"):
        if key not in obj:
            raise SimViewError(f"{path} lacks the {key!r} entry of a {FINETUNE_FORMAT} checkpoint")
    base = str(obj["base"])
    if base.startswith(SIMVIEW_PREFIX) or base not in ENCODERS:
        raise SimViewError(
            f"{path}: base encoder {base!r} is not one of {', '.join(ENCODERS.names())}"
        )
    return path, obj


def load_finetuned(path: Path | str) -> Encoder:
    """Load a SimView fine-tuned checkpoint (``--encoder simview:PATH``).

    The base architecture is built with random init and the encoder state dict is loaded
    strictly.

    Args:
        path: the checkpoint.

    Returns:
        Encoder named ``simview:<absolute path>`` whose ``weights_sha256`` is the file's sha256;
        ``extras`` holds the checkpoint's projector/predictor/classifier/instance_ids/config/epoch.

    Raises:
        SimViewError: missing file, wrong format, unknown base, key mismatch.
    """
    path, obj = read_finetuned(path)
    base = str(obj["base"])
    enc = ENCODERS.get(base).factory(weights=None, load=False)
    load_exact(enc, obj["encoder"], what=f"a {base} encoder state dict", path=path)
    enc.name = f"{SIMVIEW_PREFIX}{path}"
    enc.weights_sha256 = sha256_file(path)
    enc.extras = {k: obj[k] for k in FINETUNE_EXTRAS if k in obj}
    return enc.eval()
