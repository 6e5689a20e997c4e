"""Instance memory and max-cosine retrieval (SimView §III-A-3); goals live in simview.nav.goal.

NumPy only at import time; the encoder (torch) is reached lazily through
:mod:`simview.memory.encoding`.
"""

from simview.memory.encoding import EncoderSignature
from simview.memory.query import QueryAnswer, answer_queries
from simview.memory.retrieve import (
    InstanceScores,
    ObservationHit,
    RankedInstance,
    Ranking,
    instance_scores,
    retrieve,
)
from simview.memory.store import FORMAT_VERSION, InstanceRecord, Memory, MemoryHeader, Source

__all__ = [
    "FORMAT_VERSION",
    "EncoderSignature",
    "InstanceRecord",
    "InstanceScores",
    "Memory",
    "MemoryHeader",
    "ObservationHit",
    "QueryAnswer",
    "RankedInstance",
    "Ranking",
    "Source",
    "answer_queries",
    "instance_scores",
    "retrieve",
]
