"""The instance memory: per instance id, the set of its observation vectors (SimView §III-A-3).

Building and appending: :meth:`Memory.build` embeds every crop of one or more observation
directories (read with :func:`simview.observe.table.read_observations`), :meth:`Memory.append`
adds more. The memory directory's files and their atomic save are :mod:`simview.memory.files`.

obs_ids stay unique when several observation directories are registered (at once or with
``append``): the obs_ids of source ``s`` are shifted by ``sources[s].obs_id_offset``
(0 for the first source, so a one-directory memory keeps the directory's obs_ids); the original
id is kept in ``source_obs_id``. All sources must describe the same scene.

"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from simview import __version__
from simview.errors import SimViewError
from simview.memory import encoding
from simview.memory.encoding import EncoderSignature
from simview.memory.files import (
    DTYPES,
    FORMAT_VERSION,
    Calibration,
    InstanceRecord,
    MemoryContents,
    MemoryHeader,
    Source,
    load_memory_dir,
    save_memory_dir,
)
from simview.memory.sources import (
    ObservationSet,
    merge_instances,
    read_all,
    read_observations,
)

if TYPE_CHECKING:
    from simview.models import Encoder

__all__ = [
    "DTYPES",
    "FORMAT_VERSION",
    "InstanceRecord",
    "Memory",
    "MemoryHeader",
    "ObservationSet",
    "Source",
    "read_observations",
]

log = logging.getLogger(__name__)


class Memory:
    """Per-instance feature sets with a header that names the encoder.

    Rows are sorted by instance id so each instance's vectors form one contiguous segment
    (``segment_starts``); retrieval (:mod:`simview.memory.retrieve`) relies on it.

    Attributes:
        header: the :class:`MemoryHeader`.
        vectors: (N, d) float32 or float16 L2-normalised rows (maybe memory-mapped).
        obs_id: (N,) int64, unique.
        instance_id: (N,) int32, non-decreasing.
        crop: (N,) object str absolute crop paths.
        source: (N,) int32 index into ``header.sources``.
        source_obs_id: (N,) int64 obs_id in the source directory.
        instances: instance id → :class:`InstanceRecord` (every instance of the map).
        segment_starts: (K,) int64 first row of each instance with vectors.
        segment_ids: (K,) int32 instance id of each segment.
        context: (N, d) context features (row i: row i's context crop), or None
            (:mod:`simview.memory.context`); ``header.context_factor`` is their growth factor.
    """

    def __init__(
        self,
        header: MemoryHeader,
        vectors: np.ndarray,
        obs_id: np.ndarray,
        instance_id: np.ndarray,
        crop: np.ndarray,
        source: np.ndarray,
        source_obs_id: np.ndarray,
        instances: dict[int, InstanceRecord],
        *,
        calibration: Calibration | None = None,
        context: np.ndarray | None = None,
    ) -> None:
        n = len(vectors)
        if (context is None) != (header.context_factor is None):
            raise SimViewError("context features and the header's context_factor go together")
        if context is not None and context.shape != vectors.shape:
            raise SimViewError(f"context must be {vectors.shape}, got {context.shape}")
        if vectors.ndim != 2 or vectors.shape[1] != header.dim:
            raise SimViewError(f"vectors must be (N, {header.dim}), got {vectors.shape}")
        if not all(len(a) == n for a in (obs_id, instance_id, crop, source, source_obs_id)):
            raise SimViewError("memory arrays disagree in length")
        if n and np.any(np.diff(instance_id) < 0):
            raise SimViewError("memory rows must be sorted by instance id")
        self.header = header
        self.vectors = vectors
        self.obs_id = obs_id
        self.instance_id = instance_id
        self.crop = crop
        self.source = source
        self.source_obs_id = source_obs_id
        self.instances = instances
        #: The "is it in this home" calibration (``calibration.json``), None = uncalibrated.
        self.calibration = calibration
        self.context = context
        change = np.r_[True, instance_id[1:] != instance_id[:-1]] if n else np.zeros(0, bool)
        self.segment_starts = np.flatnonzero(change).astype(np.int64)
        self.segment_ids = instance_id[self.segment_starts].astype(np.int32)
        self._positions: np.ndarray | None = None
        self._categories: np.ndarray | None = None

    def __len__(self) -> int:
        """Number of stored vectors."""
        return len(self.vectors)

    def __repr__(self) -> str:
        h = self.header
        return (
            f"Memory({len(self)} vectors × {h.dim} {h.dtype}, {len(self.segment_ids)} instances, "
            f"encoder={h.encoder!r})"
        )

    @property
    def signature(self) -> EncoderSignature:
        """The encoder signature the vectors were made with."""
        return self.header.signature

    @property
    def segment_categories(self) -> np.ndarray:
        """(K,) object str category per segment."""
        if self._categories is None:
            self._categories = np.asarray(
                [self.instances[int(i)].category for i in self.segment_ids], dtype=object
            )
        return self._categories

    @property
    def segment_positions(self) -> np.ndarray:
        """(K, 3) float64 centroid per segment (NaN when unknown)."""
        if self._positions is None:
            p = np.full((len(self.segment_ids), 3), np.nan)
            for k, i in enumerate(self.segment_ids):
                c = self.instances[int(i)].centroid
                if c is not None:
                    p[k] = c
            self._positions = p
        return self._positions

    def check_encoder(self, encoder: Encoder | EncoderSignature) -> None:
        """Refuse an encoder (or :class:`EncoderSignature`) other than the memory's.

        Raises:
            SimViewError: naming the first difference.
        """
        sig = encoder if isinstance(encoder, EncoderSignature) else encoding.signature_of(encoder)
        why = self.signature.mismatch(sig)
        if why is not None:
            raise SimViewError(
                f"query encoder does not match the memory ({why}); the memory was built with "
                f"{self.header.encoder_spec!r}: query with that encoder or re-register"
            )

    # ------------------------------------------------------------------ building
    @classmethod
    def build(
        cls,
        obs_dirs: Sequence[Path | str] | Path | str,
        encoder: Encoder,
        *,
        encoder_spec: str | None = None,
        weights: Path | str | None = None,
        batch_size: int = 64,
        precision: str = "auto",
        dtype: str = "float32",
        progress: bool = False,
        context: bool = True,
    ) -> Memory:
        """Embed every crop of one or more observation directories.

        When every directory has context crops (``simview explore --context``) of one factor
        and ``context`` is true, they are embedded too, as the memory's context features.

        Args:
            obs_dirs: observation directories (docs/contracts.md), all of the same scene.
            encoder: an ``Encoder`` (``simview.models.build_encoder``).
            encoder_spec: the spec the encoder was built from (default ``encoder.name``); stored
                so ``simview query`` can rebuild it.
            weights: the weights file it was loaded from, if given explicitly (stored, absolute).
            batch_size: images per forward pass.
            precision: ``"auto"``, ``"fp32"`` or ``"bf16"``.
            dtype: stored vector dtype, ``"float32"`` or ``"float16"``.
            progress: show a progress bar while embedding.
            context: embed the context crops when the directories have them.

        Raises:
            SimViewError: on a bad observation directory, an empty table or mixed scenes.
        """
        if dtype not in DTYPES:
            raise SimViewError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
        sig = encoding.signature_of(encoder)
        sets = read_all(obs_dirs)
        factors = {s.context_factor for s in sets}
        factor = factors.pop() if context and len(factors) == 1 else None
        if context and factor is None and any(s.context is not None for s in sets):
            log.warning("context crops are left out: not every directory has them at one factor")
        empty = cls._empty(sig, encoder_spec, weights, dtype, precision, factor)
        return empty._extend(sets, encoder, batch_size, precision, progress)

    def append(
        self,
        obs_dirs: Sequence[Path | str] | Path | str,
        encoder: Encoder,
        *,
        batch_size: int = 64,
        precision: str = "auto",
        progress: bool = False,
    ) -> Memory:
        """A new memory with the observations of more directories added.

        A memory with context features needs context crops of the same factor in every new
        directory.

        Raises:
            SimViewError: when ``encoder`` differs from the memory's, a directory is already in
                the memory, the scenes differ, or context crops are missing.
        """
        self.check_encoder(encoder)
        sets = read_all(obs_dirs)
        known = {s.path for s in self.header.sources}
        prints = {s.fingerprint: s.path for s in self.header.sources if s.fingerprint}
        for s in sets:
            if str(s.path) in known:
                raise SimViewError(f"{s.path} is already registered in this memory")
            if s.fingerprint in prints:
                raise SimViewError(
                    f"{s.path} holds the same observations as {prints[s.fingerprint]}, which is "
                    "already registered in this memory (a copy?); nothing appended"
                )
            f = self.header.context_factor
            if f is not None and (s.context is None or s.context_factor != f):
                raise SimViewError(
                    f"{s.path} has no context crops of factor {f:g}, which this memory holds; "
                    f"explore it again with `simview explore --context {f:g}`"
                )
        return self._extend(sets, encoder, batch_size, precision, progress)

    def _extend(
        self,
        sets: list[ObservationSet],
        encoder: Encoder,
        batch_size: int,
        precision: str,
        progress: bool,
    ) -> Memory:
        scenes = {s.scene for s in self.header.sources} | {s.scene for s in sets}
        if len(scenes) > 1:
            raise SimViewError(
                f"observation directories come from different scenes ({sorted(map(str, scenes))});"
                " register each scene into its own memory"
            )
        crops = np.concatenate([s.crop for s in sets])
        vec = encoding.embed(
            encoder, list(crops), batch_size=batch_size, precision=precision, progress=progress
        )
        ctx_vec = None
        if self.context is not None:
            paths = [p for s in sets if s.context is not None for p in s.context]
            ctx_vec = encoding.embed(
                encoder, paths, batch_size=batch_size, precision=precision, progress=progress
            )
        return self._extend_vectors(sets, vec, precision, ctx_vec)

    @classmethod
    def from_vectors(
        cls,
        obs_dir: Path | str,
        signature: EncoderSignature,
        vectors: np.ndarray,
        *,
        obs_ids: np.ndarray | None = None,
        encoder_spec: str | None = None,
        weights: Path | str | None = None,
        precision: str = "auto",
        dtype: str = "float32",
    ) -> Memory:
        """A memory of one directory from features made elsewhere (``simview pipeline``).

        Args:
            obs_dir: the observation directory the features are of.
            signature: the encoder that made them (:func:`encoding.signature_of`).
            vectors: (M, dim) L2-normalised features, one per ``obs_ids`` entry.
            obs_ids: (M,) the table's obs_ids they are of, any order (None: every row, table
                order); rows not named are left out of the memory (pruned near-duplicates).
            encoder_spec: the spec the encoder was built from (default its name).
            weights: its explicit weights file, if any.
            precision: the precision the features were computed in.
            dtype: stored vector dtype.

        Raises:
            SimViewError: on a bad observation directory or features of the wrong shape.
        """
        if dtype not in DTYPES:
            raise SimViewError(f"dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
        (s,) = read_all([obs_dir])
        vectors = np.asarray(vectors, np.float32)
        if obs_ids is not None:
            obs_ids = np.asarray(obs_ids, np.int64)
            keep = np.isin(s.obs_id, obs_ids)
            if len(np.unique(obs_ids)) != len(obs_ids) or keep.sum() != len(obs_ids):
                raise SimViewError(f"{s.path}: obs_ids are not unique rows of the table")
            if len(vectors) == len(obs_ids):  # to table order (else the shape check refuses)
                pos = {int(i): k for k, i in enumerate(obs_ids)}
                vectors = vectors[[pos[int(i)] for i in s.obs_id[keep]]]
            s = replace(
                s,
                obs_id=s.obs_id[keep],
                instance_id=s.instance_id[keep],
                category=s.category[keep],
                crop=s.crop[keep],
            )
        empty = cls._empty(signature, encoder_spec, weights, dtype, precision)
        return empty._extend_vectors([s], vectors, precision)

    @classmethod
    def _empty(
        cls,
        sig: EncoderSignature,
        encoder_spec: str | None,
        weights: Path | str | None,
        dtype: str,
        precision: str,
        context_factor: float | None = None,
    ) -> Memory:
        """A memory of no vectors for the encoder ``sig`` (what build and from_vectors extend)."""
        header = MemoryHeader(
            encoder=sig.name,
            encoder_spec=encoder_spec or sig.name,
            weights=str(Path(weights).expanduser().resolve()) if weights else None,
            weights_sha256=sig.weights_sha256,
            preprocess=sig.preprocess,
            dim=sig.dim,
            dtype=dtype,
            count=0,
            n_instances=0,
            sources=(),
            precision=precision,
            context_factor=context_factor,
        )
        return cls(
            header,
            np.zeros((0, sig.dim), dtype),
            np.zeros(0, np.int64),
            np.zeros(0, np.int32),
            np.zeros(0, object),
            np.zeros(0, np.int32),
            np.zeros(0, np.int64),
            {},
            context=None if context_factor is None else np.zeros((0, sig.dim), dtype),
        )

    def _extend_vectors(
        self,
        sets: list[ObservationSet],
        vec: np.ndarray,
        precision: str,
        ctx_vec: np.ndarray | None = None,
    ) -> Memory:
        instances = dict(self.instances)
        for s in sets:
            merge_instances(instances, s)
        crops = np.concatenate([s.crop for s in sets])
        if vec.shape != (len(crops), self.header.dim):
            raise SimViewError(
                f"encoder returned features of shape {vec.shape}, expected "
                f"({len(crops)}, {self.header.dim})"
            )
        encoding.check_unit_rows(vec, "embedded features")
        if ctx_vec is not None:
            encoding.check_unit_rows(ctx_vec, "embedded context features")
        sources = list(self.header.sources)
        next_id = int(self.obs_id.max()) + 1 if len(self) else 0
        ids, src_idx = [], []
        for s in sets:
            offset = next_id - int(s.obs_id.min()) if sources else 0
            sources.append(
                Source(
                    str(s.path),
                    s.scene,
                    s.scene_dir,
                    s.free_space_dir,
                    len(s.obs_id),
                    offset,
                    s.fingerprint,
                )
            )
            ids.append(s.obs_id + offset)
            src_idx.append(np.full(len(s.obs_id), len(sources) - 1, np.int32))
            next_id = int(ids[-1].max()) + 1
        obs_id = np.concatenate([self.obs_id, *ids])
        inst = np.concatenate([self.instance_id, *[s.instance_id for s in sets]])
        order = np.lexsort((obs_id, inst))
        dtype = self.header.dtype
        vectors = np.concatenate([np.asarray(self.vectors), vec.astype(dtype)])[order]
        counts = dict(zip(*np.unique(inst, return_counts=True), strict=True))
        instances = {i: replace(r, n_obs=int(counts.get(i, 0))) for i, r in instances.items()}
        header = replace(
            self.header,
            sources=tuple(sources),
            count=len(vectors),
            n_instances=len(counts),
            precision=precision,
            created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            simview_version=__version__,
        )
        return Memory(
            header,
            np.ascontiguousarray(vectors),
            obs_id[order],
            inst[order].astype(np.int32),
            np.concatenate([self.crop, crops])[order],
            np.concatenate([self.source, *src_idx])[order],
            np.concatenate([self.source_obs_id, *[s.obs_id for s in sets]])[order],
            instances,
            context=None
            if self.context is None or ctx_vec is None
            else np.ascontiguousarray(
                np.concatenate([np.asarray(self.context), ctx_vec.astype(dtype)])[order]
            ),
        )

    # ------------------------------------------------------------------ persistence
    def save(self, out_dir: Path | str) -> Path:
        """Write the memory directory atomically; returns its absolute path.

        Everything goes into a temporary sibling directory (fsynced), which then replaces
        ``out_dir``: a crash at any point leaves either the old or the new memory.
        """
        out = save_memory_dir(
            MemoryContents(
                self.header,
                self.vectors,
                self.obs_id,
                self.instance_id,
                self.crop,
                self.source,
                self.source_obs_id,
                self.instances,
                self.calibration,
                self.context,
            ),
            out_dir,
        )
        log.info("wrote %r to %s", self, out)
        return out

    @classmethod
    def load(cls, mem_dir: Path | str, *, mmap: bool = True) -> Memory:
        """Read a memory directory.

        Args:
            mem_dir: the directory written by :meth:`save`.
            mmap: memory-map ``vectors.npy`` read-only instead of reading it into RAM.

        Raises:
            SimViewError: when it is not a (complete) memory or has a newer format version.
        """
        c = load_memory_dir(mem_dir, mmap=mmap)
        return cls(
            c.header,
            c.vectors,
            c.obs_id,
            c.instance_id,
            c.crop,
            c.source,
            c.source_obs_id,
            c.instances,
            calibration=c.calibration,
            context=c.context,
        )
