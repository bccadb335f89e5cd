"""The autopilot evaluation standard of thesis section 5.4: track score (eq. 5.1, 5.2) and tier (Table 5.1).

A certification drives three tracks (turn angles 6°, 19° and 26°, i.e. angle spans 12°, 38°, 52°)
at high disturbance; each gives a score from its mean velocity relative to the target and its mean
and max |CTE|, the three are summed, and the sum sets the tier. Scoring the thesis's own AP (Table
4.1, high disturbance, v_target = max speed) gives 55.73, tier 2.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class ScoreStandard:
    """Constants of the standard (thesis sec. 5.4); the defaults are the thesis's."""

    cte_mean_scale_m: float = 5.0
    """Mean |CTE| at which a track scores zero, m (eqs. 5.1, 5.2)."""
    cte_max_scale_m: float = 10.0
    """Max |CTE| at which a track scores zero, m (eqs. 5.1, 5.2)."""
    velocity_offset: float = 1.045
    """Velocity factor at v_mean = v_target, dimensionless (eq. 5.1)."""
    velocity_deviation_limit: float = 0.5
    """|1 - v_mean/v_target| at which a track scores zero, dimensionless (eq. 5.2)."""
    tier_upper_bounds: tuple[float, ...] = (25.0, 65.0, 85.0, 95.0)
    """Scores below which tiers 1, 2, 3, 4 apply; tier 5 at and above the last (Table 5.1)."""
    track_angles_deg: tuple[float, ...] = (6.0, 19.0, 26.0)
    """Turn angles of the three certification tracks, deg (sec. 5.4)."""

    def __post_init__(self) -> None:
        bounds = self.tier_upper_bounds
        if any(b <= a for a, b in zip(bounds, bounds[1:])) or bounds[0] <= 0:
            raise ValueError(f"tier_upper_bounds must be positive and increasing, got {bounds}")


THESIS_STANDARD = ScoreStandard()
"""The standard as the thesis defines it."""


def _check(name: str, value: float, minimum: float = 0.0) -> float:
    value = float(value)
    if not math.isfinite(value) or value < minimum:
        raise ValueError(f"{name} must be a finite number >= {minimum}, got {value}")
    return value


def track_score(
    angle_deg: float,
    velocity_ratio: float,
    cte_mean_m: float,
    cte_max_m: float,
    standard: ScoreStandard = THESIS_STANDARD,
) -> float:
    """Score of one track (eq. 5.1), zero when a condition of eq. 5.2 holds.

    Args:
        angle_deg: the track's turn angle (half its angle span), deg: 6, 19 or 26.
        velocity_ratio: v_mean / v_target, dimensionless.
        cte_mean_m: mean |CTE| over the run, m.
        cte_max_m: max |CTE| over the run, m (not below the mean).

    Raises:
        ValueError: for a negative, non-finite or inconsistent argument (naming it).
    """
    angle = _check("angle_deg", angle_deg)
    ratio = _check("velocity_ratio", velocity_ratio)
    mean = _check("cte_mean_m", cte_mean_m)
    peak = _check("cte_max_m", cte_max_m)
    if peak < mean:
        raise ValueError(f"cte_max_m ({peak}) is below cte_mean_m ({mean})")
    s = standard
    deviation = abs(1.0 - ratio)
    if (
        mean >= s.cte_mean_scale_m
        or peak >= s.cte_max_scale_m
        or deviation >= s.velocity_deviation_limit
    ):  # eq. 5.2
        return 0.0
    return (
        2.0
        * angle
        * (s.cte_mean_scale_m - mean)
        / s.cte_mean_scale_m  # eq. 5.1
        * (s.cte_max_scale_m - peak)
        / s.cte_max_scale_m
        * (s.velocity_offset - deviation)
    )


def total_score(
    tracks: Iterable[tuple[float, float, float, float]], standard: ScoreStandard = THESIS_STANDARD
) -> float:
    """Sum of :func:`track_score` over ``(angle_deg, velocity_ratio, cte_mean_m, cte_max_m)`` rows."""
    return sum(track_score(*row, standard=standard) for row in tracks)


def max_score(standard: ScoreStandard = THESIS_STANDARD) -> float:
    """The theoretical maximum: every track at v_target with zero CTE (106.59 for the thesis)."""
    return sum(2.0 * a * standard.velocity_offset for a in standard.track_angles_deg)


def tier(score: float, standard: ScoreStandard = THESIS_STANDARD) -> int:
    """Tier 0-5 of a total score (Table 5.1): 0 only for a score of 0, 5 from the last bound up."""
    value = _check("score", score)
    if value == 0.0:
        return 0
    for level, bound in enumerate(standard.tier_upper_bounds, start=1):
        if value < bound:
            return level
    return len(standard.tier_upper_bounds) + 1
