"""One command from a new home to a searchable SimView memory (docs/pipeline.md).

:func:`run_pipeline` explores, registers while exploring (keeping the frozen trunk's output of
every crop), fine-tunes, and re-registers by running only the fine-tuned tail on the stored
trunk outputs. Layer 7: it composes observe, models, train and memory.
"""

from simview.pipeline.run import PipelineConfig, PipelineResult, run_pipeline, tail_features
from simview.pipeline.trunk import TrunkInfo, read_trunk

__all__ = [
    "PipelineConfig",
    "PipelineResult",
    "TrunkInfo",
    "read_trunk",
    "run_pipeline",
    "tail_features",
]
