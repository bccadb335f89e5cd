"""Dispersion relation (eqs. 2.22-2.23) against closed forms and textbook limits."""

import math

import numpy as np
import pytest
from scipy import optimize

from taichi_ocean.dispersion import (
    DispersionConfig,
    angular_frequency,
    group_velocity,
    phase_speed,
    wavenumber,
)

G = 9.81
K = np.geomspace(1e-3, 1e3, 61)


def test_deep_water_is_sqrt_gk():
    np.testing.assert_allclose(angular_frequency(K), np.sqrt(G * K), rtol=1e-14)
    np.testing.assert_allclose(phase_speed(K), np.sqrt(G / K), rtol=1e-14)
    # Deep-water group velocity is half the phase speed.
    np.testing.assert_allclose(group_velocity(K), 0.5 * np.sqrt(G / K), rtol=1e-12)


def test_finite_depth_tanh_form_and_limits():
    depth = 7.0
    cfg = DispersionConfig(depth=depth)
    np.testing.assert_allclose(
        angular_frequency(K, cfg), np.sqrt(G * K * np.tanh(K * depth)), rtol=1e-14
    )
    shallow = K[K * depth < 1e-2]
    np.testing.assert_allclose(phase_speed(shallow, cfg), math.sqrt(G * depth), rtol=1e-4)
    deep = K[K * depth > 20]
    np.testing.assert_allclose(phase_speed(deep, cfg), np.sqrt(G / deep), rtol=1e-12)


def test_capillary_gravity_minimum_phase_speed():
    # Clean fresh water: the slowest capillary-gravity wave has c_min = (4 g σ / ρ)^(1/4) at
    # k = sqrt(ρ g / σ) (about 0.23 m/s at a 1.7 cm wavelength).
    sigma, rho = 0.0728, 1000.0
    cfg = DispersionConfig(surface_tension=sigma, density=rho)
    res = optimize.minimize_scalar(
        lambda lk: float(phase_speed(math.exp(lk), cfg)), bracket=(math.log(50.0), math.log(2000.0))
    )
    assert math.exp(res.x) == pytest.approx(math.sqrt(rho * G / sigma), rel=1e-4)
    assert res.fun == pytest.approx((4 * G * sigma / rho) ** 0.25, rel=1e-8)
    assert res.fun == pytest.approx(0.231, abs=0.001)
    np.testing.assert_allclose(
        angular_frequency(K, cfg) ** 2, G * K + sigma / rho * K**3, rtol=1e-13
    )


@pytest.mark.parametrize(
    "cfg",
    [
        DispersionConfig(),
        DispersionConfig(depth=3.0),
        DispersionConfig(depth=40.0, surface_tension=0.074),
    ],
)
def test_group_velocity_is_derivative_and_inverse_round_trips(cfg):
    k = np.geomspace(1e-2, 1e2, 25)
    h = 1e-6 * k
    numeric = (angular_frequency(k + h, cfg) - angular_frequency(k - h, cfg)) / (2 * h)
    np.testing.assert_allclose(group_velocity(k, cfg), numeric, rtol=1e-7)
    np.testing.assert_allclose(wavenumber(angular_frequency(k, cfg), cfg), k, rtol=1e-11)
    assert wavenumber(0.0, cfg) == 0.0


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="depth"):
        DispersionConfig(depth=-1.0)
    with pytest.raises(ValueError, match="surface_tension"):
        DispersionConfig(surface_tension=-0.1)
    with pytest.raises(ValueError, match="wave numbers"):
        angular_frequency(np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match="k > 0"):
        group_velocity(0.0)
