"""Encoders of the paper's comparison, their weight loaders and batched embedding.

One module per encoder family (:mod:`~simview.models.effnet`, :mod:`~simview.models.resnet`,
:mod:`~simview.models.dinov2`, :mod:`~simview.models.clip`), each registering itself in the leaf
:mod:`~simview.models.registry`; :mod:`~simview.models.build` imports them and builds encoders
from specs (:class:`EncoderSpec`: a registry key or ``simview:PATH``).

Public API (docs/contracts.md): :func:`build_encoder`, :class:`EncoderSpec`, :class:`Encoder`,
:class:`Preprocess`, :func:`embed_images`, the :data:`ENCODERS` registry, :func:`encoder_arch`,
:func:`weights_file`.
"""

from simview.models.base import RANDOM_INIT, Encoder
from simview.models.build import build_encoder, encoder_arch, weights_file
from simview.models.embed import embed_images
from simview.models.finetuned import FINETUNE_FORMAT, load_finetuned
from simview.models.preprocess import Preprocess, preprocess_image
from simview.models.registry import DEFAULT_ENCODER, ENCODERS, encoder_names
from simview.models.spec import SIMVIEW_PREFIX, EncoderSpec
from simview.models.weights import WeightsSpec, find_weights, sha256_file

__all__ = [
    "DEFAULT_ENCODER",
    "ENCODERS",
    "FINETUNE_FORMAT",
    "RANDOM_INIT",
    "SIMVIEW_PREFIX",
    "Encoder",
    "EncoderSpec",
    "Preprocess",
    "WeightsSpec",
    "build_encoder",
    "embed_images",
    "encoder_arch",
    "encoder_names",
    "find_weights",
    "load_finetuned",
    "preprocess_image",
    "sha256_file",
    "weights_file",
]
