"""The encoder registry: a string picks the encoder (``--encoder effnet-lite0``).

A leaf module (timm's pattern): it knows nothing of the encoder families. Each family module
(:mod:`~simview.models.effnet`, :mod:`~simview.models.resnet`, :mod:`~simview.models.dinov2`,
:mod:`~simview.models.clip`) registers its factories with ``@ENCODERS.register(...)`` when it is
imported, and :mod:`simview.models.build` imports them all; importing any ``simview.models``
module (this one included) runs the package's ``__init__``, so :data:`ENCODERS` is filled
before it is read.

Factories are keyword-only: ``fn(*, weights: Path | None, load: bool = True) -> Encoder``.
``load=False`` builds the architecture with random initialisation (no file needed); that is
how ``simview:PATH`` rebuilds the base network of a fine-tuned checkpoint.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from simview.errors import SimViewError
from simview.models.spec import SIMVIEW_PREFIX
from simview.models.weights import WeightsSpec

if TYPE_CHECKING:  # annotations only: the base module imports torch
    from simview.models.base import Encoder

__all__ = ["DEFAULT_ENCODER", "ENCODERS", "SIMVIEW_PREFIX", "Entry", "Registry", "encoder_names"]


class Factory(Protocol):
    """``fn(*, weights, load=True) -> Encoder``."""

    def __call__(self, *, weights: Path | None = None, load: bool = True) -> Encoder: ...


_KEY = re.compile(r"^[a-z0-9][a-z0-9._-]*$")

#: The default, offline encoder (weights ship on PyPI).
DEFAULT_ENCODER = "effnet-lite0"


@dataclass(frozen=True)
class Entry:
    """One registered encoder.

    Attributes:
        name: the registry key.
        arch: the architecture the factory builds (``"ResNet50"``), known without building it.
        factory: ``fn(*, weights, load=True) -> Encoder``.
        weights: where its weights come from.
    """

    name: str
    arch: str
    factory: Factory
    weights: WeightsSpec


class Registry:
    """A name → factory table with lowercase keys."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: dict[str, Entry] = {}

    def register(
        self, name: str, *, arch: str, weights: WeightsSpec
    ) -> Callable[[Factory], Factory]:
        """Decorator registering ``fn`` under ``name``.

        Args:
            name: lowercase key (letters, digits, ``-``, ``_``, ``.``).
            arch: the architecture name the factory builds (``Encoder.arch``).
            weights: where the encoder's weights come from (errors, ``simview weights list``).
        """
        if not _KEY.match(name):
            raise ValueError(f"{self.kind} keys are lowercase [a-z0-9._-], got {name!r}")
        if name in self._entries:
            raise ValueError(f"{self.kind} {name!r} registered twice")

        def deco(fn: Factory) -> Factory:
            self._entries[name] = Entry(name, arch, fn, weights)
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


def encoder_names() -> list[str]:
    """Keys of every registered encoder, in registration order (the default first)."""
    return ENCODERS.names()
