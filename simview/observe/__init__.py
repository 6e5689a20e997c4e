"""Observe: free-space map, exploration points, crops, observation and query tables (no torch)."""

from simview.observe.crops import CropConfig, Detection, crop_square, detect, mask_boxes, square_box
from simview.observe.explore import ExploreConfig, ExploreResult, exploration_points, explore
from simview.observe.freespace import FreeSpace, FreeSpaceConfig, compute_free_space
from simview.observe.queries import QueryConfig, make_queries
from simview.observe.table import (
    OBS_SCHEMA,
    QUERY_SCHEMA,
    ObservationRecord,
    ObservationWriter,
    read_table,
    write_table,
)

__all__ = [
    "OBS_SCHEMA",
    "QUERY_SCHEMA",
    "CropConfig",
    "Detection",
    "ExploreConfig",
    "ExploreResult",
    "FreeSpace",
    "FreeSpaceConfig",
    "ObservationRecord",
    "ObservationWriter",
    "QueryConfig",
    "compute_free_space",
    "crop_square",
    "detect",
    "exploration_points",
    "explore",
    "make_queries",
    "mask_boxes",
    "read_table",
    "square_box",
    "write_table",
]
