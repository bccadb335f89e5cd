"""Wave spectra against the published Pierson-Moskowitz / JONSWAP formulas and quadrature."""

import math

import numpy as np
import pytest
from scipy import integrate, optimize

from taichi_ocean.dispersion import DispersionConfig
from taichi_ocean.spectra import (
    Jonswap,
    PiersonMoskowitz,
    SpectrumConfig,
    Tessendorf,
    spectrum_from_wind,
)

G = 9.81


def pm_reference(omega, u):
    """Pierson & Moskowitz (1964), U at 19.5 m: S = 8.1e-3 g² ω⁻⁵ exp(-0.74 (g/(U ω))⁴)."""
    return 8.1e-3 * G**2 / omega**5 * np.exp(-0.74 * (G / (u * omega)) ** 4)


def _argmax(fn, lo, hi):
    return optimize.minimize_scalar(
        lambda w: -float(fn(w)), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}
    ).x


def _omega_integral(fn):
    return integrate.quad(lambda w: float(fn(w)), 1e-3, 50.0, limit=400, points=[0.5, 1, 2])[0]


@pytest.mark.parametrize("u", [5.0, 8.0, 12.0, 20.0])
def test_pierson_moskowitz_hs_and_peak(u):
    pm = PiersonMoskowitz(u)
    w = np.linspace(0.2, 4.0, 50)
    np.testing.assert_allclose(pm.frequency_density(w), pm_reference(w, u), rtol=1e-12)
    # Textbook: Hs = 0.21 U²/g (rounded), ω_p = 0.877 g/U (rounded).
    assert pm.significant_wave_height() == pytest.approx(0.21 * u**2 / G, rel=0.01)
    assert 4 * math.sqrt(_omega_integral(pm.frequency_density)) == pytest.approx(
        pm.significant_wave_height(), rel=1e-6
    )
    assert pm.peak_frequency == pytest.approx(0.877 * G / u, rel=1e-3)
    assert _argmax(pm.frequency_density, 0.1, 5.0) == pytest.approx(pm.peak_frequency, rel=1e-6)


@pytest.mark.parametrize("u", [8.0, 12.0])
def test_calibrated_tessendorf_is_pierson_moskowitz_in_deep_water(u):
    tess = Tessendorf.from_wind(u)
    w = np.linspace(0.2, 4.0, 50)
    np.testing.assert_allclose(
        tess.frequency_density(w, DispersionConfig()), pm_reference(w, u), rtol=1e-10
    )
    assert tess.significant_wave_height() == pytest.approx(0.21 * u**2 / G, rel=0.01)
    assert tess.peak_frequency == pytest.approx(0.877 * G / u, rel=1e-3)


def test_tessendorf_thesis_length_and_amplitude_override():
    u, a = 10.0, 3e-3
    tess = Tessendorf.from_wind(u, SpectrumConfig(tessendorf_beta=1.0), G, amplitude=a)
    assert tess.length == pytest.approx(u**2 / G)  # eq. 2.25: exp(-(g²/v⁴)/k²)
    k = np.geomspace(1e-3, 10, 40)
    np.testing.assert_allclose(
        tess.wavenumber_density(k), a * np.exp(-(G**2) / u**4 / k**2) / k**3, rtol=1e-13
    )
    quad = integrate.quad(lambda kk: float(tess.wavenumber_density(kk)), 0, np.inf, limit=400)[0]
    assert tess.variance() == pytest.approx(quad, rel=1e-8)
    peak = _argmax(lambda w: tess.frequency_density(w, DispersionConfig()), 0.1, 5.0)
    assert peak == pytest.approx(tess.peak_frequency, rel=1e-6)


def test_jonswap_gamma_one_is_pierson_moskowitz():
    u = 10.0
    pm = PiersonMoskowitz(u)
    j = Jonswap(pm.significant_wave_height(), pm.peak_frequency, gamma=1.0)
    w = np.linspace(0.2, 4.0, 50)
    np.testing.assert_allclose(j.frequency_density(w), pm_reference(w, u), rtol=1e-6)


def test_jonswap_peak_and_variance():
    hs, wp, gamma = 3.0, 0.7, 3.3
    j = Jonswap(hs, wp, gamma=gamma)
    assert _argmax(j.frequency_density, 0.3, 2.0) == pytest.approx(wp, rel=1e-4)
    assert 16 * _omega_integral(j.frequency_density) == pytest.approx(hs**2, rel=1e-6)
    # DNV-RP-C205 closed form of the same spectrum: (5/16) Hs² ω_p⁴ (1 - 0.287 ln γ) ω⁻⁵ ...
    w = np.linspace(0.3, 3.0, 30)
    sigma = np.where(w <= wp, 0.07, 0.09)
    peak_factor = gamma ** np.exp(-((w - wp) ** 2) / (2 * sigma**2 * wp**2))
    dnv = (
        5
        / 16
        * hs**2
        * wp**4
        * (1 - 0.287 * math.log(gamma))
        / w**5
        * np.exp(-1.25 * (wp / w) ** 4)
        * peak_factor
    )
    np.testing.assert_allclose(j.frequency_density(w), dnv, rtol=0.02)
    from_wind = Jonswap.from_wind(10.0)
    assert from_wind.hs == pytest.approx(PiersonMoskowitz(10.0).significant_wave_height())


@pytest.mark.parametrize("name", ["tessendorf", "pierson-moskowitz", "jonswap"])
@pytest.mark.parametrize("cfg", [DispersionConfig(), DispersionConfig(depth=15.0)])
def test_wavenumber_density_keeps_the_variance(name, cfg):
    spec = spectrum_from_wind(name, 9.0)
    quad = integrate.quad(
        lambda k: float(spec.wavenumber_density(np.array([k]), cfg)[0]),
        1e-4,
        40.0,
        limit=400,
        points=[0.05, 0.1, 0.2, 0.5],
    )[0]
    assert quad == pytest.approx(spec.variance(), rel=1e-4)


def test_bad_names_and_values():
    with pytest.raises(ValueError, match="valid options: tessendorf, pierson-moskowitz, jonswap"):
        spectrum_from_wind("phillips", 10.0)
    with pytest.raises(ValueError, match="Tessendorf A only"):
        spectrum_from_wind("jonswap", 10.0, amplitude=1.0)
    with pytest.raises(ValueError, match="wind speed"):
        PiersonMoskowitz(-1.0)
    with pytest.raises(ValueError, match="jonswap_gamma"):
        SpectrumConfig(jonswap_gamma=0.5)
