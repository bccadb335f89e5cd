"""Dispersion of linear surface waves: angular frequency as a function of wave number (thesis 2.4.5).

The general relation is eq. 2.22, ``ω² = (g k + σ/ρ k³) tanh(k d)``; with no surface tension and
infinite depth it reduces to the deep-water relation of eq. 2.23, ``ω² = g k``, the default. All
functions are NumPy (float64, host side); the ocean tabulates ω on its grid once and uploads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_NEWTON_STEPS = 60
"""Upper bound on Newton iterations when inverting ω(k); the relation is smooth and monotonic."""
_NEWTON_RTOL = 1e-13
"""Relative step size at which the inversion of ω(k) counts as converged."""


@dataclass(frozen=True)
class DispersionConfig:
    """Constants of the dispersion relation (eq. 2.22)."""

    gravity: float = 9.81
    """g, gravitational acceleration (m/s²)."""
    depth: float | None = None
    """d, water depth (m); None means deep water (tanh(kd) = 1, eq. 2.23)."""
    surface_tension: float = 0.0
    """σ, surface tension (N/m); 0 ignores capillary waves (eq. 2.23). Clean water: ~0.074."""
    density: float = 1025.0
    """ρ, water density (kg/m³); only enters through σ/ρ."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise ValueError(f"gravity must be a positive number of m/s², got {self.gravity}")
        if self.depth is not None and not (math.isfinite(self.depth) and self.depth > 0):
            raise ValueError(
                f"depth must be a positive number of metres or None (deep water), got {self.depth}"
            )
        if not (math.isfinite(self.surface_tension) and self.surface_tension >= 0):
            raise ValueError(f"surface_tension must be >= 0 N/m, got {self.surface_tension}")
        if not (math.isfinite(self.density) and self.density > 0):
            raise ValueError(f"density must be a positive number of kg/m³, got {self.density}")

    @property
    def is_deep_water(self) -> bool:
        """True when eq. 2.23 applies exactly (no finite depth, no surface tension)."""
        return self.depth is None and self.surface_tension == 0.0


def _wavenumbers(k: np.ndarray | float) -> np.ndarray:
    k = np.asarray(k, dtype=np.float64)
    if not np.all(np.isfinite(k)) or np.any(k < 0):
        raise ValueError("wave numbers must be finite and >= 0 rad/m")
    return k


def _depth_factors(k: np.ndarray, cfg: DispersionConfig) -> tuple[np.ndarray, np.ndarray]:
    """tanh(k d) and d/dk tanh(k d) = d (1 - tanh²(k d)); (1, 0) in deep water."""
    if cfg.depth is None:
        return np.ones_like(k), np.zeros_like(k)
    th = np.tanh(k * cfg.depth)
    return th, cfg.depth * (1.0 - th * th)


def angular_frequency(
    k: np.ndarray | float, cfg: DispersionConfig = DispersionConfig()
) -> np.ndarray:
    """ω(k) in rad/s for wave numbers ``k`` >= 0 in rad/m (eq. 2.22; eq. 2.23 by default)."""
    k = _wavenumbers(k)
    th, _ = _depth_factors(k, cfg)
    capillary = cfg.surface_tension / cfg.density
    return np.sqrt((cfg.gravity * k + capillary * k**3) * th)  # eq. 2.22


def group_velocity(k: np.ndarray | float, cfg: DispersionConfig = DispersionConfig()) -> np.ndarray:
    """dω/dk in m/s for wave numbers ``k`` > 0 (analytic derivative of eq. 2.22)."""
    k = _wavenumbers(k)
    if np.any(k == 0):
        raise ValueError("group velocity needs k > 0 (it is unbounded at k = 0 in deep water)")
    th, dth = _depth_factors(k, cfg)
    capillary = cfg.surface_tension / cfg.density
    restoring = cfg.gravity * k + capillary * k**3
    omega = np.sqrt(restoring * th)
    return ((cfg.gravity + 3.0 * capillary * k**2) * th + restoring * dth) / (2.0 * omega)


def phase_speed(k: np.ndarray | float, cfg: DispersionConfig = DispersionConfig()) -> np.ndarray:
    """ω/k in m/s for wave numbers ``k`` > 0."""
    k = _wavenumbers(k)
    if np.any(k == 0):
        raise ValueError("phase speed needs k > 0")
    return angular_frequency(k, cfg) / k


def wavenumber(omega: np.ndarray | float, cfg: DispersionConfig = DispersionConfig()) -> np.ndarray:
    """Inverse of :func:`angular_frequency`: k in rad/m for ω >= 0 in rad/s.

    Deep water is the closed form k = ω²/g; otherwise Newton's method from the deep-water guess
    (ω(k) is strictly increasing for every configuration allowed by :class:`DispersionConfig`).
    """
    omega = np.asarray(omega, dtype=np.float64)
    if not np.all(np.isfinite(omega)) or np.any(omega < 0):
        raise ValueError("angular frequencies must be finite and >= 0 rad/s")
    k = omega**2 / cfg.gravity  # eq. 2.23 inverted
    if cfg.is_deep_water:
        return k
    if cfg.depth is not None:
        # Shallow water is slower than deep water: start from the larger of both limits' k.
        k = np.maximum(k, omega / math.sqrt(cfg.gravity * cfg.depth))
    positive = omega > 0
    k = np.where(positive, k, 0.0)
    for _ in range(_NEWTON_STEPS):
        kk = np.where(positive, k, 1.0)
        residual = angular_frequency(kk, cfg) - omega
        step = np.where(positive, residual / group_velocity(kk, cfg), 0.0)
        k = np.maximum(k - step, 0.5 * k)
        if np.all(np.abs(step) <= _NEWTON_RTOL * np.maximum(k, 1e-300)):
            return k
    raise RuntimeError("wavenumber(): Newton iteration did not converge")
