"""Confidence intervals for success rates (reliability runs, thesis sec. 4.3: 12425 of 12471)."""

from __future__ import annotations

import math
from statistics import NormalDist

DEFAULT_CONFIDENCE = 0.95
"""Two-sided confidence level of :func:`wilson_interval`."""


def wilson_interval(
    successes: int, trials: int, confidence: float = DEFAULT_CONFIDENCE
) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion, without continuity correction.

    With p̂ = k/n and z the two-sided normal quantile::

        centre = (p̂ + z²/2n) / (1 + z²/n),   half = z √(p̂(1-p̂)/n + z²/4n²) / (1 + z²/n)

    It stays inside [0, 1] and keeps its coverage near 0 and 1, where the normal (Wald) interval
    collapses, which matters for success rates like 99.6 %.

    Raises:
        ValueError: unless 0 <= successes <= trials, trials >= 1 and 0 < confidence < 1.
    """
    if (
        isinstance(successes, bool)
        or isinstance(trials, bool)
        or int(successes) != successes
        or int(trials) != trials
    ):
        raise ValueError(f"successes and trials must be integers, got {successes!r}, {trials!r}")
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes}/{trials}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    n, p = float(trials), successes / trials
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)
