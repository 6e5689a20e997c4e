"""The encoder registry: a string picks the encoder (``--encoder effnet-lite0``).

Factories are keyword-only: ``fn(*, weights: Path | None, load: bool = True) -> Encoder``.
``load=False`` builds the architecture with random initialisation (no file needed); that is
how ``simview:PATH`` rebuilds the base network of a fine-tuned checkpoint.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from simview.errors import SimViewError
from simview.models.weights import WeightsSpec

if TYPE_CHECKING:
    from simview.models.encoders import Encoder

Factory = Callable[..., "Encoder"]

_KEY = re.compile(r"^[a-z0-9][a-z0-9._-]*$")

#: The default, offline encoder (weights ship on PyPI).
DEFAULT_ENCODER = "effnet-lite0"

#: Spec prefix of fine-tuned checkpoints.
SIMVIEW_PREFIX = "simview:"


@dataclass(frozen=True)
class Entry:
    """One registered encoder.

    Attributes:
        name: the registry key.
        factory: ``fn(*, weights, load=True) -> Encoder``.
        weights: where its weights come from.
    """

    name: str
    factory: Factory
    weights: WeightsSpec


class Registry:
    """A name → factory table with lowercase keys."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def register(self, name: str, *, weights: WeightsSpec) -> Callable[[Factory], Factory]:
        """Decorator registering ``fn`` under ``name``.

        Args:
            name: lowercase key (letters, digits, ``-``, ``_``, ``.``).
            weights: where the encoder's weights come from (errors, ``simview weights list``).
        """
        if not _KEY.match(name):
            raise ValueError(f"{self.kind} keys are lowercase [a-z0-9._-], got {name!r}")
        if name in self._entries:
            raise ValueError(f"{self.kind} {name!r} registered twice")

        def deco(fn: Factory) -> Factory:
            self._entries[name] = Entry(name, fn, weights)
            return fn

        return deco

    def get(self, name: str) -> Entry:
        """The entry for ``name``; a SimViewError listing the known keys when it is unknown."""
        try:
            return self._entries[name]
        except KeyError:
            known = ", ".join(sorted(self._entries))
            raise SimViewError(
                f"unknown {self.kind} {name!r}; choose one of {known} or simview:PATH"
            ) from None

    def names(self) -> list[str]:
        """Registered keys in registration order."""
        return list(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[Entry]:
        return iter(list(self._entries.values()))

    def __len__(self) -> int:
        return len(self._entries)


ENCODERS = Registry("encoder")


def _ensure_registered() -> None:
    import simview.models.encoders  # noqa: F401  (registers the built-in encoders)


def encoder_names() -> list[str]:
    """Keys of every registered encoder."""
    _ensure_registered()
    return ENCODERS.names()


def build_encoder(spec: str, *, weights: Path | str | None = None, load: bool = True) -> Encoder:
    """Build an encoder from a registry key or ``simview:PATH``.

    Args:
        spec: ``effnet-lite0``, ``simsiam-rn50``, ``simclr-rn50``, ``dinov2-vitb14``,
            ``clip-rn50``, ``clip-vitb16`` or ``simview:PATH`` (a fine-tuned checkpoint).
        weights: explicit weights file (``--weights``); ignored for ``simview:PATH``.
        load: False builds the architecture with random init (no weights file needed).

    Returns:
        The encoder in eval mode, on the CPU, float32.

    Raises:
        SimViewError: unknown spec, missing or malformed weights.
    """
    _ensure_registered()
    if spec.startswith(SIMVIEW_PREFIX):
        from simview.models.encoders import load_finetuned

        path = spec[len(SIMVIEW_PREFIX) :]
        if not path:
            raise SimViewError("simview:PATH needs a checkpoint path after 'simview:'")
        return load_finetuned(Path(path))
    entry = ENCODERS.get(spec.strip().lower())
    enc = entry.factory(weights=Path(weights) if weights is not None else None, load=load)
    return enc.eval()
