"""The trunk store: the frozen part's output for every embedded crop (``DIR/trunk``).

Fine-tuning (preset b) never changes the layers up to its freeze point (``blocks5.2`` for
EfficientNet-Lite0), so their output for a crop's registration view (resize, centre crop) is
the same before and after fine-tuning. ``simview pipeline`` keeps it while it embeds the crops
with the pretrained encoder, and re-registers with the fine-tuned encoder by running only the
trained tail on it.

Layout (this module is its one reader and writer)::

    trunk/
      part-00000.npy ...   (B, C, H, W) trunk outputs in ``dtype``, crops in embedding order
      ids-00000.npy ...    (B,) int64 obs_ids of those rows
      trunk.json           written last: format, parts, count, shape, dtype, freeze_until,
                           encoder, frozen_sha256 (of the frozen part's parameters and buffers)

The directory is staged beside its target and renamed in when complete
(:class:`simview.io.StagedDir`), so a trunk without ``trunk.json`` never exists.
EfficientNet-Lite0 at ``blocks5.2``: (192, 7, 7) per crop, 18.4 KiB in float16.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from simview.errors import SimViewError
from simview.io import StagedDir, write_json

TRUNK_FORMAT = "simview-trunk/1"
TRUNK_MARKER = "trunk.json"
TRUNK_DTYPES = ("float16", "float32")


def frozen_sha256(frozen: nn.Module) -> str:
    """sha256 over the names, shapes and bytes of a module's parameters and buffers."""
    h = hashlib.sha256()
    for name, t in frozen.state_dict().items():
        a = t.detach().cpu().contiguous().reshape(-1)
        h.update(f"{name}\0{tuple(a.shape)}\0{a.dtype}\0".encode())
        h.update(a.view(torch.uint8).numpy().tobytes() if a.numel() else b"")
    return h.hexdigest()


@dataclass(frozen=True)
class TrunkInfo:
    """``trunk.json``: what the stored outputs are.

    Attributes:
        path: the trunk directory.
        count: rows stored.
        shape: per-row shape (C, H, W).
        dtype: stored dtype.
        freeze_until: the freeze point the trunk ends at.
        encoder: the encoder spec it came from.
        frozen_sha256: :func:`frozen_sha256` of the frozen part.
        parts: number of part files.
    """

    path: Path
    count: int
    shape: tuple[int, ...]
    dtype: str
    freeze_until: str
    encoder: str
    frozen_sha256: str
    parts: int

    def nbytes(self) -> int:
        """Bytes held by the stored outputs."""
        return int(self.count * np.prod(self.shape) * np.dtype(self.dtype).itemsize)

    def iter_parts(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """(obs_ids (B,), outputs (B, C, H, W)) part by part, in embedding order."""
        for k in range(self.parts):
            yield (
                np.load(self.path / f"ids-{k:05d}.npy"),
                np.load(self.path / f"part-{k:05d}.npy", mmap_mode="r"),
            )


class TrunkWriter:
    """Writes a trunk directory part by part; :meth:`finish` makes it complete.

    Args:
        out: the trunk directory (a previous one is replaced when the new one is complete).
        dtype: ``float16`` (default in the pipeline) or ``float32``.
        freeze_until: the freeze point.
        encoder: the encoder spec.
        frozen_sha: :func:`frozen_sha256` of the frozen part.
    """

    def __init__(
        self, out: Path, *, dtype: str, freeze_until: str, encoder: str, frozen_sha: str
    ) -> None:
        if dtype not in TRUNK_DTYPES:
            raise SimViewError(f"trunk dtype must be one of {', '.join(TRUNK_DTYPES)}: {dtype!r}")
        self.dtype = dtype
        self.meta: dict[str, Any] = {
            "format": TRUNK_FORMAT,
            "dtype": dtype,
            "freeze_until": freeze_until,
            "encoder": encoder,
            "frozen_sha256": frozen_sha,
        }
        self._stage = StagedDir(
            out, overwrite=True, marker=TRUNK_MARKER, owned=("*",), what="trunk directory"
        ).open()
        self.parts = 0
        self.count = 0
        self.shape: tuple[int, ...] | None = None

    def add(self, obs_ids: np.ndarray, outputs: np.ndarray) -> None:
        """Store (B,) obs_ids and their (B, C, H, W) trunk outputs."""
        if self.shape is None:
            self.shape = tuple(int(v) for v in outputs.shape[1:])
        d = self._stage.tmp
        np.save(d / f"part-{self.parts:05d}.npy", np.ascontiguousarray(outputs, self.dtype))
        np.save(d / f"ids-{self.parts:05d}.npy", np.asarray(obs_ids, np.int64))
        self.parts += 1
        self.count += len(obs_ids)

    def finish(self) -> TrunkInfo:
        """Write ``trunk.json`` and rename the directory in; returns its info."""
        meta = {**self.meta, "parts": self.parts, "count": self.count, "shape": self.shape or []}
        write_json(self._stage.tmp / TRUNK_MARKER, meta)
        self._stage.commit()
        return read_trunk(self._stage.out)

    def abort(self) -> None:
        """Remove the partial directory."""
        if not self._stage.done:
            self._stage.abort()


def read_trunk(path: Path) -> TrunkInfo:
    """Read a complete trunk directory's ``trunk.json``.

    Raises:
        SimViewError: missing or of another format.
    """
    f = Path(path) / TRUNK_MARKER
    if not f.is_file():
        raise SimViewError(f"{path} holds no complete trunk store (no {TRUNK_MARKER})")
    try:
        m = json.loads(f.read_text())
        if m.get("format") != TRUNK_FORMAT:
            raise SimViewError(f"{f}: format {m.get('format')!r}, expected {TRUNK_FORMAT!r}")
        return TrunkInfo(
            Path(path),
            int(m["count"]),
            tuple(int(v) for v in m["shape"]),
            str(m["dtype"]),
            str(m["freeze_until"]),
            str(m["encoder"]),
            str(m["frozen_sha256"]),
            int(m["parts"]),
        )
    except (ValueError, KeyError, TypeError) as e:
        raise SimViewError(f"{f}: malformed trunk store metadata ({e})") from None
