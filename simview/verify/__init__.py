"""Keypoint verification of retrieved instances (ALIKED/DISK + LightGlue + RANSAC).

:mod:`simview.verify.keypoints` extracts and matches local features (torch, imported lazily);
:mod:`simview.verify.rerank` re-ranks a retrieval's top instances by a documented combination of
the global cosine score and the inlier count, and ranks by inliers alone (the matching-only
baseline of GOAT / Mod-IIN); :mod:`simview.verify.selective` re-ranks only unsure queries with a
combination fitted on the memory's own views (:mod:`simview.verify.calibrate`, docs/verify.md).
"""

from simview.verify.rerank import (
    VerifiedInstance,
    VerifiedRanking,
    VerifyConfig,
    combined_score,
    keypoint_rankings,
    rerank,
    verify_rankings,
)
from simview.verify.selective import SelectiveAnswer, SelectiveVerifier, StoredViews

__all__ = [
    "SelectiveAnswer",
    "SelectiveVerifier",
    "StoredViews",
    "VerifiedInstance",
    "VerifiedRanking",
    "VerifyConfig",
    "combined_score",
    "keypoint_rankings",
    "rerank",
    "verify_rankings",
]
