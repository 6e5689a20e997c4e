"""The four fine-tuning presets of the SimView paper's appendix (SimView §III-B, Appendix).

======  ===================  ==========  =========================================
preset  trained parameters   classifier  notes
======  ===================  ==========  =========================================
``a``   all                  yes         full fine-tune, SimSiam + instance CE
``b``   partial (default)    yes         **SimView**: early layers frozen
``c``   all                  no          plain SimSiam, full fine-tune
``d``   partial (default)    no          plain SimSiam, early layers frozen
======  ===================  ==========  =========================================

"Partial" freezes the encoder up to ``FinetuneConfig.freeze_until`` (default: the encoder's
``default_freeze``, e.g. ``layer3`` for ResNet50).
"""

from __future__ import annotations

from dataclasses import dataclass

from simview.errors import SimViewError


@dataclass(frozen=True)
class Preset:
    """One row of the preset table.

    Attributes:
        name: ``"a"`` … ``"d"``.
        partial: freeze the early layers (``True``) or train every parameter (``False``).
        classifier: add the instance classifier and its cross-entropy term.
    """

    name: str
    partial: bool
    classifier: bool


PRESETS: dict[str, Preset] = {
    "a": Preset("a", partial=False, classifier=True),
    "b": Preset("b", partial=True, classifier=True),
    "c": Preset("c", partial=False, classifier=False),
    "d": Preset("d", partial=True, classifier=False),
}


def get_preset(name: str) -> Preset:
    """The preset called ``name``.

    Raises:
        SimViewError: for an unknown name.
    """
    try:
        return PRESETS[name.lower()]
    except KeyError:
        raise SimViewError(
            f"unknown fine-tuning preset {name!r}; choose one of {', '.join(PRESETS)}"
        ) from None
