"""ONNX Runtime for the encoders' inference on CPU: the same features, about 3x sooner.

Registering, building a fine-tuning bank and answering queries run an encoder (or its frozen
trunk, or its trained tail) forward only, in fp32 on the CPU. Eager PyTorch runs
EfficientNet-Lite0's depthwise convolutions far below what this CPU can do; the same module
exported to ONNX and run by ONNX Runtime's CPU provider embedded 55.1 crops/s from PNG files on
one thread where PyTorch did 16.1 (90.1 vs 27.5 on two threads; 2-core AMD EPYC, AVX2, batch 64,
``bench/embed.py``), with features within 1e-5 of PyTorch's (docs/benchmarks.md, "Embedding").

:func:`inference` returns what to call instead of the module: an ONNX Runtime session made
from the module (exported once per module and input shape, and again when its
parameters change in place, as an optimiser step does), or the module itself when

- ``onnxruntime`` is not installed, or the environment sets ``SIMVIEW_ONNXRUNTIME=0``;
- the input is not an fp32 CPU tensor (CUDA, bf16 autocast);
- any of its layers is in training mode (dropout, batch statistics), or
- the export or the session fails (an encoder ONNX cannot express): logged once, then PyTorch.

Exporting switches the module to eval mode and back; each layer's own flag is restored (a
container such as the ``nn.Sequential`` of :meth:`~simview.models.base.Encoder.split` is in
training mode while its layers are not, and restoring it recursively would put them all in
training mode). Sessions do not spin their threads between runs (``allow_spinning = 0``), so
they leave the cores to the renderer when embedding is streamed beside exploration.

The module is exported once with a free batch axis, and each batch size gets its own session
with that axis fixed (``add_free_dimension_override_by_name``): with every shape known, ONNX
Runtime plans the whole graph when it makes the session, and EfficientNet-Lite0 ran 1.35x
faster on one thread (58.4 -> 78.6 img/s on ready batches of 64; 1.38x on two), the outputs
bit for bit the same (``bench/embed.py``, docs/benchmarks.md "Embedding"). A session costs
well under a second to make; at most :data:`SESSIONS_PER_MODULE` are kept per module (a run
uses one or two batch sizes: its batch and the last, shorter one).
"""

from __future__ import annotations

import io
import logging
import os
import weakref
from collections.abc import Callable
from typing import Any

import torch
from torch import nn

log = logging.getLogger(__name__)

#: Environment variable: ``0`` runs every encoder with PyTorch.
ENV = "SIMVIEW_ONNXRUNTIME"

Forward = Callable[[torch.Tensor], torch.Tensor]

#: Sessions (and exported models) kept per module; the least recently made go first.
SESSIONS_PER_MODULE = 6

#: per module: "models": input shape -> (state, ONNX bytes); "sessions": (shape, batch,
#: threads) -> (state, session)
_sessions: weakref.WeakKeyDictionary[nn.Module, dict[Any, Any]] = weakref.WeakKeyDictionary()
_failed: weakref.WeakSet[nn.Module] = weakref.WeakSet()


def available() -> bool:
    """Whether ONNX Runtime is installed and not switched off (:data:`ENV`)."""
    if os.environ.get(ENV, "1").strip() == "0":
        return False
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def _training(module: nn.Module) -> bool:
    """Whether any layer (a module without children) is in training mode."""
    return any(m.training for m in module.modules() if next(m.children(), None) is None)


def _state_key(module: nn.Module) -> tuple[tuple[int, int], ...]:
    """Identity and in-place version of every parameter and buffer (changes after a step)."""
    ts = [*module.parameters(), *module.buffers()]
    return tuple((id(t), int(t._version)) for t in ts)


def export_onnx(module: nn.Module, shape: tuple[int, ...]) -> bytes:
    """The ONNX model of ``module`` for inputs (batch, *shape), the batch axis left free."""
    flags = {m: m.training for m in module.modules()}
    buf = io.BytesIO()
    try:
        with torch.inference_mode(False), torch.no_grad():
            example = torch.zeros((1, *shape), dtype=torch.float32)
            torch.onnx.export(
                module, (example,), buf,  # type: ignore[arg-type]  # a file-like works
                input_names=["x"], output_names=["y"],
                dynamic_axes={"x": {0: "batch"}, "y": {0: "batch"}}, opset_version=17,
                dynamo=False,
            )  # fmt: skip
    finally:
        for m, f in flags.items():
            m.training = f  # per layer: train(f) would recurse into the children
    return buf.getvalue()


def make_session(model: bytes, batch: int | None, threads: int) -> Any:
    """A CPU session of ``model`` with its batch axis fixed to ``batch`` (None: left free)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = max(1, threads)
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    if batch is not None:
        so.add_free_dimension_override_by_name("batch", batch)
    so.log_severity_level = 3
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


def session_for(module: nn.Module, x: torch.Tensor) -> Any | None:
    """The ONNX Runtime session that runs ``module`` on inputs shaped like ``x`` (None: PyTorch)."""
    if (
        module in _failed
        or x.device.type != "cpu"
        or x.dtype != torch.float32
        or torch.is_autocast_enabled("cpu")
        or _training(module)
        or not available()
    ):
        return None
    batch = int(x.shape[0])
    if batch == 0:
        return None  # nothing to run; PyTorch gives the empty output
    threads = torch.get_num_threads()
    shape = tuple(int(s) for s in x.shape[1:])
    per = _sessions.setdefault(module, {"models": {}, "sessions": {}})
    models, sessions = per["models"], per["sessions"]
    state = _state_key(module)
    key = (shape, batch, threads)
    got = sessions.get(key)
    if got is not None and got[0] == state:
        return got[1]
    try:
        model = models.get(shape)
        if model is None or model[0] != state:
            model = (state, export_onnx(module, shape))
            models.pop(shape, None)
            models[shape] = model
        sess = make_session(model[1], batch, threads)
    except Exception as e:  # noqa: BLE001 - any export/session failure: PyTorch instead
        log.warning("%s: ONNX Runtime unavailable for it (%s); using PyTorch", type(module), e)
        _failed.add(module)
        return None
    sessions.pop(key, None)
    sessions[key] = (state, sess)
    for kept in (sessions, models):
        for k in list(kept)[: max(0, len(kept) - SESSIONS_PER_MODULE)]:
            del kept[k]  # the least recently made
    return sess


def inference(module: nn.Module) -> Forward:
    """What to call for ``module``'s forward pass in inference (see the module docstring).

    The returned function takes and returns tensors like the module (the output is a new
    contiguous CPU tensor when ONNX Runtime ran it).
    """

    def run(x: torch.Tensor) -> torch.Tensor:
        sess = session_for(module, x)
        if sess is None:
            return module(x)
        arr = x.detach().contiguous().numpy()
        return torch.from_numpy(sess.run(None, {"x": arr})[0])

    return run


__all__ = [
    "ENV",
    "SESSIONS_PER_MODULE",
    "Forward",
    "available",
    "export_onnx",
    "inference",
    "make_session",
    "session_for",
]
