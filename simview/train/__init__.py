"""SimView fine-tuning: SimSiam + instance classifier on the semantic map's pseudo-labels.

Entry point: :func:`finetune` (``simview finetune`` on the command line). See SimView §III-B and
docs/finetune.md.
"""

from simview.train.augment import AugmentConfig
from simview.train.config import FinetuneConfig
from simview.train.fit import finetune
from simview.train.presets import PRESETS, Preset

__all__ = ["AugmentConfig", "FinetuneConfig", "PRESETS", "Preset", "finetune"]
