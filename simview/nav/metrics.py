"""InstanceImageNav success and SPL (Anderson et al., 2018; Krantz et al., 2022).

Success: the robot stopped within ``success_distance`` (1.0 m) of the goal object's surface and the
object is visible from there. SPL = S · ℓ / max(p, ℓ), with ℓ the shortest-path length from the
start to the goal region and p the length of the path the robot took.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def spl(success: bool, shortest: float, taken: float) -> float:
    """Success weighted by path length for one episode.

    Args:
        success: whether the episode succeeded.
        shortest: geodesic shortest-path length in metres (≥ 0).
        taken: length of the path the robot took in metres (≥ 0).
    """
    if shortest < 0 or taken < 0:
        raise ValueError("path lengths must be non-negative")
    if not success:
        return 0.0
    denom = max(taken, shortest)
    return 1.0 if denom == 0 else shortest / denom


def summarise(
    successes: Sequence[bool], spls: Sequence[float], final_dist: Sequence[float]
) -> dict[str, float]:
    """Mean success rate, SPL and final distance to the goal over episodes."""
    n = len(successes)
    if n == 0:
        return {
            "episodes": 0,
            "success": float("nan"),
            "spl": float("nan"),
            "final_distance": float("nan"),
        }
    return {
        "episodes": n,
        "success": float(np.mean(np.asarray(successes, dtype=float))),
        "spl": float(np.mean(spls)),
        "final_distance": float(np.mean(final_dist)),
    }
