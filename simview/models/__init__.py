"""Encoders of the paper's comparison, their weight loaders and batched embedding.

Public API (docs/contracts.md): :func:`build_encoder`, :class:`Encoder`, :class:`Preprocess`,
:func:`embed_images`, the :data:`ENCODERS` registry.
"""

from simview.models.embed import embed_images
from simview.models.encoders import (
    Encoder,
    build_simsiam_predictor,
    build_simsiam_projector,
    load_finetuned,
)
from simview.models.preprocess import Preprocess, preprocess_image
from simview.models.registry import DEFAULT_ENCODER, ENCODERS, build_encoder, encoder_names
from simview.models.weights import WeightsSpec, find_weights, sha256_file

__all__ = [
    "DEFAULT_ENCODER",
    "ENCODERS",
    "Encoder",
    "Preprocess",
    "WeightsSpec",
    "build_encoder",
    "build_simsiam_predictor",
    "build_simsiam_projector",
    "embed_images",
    "encoder_names",
    "find_weights",
    "load_finetuned",
    "preprocess_image",
    "sha256_file",
]
