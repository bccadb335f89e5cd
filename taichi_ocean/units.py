"""Unit conversions at the edges (config files, CLI, reports, CAN). Inside, everything is SI.

This is the only module that knows knots, degrees and rpm; everything else works in m/s, rad and
rad/s (or rev/s where a thrust curve is tabulated per revolution).
"""

from __future__ import annotations

import math

KNOT_M_S = 1852.0 / 3600.0
"""One international knot in m/s (1852 m per hour)."""


def knots_to_ms(knots: float) -> float:
    """Speed in knots to m/s."""
    return knots * KNOT_M_S


def ms_to_knots(ms: float) -> float:
    """Speed in m/s to knots."""
    return ms / KNOT_M_S


def deg_to_rad(deg: float) -> float:
    """Angle in degrees to radians."""
    return math.radians(deg)


def rad_to_deg(rad: float) -> float:
    """Angle in radians to degrees."""
    return math.degrees(rad)


def rpm_to_rev_s(rpm: float) -> float:
    """Shaft speed in revolutions per minute to revolutions per second."""
    return rpm / 60.0


def rev_s_to_rpm(rev_s: float) -> float:
    """Shaft speed in revolutions per second to revolutions per minute."""
    return rev_s * 60.0
