"""Spreading functions integrate to one over direction (eq. 2.24's condition) by quadrature."""

import math

import numpy as np
import pytest
from scipy import integrate

from taichi_ocean.spreading import (
    SPREADINGS,
    SpreadingConfig,
    cos2,
    donelan_banner_beta,
    get_spreading,
    hasselmann_s,
    mitsuyasu_s,
)

RATIOS = [0.3, 0.7, 0.95, 1.0, 1.3, 1.6, 2.5, 5.0]
U_OVER_CP = 0.877  # fully developed Pierson-Moskowitz sea


def _integral(fn, ratio, cfg=SpreadingConfig()):
    # Adaptive quadrature, split at the peak θ = 0 where the narrow forms are sharp.
    f = lambda th: float(fn(th, ratio, U_OVER_CP, cfg))  # noqa: E731
    return sum(
        integrate.quad(f, a, b, limit=400, epsabs=1e-12, epsrel=1e-10)[0]
        for a, b in ((-math.pi, 0.0), (0.0, math.pi))
    )


@pytest.mark.parametrize("name", list(SPREADINGS))
@pytest.mark.parametrize("ratio", RATIOS)
def test_integrates_to_one(name, ratio):
    assert _integral(SPREADINGS[name], ratio) == pytest.approx(1.0, abs=1e-8)


@pytest.mark.parametrize("m", [1.0, 2.0, 3.3, 8.0])
def test_cos_power_integrates_to_one_for_any_exponent(m):
    assert _integral(cos2, 1.0, SpreadingConfig(cos_exponent=m)) == pytest.approx(1.0, abs=1e-9)


def test_cos2_is_eq_2_26():
    theta = np.linspace(-math.pi, math.pi, 101)
    np.testing.assert_allclose(
        cos2(theta, 1.0, U_OVER_CP), np.cos(theta) ** 2 / math.pi, rtol=1e-13
    )


def test_trapezoid_on_fine_grid_agrees():
    theta = np.linspace(-math.pi, math.pi, 400_001)
    for fn in SPREADINGS.values():
        for ratio in (0.8, 1.0, 2.0):
            assert np.trapezoid(fn(theta, ratio, U_OVER_CP), theta) == pytest.approx(1.0, abs=1e-6)


def test_shape_parameters_match_the_equations():
    # eq. 2.36 at the peak: s = 11.5 (ω_p U/g)^-2.5
    assert mitsuyasu_s(1.0, U_OVER_CP) == pytest.approx(11.5 * U_OVER_CP**-2.5)
    assert mitsuyasu_s(0.5, 1.0) == pytest.approx(11.5 * 0.5**5)
    assert mitsuyasu_s(2.0, 1.0) == pytest.approx(11.5 * 2.0**-2.5)
    # eqs. 2.37-2.38
    assert hasselmann_s(0.5, U_OVER_CP) == pytest.approx(6.97 * 0.5**4.06)
    assert hasselmann_s(2.0, 1.17) == pytest.approx(9.77 * 2.0**-2.33)
    # eqs. 2.40-2.41
    assert donelan_banner_beta(0.5) == pytest.approx(2.61 * 0.5**1.3)
    assert donelan_banner_beta(1.2) == pytest.approx(2.28 * 1.2**-1.3)
    eps = -0.4 + 0.8393 * math.exp(-0.567 * math.log(2.0**2))
    assert donelan_banner_beta(2.0) == pytest.approx(10**eps)


def test_mitsuyasu_and_hasselmann_peak_with_the_wind():
    theta = np.array([0.0, math.pi / 2, math.pi - 1e-9])
    for name in ("mitsuyasu", "hasselmann", "donelan-banner"):
        d = SPREADINGS[name](theta, 1.0, U_OVER_CP)
        assert d[0] > d[1] > d[2] >= 0.0


def test_unknown_name_lists_options():
    with pytest.raises(
        ValueError, match="valid options: cos2, mitsuyasu, hasselmann, donelan-banner"
    ):
        get_spreading("cosine")
    with pytest.raises(ValueError, match="cos_exponent"):
        SpreadingConfig(cos_exponent=0.0)
