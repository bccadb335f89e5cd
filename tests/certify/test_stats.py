"""Wilson score interval against scipy's binomtest(...).proportion_ci(method='wilson')."""

import pytest
from scipy.stats import binomtest

from certify import wilson_interval


@pytest.mark.parametrize("k,n", [(12425, 12471), (0, 10), (10, 10), (1, 1), (3, 7), (50, 100)])
@pytest.mark.parametrize("confidence", [0.95, 0.99, 0.8])
def test_matches_scipy(k, n, confidence):
    ref = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    low, high = wilson_interval(k, n, confidence)
    assert low == pytest.approx(ref.low, abs=1e-12)
    assert high == pytest.approx(ref.high, abs=1e-12)


def test_thesis_reliability_run():
    low, high = wilson_interval(12425, 12471)  # sec. 4.3: 99.63 %
    assert low < 12425 / 12471 < high
    assert 0.995 < low and high < 0.998


def test_bad_input():
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)
    with pytest.raises(ValueError, match="trials"):
        wilson_interval(0, 0)
    with pytest.raises(ValueError, match="confidence"):
        wilson_interval(1, 2, 1.0)
    with pytest.raises(ValueError, match="integers"):
        wilson_interval(1.5, 2)
