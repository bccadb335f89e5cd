"""Directional spreading functions D(ω, θ) (thesis eqs. 2.26, 2.34-2.41), normalised over θ.

θ is the angle between a wave's direction of travel and the direction the wind blows toward. Every
function here satisfies ∫_{-π}^{π} D dθ = 1 for every ω (eq. 2.24's condition), so a directional
spectrum S(ω) D(ω, θ) keeps the variance of S(ω):

* ``cos2``: |cos θ|^m / N(m), N(m) = ∫|cos θ|^m dθ = 2 sqrt(π) Γ((m+1)/2) / Γ(m/2 + 1); m = 2 is
  eq. 2.26, cos²θ/π. m is the exponent of the *spectrum*: eq. 3.21 puts |k̂·v̂|² on the amplitude,
  which is m = 4 here. Waves travel both with and against the wind.
* ``mitsuyasu`` and ``hasselmann``: Q(s) |cos(θ/2)|^(2s) (eqs. 2.34-2.35) with s(ω/ω_p) of eq. 2.36
  or eqs. 2.37-2.38.
* ``donelan-banner``: β/(2 tanh(βπ)) sech²(βθ) with β(ω/ω_p) of eqs. 2.39-2.41.

All functions take NumPy arrays: ``theta`` (rad), ``omega_ratio`` = ω/ω_p and ``u_over_cp`` = U ω_p/g
(the inverse wave age at the peak; Mitsuyasu and Hasselmann depend on it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

# Empirical coefficients of the published fits, named after their equations.
MITSUYASU_S_PEAK = 11.5  # eq. 2.36
MITSUYASU_AGE_POWER = -2.5  # eq. 2.36
MITSUYASU_LOW_POWER = 5.0  # eq. 2.36, ω <= ω_p
MITSUYASU_HIGH_POWER = -2.5  # eq. 2.36, ω > ω_p
HASSELMANN_S_LOW = 6.97  # eq. 2.37
HASSELMANN_LOW_POWER = 4.06  # eq. 2.37
HASSELMANN_S_HIGH = 9.77  # eq. 2.37
HASSELMANN_MU0 = -2.33  # eq. 2.38
HASSELMANN_MU_SLOPE = -1.45  # eq. 2.38
HASSELMANN_AGE_REF = 1.17  # eq. 2.38
DB_LOW_COEFF, DB_LOW_POWER = 2.61, 1.3  # eq. 2.40, ω/ω_p < 0.95
DB_MID_COEFF, DB_MID_POWER = 2.28, -1.3  # eq. 2.40, 0.95 <= ω/ω_p < 1.6
DB_LOW_EDGE, DB_HIGH_EDGE = 0.95, 1.6  # eq. 2.40 band edges
DB_EPS0, DB_EPS1, DB_EPS_POWER = -0.4, 0.8393, -0.567  # eq. 2.41
_BETA_FLOOR = 1e-12
"""Below this sech² width the Donelan-Banner form is isotropic to double precision (β→0 limit)."""


@dataclass(frozen=True)
class SpreadingConfig:
    """Free parameters of the spreading functions."""

    cos_exponent: float = 2.0
    """m of the ``cos2`` family |cos θ|^m (dimensionless); 2 is eq. 2.26."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cos_exponent) and self.cos_exponent > 0):
            raise ValueError(f"cos_exponent must be a positive number, got {self.cos_exponent}")


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """θ mapped to [-π, π)."""
    return (np.asarray(theta, dtype=np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def cos_power_norm(m: float) -> float:
    """N(m) = ∫_{-π}^{π} |cos θ|^m dθ = 2 sqrt(π) Γ((m+1)/2) / Γ(m/2 + 1); N(2) = π (eq. 2.26)."""
    log_ratio = math.lgamma((m + 1.0) / 2.0) - math.lgamma(m / 2.0 + 1.0)
    return 2.0 * math.sqrt(math.pi) * math.exp(log_ratio)


def cos2(theta, omega_ratio, u_over_cp, cfg: SpreadingConfig = SpreadingConfig()) -> np.ndarray:
    """Positive cosine power |cos θ|^m / N(m) (eq. 2.26 for m = 2); independent of ω."""
    theta = np.asarray(theta, dtype=np.float64)
    return np.abs(np.cos(theta)) ** cfg.cos_exponent / cos_power_norm(cfg.cos_exponent)


def half_angle_cos(theta, s) -> np.ndarray:
    """Q(s) |cos(θ/2)|^(2s) with Q(s) = 2^(2s-1) Γ(s+1)² / (π Γ(2s+1)) (eqs. 2.34-2.35)."""
    theta, s = np.broadcast_arrays(
        np.asarray(theta, dtype=np.float64), np.asarray(s, dtype=np.float64)
    )
    log_q = (
        (2.0 * s - 1.0) * math.log(2.0)
        + 2.0 * gammaln(s + 1.0)
        - math.log(math.pi)
        - gammaln(2.0 * s + 1.0)
    )  # eq. 2.35 in logs: Γ overflows for the large s near the peak
    return np.exp(log_q) * np.abs(np.cos(wrap_angle(theta) / 2.0)) ** (2.0 * s)


def mitsuyasu_s(omega_ratio, u_over_cp) -> np.ndarray:
    """Mitsuyasu's shaping factor s (eq. 2.36)."""
    r = np.asarray(omega_ratio, dtype=np.float64)
    peak = MITSUYASU_S_PEAK * u_over_cp**MITSUYASU_AGE_POWER
    return np.where(
        r <= 1.0, peak * r**MITSUYASU_LOW_POWER, peak * np.maximum(r, 1.0) ** MITSUYASU_HIGH_POWER
    )


def hasselmann_s(omega_ratio, u_over_cp) -> np.ndarray:
    """Hasselmann's shaping factor s (eqs. 2.37-2.38)."""
    r = np.asarray(omega_ratio, dtype=np.float64)
    s_h = HASSELMANN_MU0 + HASSELMANN_MU_SLOPE * (u_over_cp - HASSELMANN_AGE_REF)  # eq. 2.38
    return np.where(
        r <= 1.0,
        HASSELMANN_S_LOW * r**HASSELMANN_LOW_POWER,
        HASSELMANN_S_HIGH * np.maximum(r, 1.0) ** s_h,
    )


def mitsuyasu(
    theta, omega_ratio, u_over_cp, cfg: SpreadingConfig = SpreadingConfig()
) -> np.ndarray:
    """Mitsuyasu spreading (eqs. 2.34-2.36)."""
    return half_angle_cos(theta, mitsuyasu_s(omega_ratio, u_over_cp))


def hasselmann(
    theta, omega_ratio, u_over_cp, cfg: SpreadingConfig = SpreadingConfig()
) -> np.ndarray:
    """Hasselmann spreading (eqs. 2.34-2.35 with s of eqs. 2.37-2.38)."""
    return half_angle_cos(theta, hasselmann_s(omega_ratio, u_over_cp))


def donelan_banner_beta(omega_ratio) -> np.ndarray:
    """Donelan-Banner width parameter β_s (eqs. 2.40-2.41)."""
    r = np.asarray(omega_ratio, dtype=np.float64)
    # Each branch is evaluated on its own band (clipped), so no branch overflows outside it.
    high = np.maximum(r, DB_HIGH_EDGE)
    eps = DB_EPS0 + DB_EPS1 * np.exp(DB_EPS_POWER * np.log(high**2))  # eq. 2.41
    return np.where(
        r < DB_LOW_EDGE,
        DB_LOW_COEFF * r**DB_LOW_POWER,
        np.where(
            r < DB_HIGH_EDGE,
            DB_MID_COEFF * np.clip(r, DB_LOW_EDGE, DB_HIGH_EDGE) ** DB_MID_POWER,
            10.0**eps,
        ),
    )  # eq. 2.40


def donelan_banner(
    theta, omega_ratio, u_over_cp=None, cfg: SpreadingConfig = SpreadingConfig()
) -> np.ndarray:
    """Donelan-Banner spreading β/(2 tanh(βπ)) sech²(βθ) (eq. 2.39), θ wrapped to [-π, π)."""
    theta, beta = np.broadcast_arrays(wrap_angle(theta), donelan_banner_beta(omega_ratio))
    beta = np.maximum(beta, _BETA_FLOOR)
    return beta / (2.0 * np.tanh(beta * np.pi)) / np.cosh(beta * theta) ** 2


SPREADINGS: dict[str, Callable[..., np.ndarray]] = {
    "cos2": cos2,
    "mitsuyasu": mitsuyasu,
    "hasselmann": hasselmann,
    "donelan-banner": donelan_banner,
}
"""Spreading name -> D(theta, omega_ratio, u_over_cp, cfg)."""


def get_spreading(name: str) -> Callable[..., np.ndarray]:
    """The spreading function called ``name``; ValueError listing the valid names otherwise."""
    try:
        return SPREADINGS[name]
    except KeyError:
        raise ValueError(
            f"unknown spreading {name!r}; valid options: {', '.join(SPREADINGS)}"
        ) from None
