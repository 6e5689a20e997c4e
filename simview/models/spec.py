"""Encoder specs: the one parser of ``--encoder`` text (a registry key or ``simview:PATH``).

``EncoderSpec.parse("EffNet-Lite0")`` is the registry key ``effnet-lite0``;
``EncoderSpec.parse("simview:runs/a/simview.pt")`` is a fine-tuned checkpoint, named by its
absolute path. ``str(spec)`` is the canonical text, the ``Encoder.name`` of the built encoder.
Parsing checks syntax only; whether a key is registered is the registry's question.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from simview.errors import SimViewError

#: Spec prefix of fine-tuned checkpoints.
SIMVIEW_PREFIX = "simview:"


def safe_name(text: str) -> str:
    """``text`` with every character other than letters, digits and ``-_.`` replaced by ``_``."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


@dataclass(frozen=True)
class EncoderSpec:
    """A parsed encoder spec.

    Attributes:
        name: the canonical spec: a lowercase registry key (``effnet-lite0``) or
            ``simview:<absolute checkpoint path>``.
        checkpoint: the absolute path of a fine-tuned checkpoint, or None for a registry key.
    """

    name: str
    checkpoint: Path | None = None

    def __post_init__(self) -> None:
        if self.checkpoint is not None and self.name != f"{SIMVIEW_PREFIX}{self.checkpoint}":
            raise ValueError(f"checkpoint spec {self.name!r} does not name {self.checkpoint}")
        if self.checkpoint is None and self.name.startswith(SIMVIEW_PREFIX):
            raise ValueError(f"{self.name!r} is a checkpoint spec without a checkpoint")

    @classmethod
    def parse(cls, text: str | EncoderSpec) -> EncoderSpec:
        """Parse ``effnet-lite0`` (any case, surrounding spaces ignored) or ``simview:PATH``.

        ``PATH`` has ``~`` expanded and is made absolute (symlinks resolved); the file need not
        exist yet. An :class:`EncoderSpec` is returned unchanged.

        Raises:
            SimViewError: ``simview:`` without a path.
        """
        if isinstance(text, EncoderSpec):
            return text
        s = str(text).strip()
        if not s.startswith(SIMVIEW_PREFIX):
            return cls(s.lower())
        raw = s[len(SIMVIEW_PREFIX) :]
        if not raw:
            raise SimViewError("simview:PATH needs a checkpoint path after 'simview:'")
        path = Path(raw).expanduser().resolve()
        return cls(f"{SIMVIEW_PREFIX}{path}", path)

    @property
    def is_checkpoint(self) -> bool:
        """Whether this spec names a fine-tuned checkpoint (``simview:PATH``)."""
        return self.checkpoint is not None

    @property
    def safe_key(self) -> str:
        """A name usable in directory and file names.

        The registry key itself (``effnet-lite0``), or ``ckpt-<file stem>`` for a checkpoint.
        """
        if self.checkpoint is not None:
            return f"ckpt-{safe_name(self.checkpoint.stem)}"
        return safe_name(self.name)

    def __str__(self) -> str:
        return self.name
