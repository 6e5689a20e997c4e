"""Embedding crops while exploration renders them (``simview pipeline``, first stage).

:class:`StreamEmbedder` runs in a thread of the exploring process. The exploration's frame loop
(:func:`simview.observe.explore.explore`'s ``on_frame``) hands over each kept crop's pixels (those
its PNG holds, so no PNG is read back); they are resized exactly as ``simview register`` does
(:func:`simview.models.preprocess.prepare`) and put on a bounded queue; the thread takes whole
batches, normalises them (``normalize``), runs the frozen trunk and the tail of the encoder
(``Encoder.split``: ``tail(trunk(x)) == encoder(x)``), keeps the trunk output
(:class:`~simview.pipeline.trunk.TrunkWriter`) and the L2-normalised feature. The render workers
are separate processes, so rendering and embedding use both cores; the embedding uses
``threads_during`` intra-op threads while the renderers run and ``threads_after`` once they are
done (:meth:`StreamEmbedder.exploration_done`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

import numpy as np
import torch

from simview.models import Encoder, ort
from simview.models.preprocess import normalize, prepare
from simview.pipeline.trunk import TrunkWriter

log = logging.getLogger(__name__)

_END = None


class StreamEmbedder:
    """A background thread that embeds crops fed through a bounded queue.

    Args:
        encoder: the pretrained encoder (put in eval mode, channels_last).
        freeze_until: the freeze point whose output is kept.
        trunk: where the trunk outputs go (None: not kept).
        batch_size: crops per forward pass.
        queue_size: crops waiting at most (``put`` blocks beyond it).
        threads_during: torch intra-op threads while exploration renders.
        threads_after: torch intra-op threads once it is done.
    """

    def __init__(
        self,
        encoder: Encoder,
        freeze_until: str,
        trunk: TrunkWriter | None,
        *,
        batch_size: int = 32,
        queue_size: int = 512,
        threads_during: int = 1,
        threads_after: int = 2,
    ) -> None:
        self.encoder = encoder.eval().to(memory_format=torch.channels_last)
        self.frozen, self.tail = encoder.split(freeze_until)
        # ONNX Runtime when installed (simview.models.ort): the same features, ~3x sooner here
        self._run_frozen = ort.inference(self.frozen)
        self._run_tail = ort.inference(self.tail)
        self.trunk = trunk
        self.batch_size = batch_size
        self.threads_during = threads_during
        self.threads_after = threads_after
        self._q: queue.Queue[tuple[int, np.ndarray] | None] = queue.Queue(maxsize=queue_size)
        self._done_rendering = threading.Event()
        #: ``time.perf_counter()`` when rendering was first reported done (None: not yet).
        self.rendered_at: float | None = None
        self._ids: list[np.ndarray] = []
        self._feats: list[np.ndarray] = []
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self.embedded = 0

    def put(self, obs_id: int, crop: Path | np.ndarray) -> None:
        """Preprocess one crop (its PNG or its (S, S, 3) uint8 pixels) here and queue it.

        Starts the thread on first use. A path is read in the calling thread because the
        exploration renames its directory when it ends (a queued path would go stale); the
        prepared pixels wait in the queue.
        """
        item = (obs_id, prepare(crop, self.encoder.preprocess))
        if self._thread is None:  # started lazily: after the render pool has forked
            self._thread = threading.Thread(target=self._run, name="simview-embed", daemon=True)
            self._thread.start()
        while True:
            if self._error is not None:
                raise self._error
            try:
                self._q.put(item, timeout=0.5)
                return
            except queue.Full:
                continue

    def exploration_done(self) -> None:
        """Rendering has ended: embed the rest with ``threads_after`` threads (thread-safe)."""
        if self.rendered_at is None:
            self.rendered_at = time.perf_counter()
        self._done_rendering.set()

    def close(self) -> tuple[np.ndarray, np.ndarray]:
        """Embed what is queued and stop; returns (obs_ids (M,), features (M, dim)) in order.

        Raises:
            whatever the thread raised.
        """
        self._done_rendering.set()
        if self._thread is not None:
            self._q.put(_END)
            self._thread.join()
        if self._error is not None:
            raise self._error
        if not self._ids:
            return np.zeros(0, np.int64), np.zeros((0, self.encoder.dim), np.float32)
        return np.concatenate(self._ids), np.concatenate(self._feats)

    def close_quietly(self) -> None:
        """Stop the thread after an error elsewhere (what it holds is dropped)."""
        self._done_rendering.set()
        while self._thread is not None and self._thread.is_alive():
            try:
                while True:  # make room, then end
                    self._q.get_nowait()
            except queue.Empty:
                pass
            try:
                self._q.put(_END, timeout=0.1)
            except queue.Full:
                continue
            self._thread.join(timeout=60)

    # ---------------------------------------------------------------- the thread
    def _run(self) -> None:
        try:
            torch.set_num_threads(self.threads_during)
            ending = False
            while not ending:
                batch: list[tuple[int, np.ndarray]] = []
                while len(batch) < self.batch_size:
                    item = self._q.get()
                    if item is _END:
                        ending = True
                        break
                    batch.append(item)
                if self._done_rendering.is_set():
                    torch.set_num_threads(self.threads_after)
                if batch:
                    self._embed(batch)
        except BaseException as e:  # noqa: BLE001 - handed to the caller by put/close
            self._error = e

    def _embed(self, batch: list[tuple[int, np.ndarray]]) -> None:
        pp = self.encoder.preprocess
        u8 = torch.from_numpy(np.stack([a for _, a in batch]))
        with torch.inference_mode():
            x = normalize(u8, pp)
            t = self._run_frozen(x)
            f = self._run_tail(t).float()
            f = f / f.norm(dim=1, keepdim=True).clamp_min(1e-12)
        ids = np.array([i for i, _ in batch], np.int64)
        if self.trunk is not None:
            self.trunk.add(ids, t.float().numpy())
        self._ids.append(ids)
        self._feats.append(f.numpy().astype(np.float32))
        self.embedded += len(batch)
