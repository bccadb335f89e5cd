"""Certification: the thesis's evaluation standard (score, tier), statistics and log review.

``track_score``, ``total_score``, ``max_score``, ``tier`` (sec. 5.4) and ``wilson_interval`` are
light and imported directly; the log review (matplotlib, mcap) lives in :mod:`certify.review`.
"""

from certify.score import THESIS_STANDARD, ScoreStandard, max_score, tier, total_score, track_score
from certify.stats import wilson_interval

__all__ = [
    "THESIS_STANDARD",
    "ScoreStandard",
    "max_score",
    "tier",
    "total_score",
    "track_score",
    "wilson_interval",
]
