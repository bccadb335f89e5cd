"""Geodesy at the CAN boundary: WGS-84 lat/lon <-> local ENU metres, compass <-> ENU angles.

The drive loop works in a local East-North-Up tangent plane (x east, y north, metres) anchored at a
route's first waypoint; position fixes arrive as WGS-84 latitude/longitude (PGN 129025). The plane is
the exact local tangent plane: geodetic -> ECEF -> rotation into ENU at the origin. Points are taken
on the ellipsoid (height 0, the sea surface to within the geoid undulation, which only shifts the
origin), and the up component, -d²/2R at distance d, is dropped.

Angles: NMEA 2000 headings and courses are compass angles, clockwise from north; the world frame's
yaw is counter-clockwise from east. :func:`compass_to_enu_yaw` and :func:`enu_yaw_to_compass` are
the one place where one becomes the other.
"""

from __future__ import annotations

import math

import numpy as np

from taichi_ocean import units

WGS84_A = 6378137.0
"""WGS-84 semi-major axis, m (defining constant)."""
WGS84_F = 1.0 / 298.257223563
"""WGS-84 flattening (defining constant)."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared of WGS-84."""

_RAD_PER_DEG = units.deg_to_rad(1.0)
# ecef_to_geodetic's fixed-point iteration gains a factor ~e² (~1/150) per step: 8 steps take the
# first guess's ~1e-2 rad error well below double precision for any point near the ellipsoid.
_GEODETIC_ITERATIONS = 8
# to_latlon solves for the up offset that puts a plane point on the ellipsoid; each step shrinks the
# height error by ~(d/R)², so 4 steps are exact to rounding for any d up to hundreds of km.
_SURFACE_ITERATIONS = 4


def geodetic_to_ecef(lat_deg, lon_deg, height_m=0.0) -> np.ndarray:
    """WGS-84 latitude, longitude (degrees) and ellipsoidal height (m) to ECEF (..., 3) metres."""
    lat = np.asarray(lat_deg, dtype=float) * _RAD_PER_DEG
    lon = np.asarray(lon_deg, dtype=float) * _RAD_PER_DEG
    h = np.asarray(height_m, dtype=float)
    sin_lat = np.sin(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)  # prime-vertical radius of curvature
    return np.stack(
        (
            (n + h) * np.cos(lat) * np.cos(lon),
            (n + h) * np.cos(lat) * np.sin(lon),
            (n * (1.0 - WGS84_E2) + h) * sin_lat,
        ),
        axis=-1,
    )


def ecef_to_geodetic(ecef) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF (..., 3) metres to WGS-84 (latitude deg, longitude deg, height m); valid near the
    surface, poles included."""
    xyz = np.asarray(ecef, dtype=float)
    x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1.0 - WGS84_E2))
    for _ in range(_GEODETIC_ITERATIONS):
        n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(lat) ** 2)
        lat = np.arctan2(z + WGS84_E2 * n * np.sin(lat), p)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * sin_lat**2)
    height = p * cos_lat + z * sin_lat - WGS84_A**2 / n  # robust at the poles (no 1/cos)
    return lat / _RAD_PER_DEG, np.arctan2(y, x) / _RAD_PER_DEG, height


class LocalTangentPlane:
    """East-North-Up plane tangent to the WGS-84 ellipsoid at an origin (degrees)."""

    def __init__(self, origin_lat_deg: float, origin_lon_deg: float) -> None:
        if not (math.isfinite(origin_lat_deg) and -90.0 <= origin_lat_deg <= 90.0):
            raise ValueError(f"origin latitude {origin_lat_deg} outside [-90, 90]")
        if not (math.isfinite(origin_lon_deg) and -180.0 <= origin_lon_deg <= 180.0):
            raise ValueError(f"origin longitude {origin_lon_deg} outside [-180, 180]")
        self.origin = (float(origin_lat_deg), float(origin_lon_deg))
        lat, lon = origin_lat_deg * _RAD_PER_DEG, origin_lon_deg * _RAD_PER_DEG
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        # rows: east, north, up unit vectors in ECEF
        self._rotation = np.array(
            [[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]]
        )
        self._origin_ecef = geodetic_to_ecef(lat_deg=origin_lat_deg, lon_deg=origin_lon_deg)

    def to_enu(self, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """Latitude, longitude (degrees; scalars or arrays) to plane (x east, y north) metres."""
        d = geodetic_to_ecef(lat_deg, lon_deg) - self._origin_ecef
        enu = d @ self._rotation.T
        return enu[..., 0], enu[..., 1]

    def to_latlon(self, x_m, y_m) -> tuple[np.ndarray, np.ndarray]:
        """Plane (x east, y north) metres to the latitude, longitude (degrees) of the point on the
        ellipsoid that :meth:`to_enu` maps there."""
        x, y = np.broadcast_arrays(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))
        up = np.zeros_like(x)
        for _ in range(_SURFACE_ITERATIONS):
            ecef = self._origin_ecef + np.stack((x, y, up), axis=-1) @ self._rotation
            lat, lon, height = ecef_to_geodetic(ecef)
            up = up - height  # the local up is nearly the ellipsoid normal there
        return lat, lon


def wrap_to_pi(angle):
    """Angle(s) in rad wrapped to [-π, π)."""
    return np.mod(np.asarray(angle, dtype=float) + math.pi, 2.0 * math.pi) - math.pi


def compass_to_enu_yaw(heading):
    """Compass heading (rad, clockwise from north) to ENU yaw (rad, counter-clockwise from east),
    in [-π, π)."""
    return wrap_to_pi(0.5 * math.pi - np.asarray(heading, dtype=float))


def enu_yaw_to_compass(yaw):
    """ENU yaw (rad, counter-clockwise from east) to compass heading (rad, clockwise from north),
    in [0, 2π)."""
    heading = np.mod(0.5 * math.pi - np.asarray(yaw, dtype=float), 2.0 * math.pi)
    # np.mod can return 2π itself for a tiny negative argument
    return np.where(heading >= 2.0 * math.pi, 0.0, heading)


def compass_rate_to_yaw_rate(rate):
    """NMEA rate of turn (rad/s, positive turning to starboard, i.e. clockwise seen from above) to
    the ENU yaw rate about +z (rad/s, positive counter-clockwise); the map is its own inverse."""
    return -np.asarray(rate, dtype=float)
