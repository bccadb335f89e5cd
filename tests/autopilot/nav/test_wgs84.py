"""Geodesy against PROJ (pyproj: WGS-84 geodetic <-> ECEF, topocentric ENU) and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pyproj import Transformer

from autopilot.nav import wgs84

TO_ECEF = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


def proj_enu(origin_lat, origin_lon, lat, lon):
    """PROJ's topocentric (ENU) coordinates of points on the ellipsoid."""
    pipeline = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={origin_lat} +lon_0={origin_lon} +h_0=0"
    )
    return pipeline.transform(lon, lat, np.zeros_like(lat))


def random_geodetic(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-90, 90, n), rng.uniform(-180, 180, n), rng.uniform(-1e4, 1e4, n)


def test_ecef_closed_forms():
    b = wgs84.WGS84_A * (1.0 - wgs84.WGS84_F)  # polar semi-axis
    np.testing.assert_allclose(
        wgs84.geodetic_to_ecef(0.0, 0.0), [wgs84.WGS84_A, 0.0, 0.0], atol=1e-9
    )
    np.testing.assert_allclose(
        wgs84.geodetic_to_ecef(0.0, 90.0), [0.0, wgs84.WGS84_A, 0.0], atol=1e-9
    )
    np.testing.assert_allclose(
        wgs84.geodetic_to_ecef(90.0, 0.0, 10.0), [0.0, 0.0, b + 10.0], atol=1e-9
    )
    lat, lon, h = wgs84.ecef_to_geodetic([0.0, 0.0, -b])
    assert (lat, h) == (pytest.approx(-90.0), pytest.approx(0.0, abs=1e-6))


def test_ecef_matches_proj():
    lat, lon, h = random_geodetic(0, 2000)
    ours = wgs84.geodetic_to_ecef(lat, lon, h)
    np.testing.assert_allclose(ours, np.stack(TO_ECEF.transform(lon, lat, h), axis=-1), atol=1e-6)


def test_ecef_inverse_matches_proj():
    lat, lon, h = random_geodetic(1, 2000)
    xyz = np.stack(TO_ECEF.transform(lon, lat, h), axis=-1)
    got_lat, got_lon, got_h = wgs84.ecef_to_geodetic(xyz)
    np.testing.assert_allclose(got_lat, lat, atol=1e-10)
    np.testing.assert_allclose(got_h, h, atol=1e-6)
    # longitude is undefined at the poles; elsewhere compare on the circle
    away = np.abs(lat) < 89.999
    np.testing.assert_allclose(np.cos(np.radians(got_lon - lon))[away], 1.0, atol=1e-15)


@pytest.mark.parametrize(
    "origin", [(57.7, 11.9), (0.0, 0.0), (-33.9, 151.2), (78.2, 15.6), (10.0, 179.99)]
)
def test_enu_matches_proj_topocentric(origin):
    rng = np.random.default_rng(2)
    lat = origin[0] + rng.uniform(-0.3, 0.3, 500)
    lon = origin[1] + rng.uniform(-0.3, 0.3, 500)
    lon = (lon + 180.0) % 360.0 - 180.0  # across the antimeridian too
    plane = wgs84.LocalTangentPlane(*origin)
    x, y = plane.to_enu(lat, lon)
    ref_x, ref_y, _ = proj_enu(*origin, lat, lon)
    np.testing.assert_allclose(x, ref_x, atol=1e-6)
    np.testing.assert_allclose(y, ref_y, atol=1e-6)


def test_enu_axes_point_east_and_north():
    plane = wgs84.LocalTangentPlane(57.7, 11.9)
    x, y = plane.to_enu(57.71, 11.9)  # due north
    assert abs(x) < 1e-9 and 1100.0 < y < 1120.0  # ~1.11 km per 0.01 deg of latitude
    x, y = plane.to_enu(57.7, 11.91)  # due east: 0.01 deg * 111.3 km * cos(57.7 deg) ~ 595 m
    assert 590.0 < x < 600.0
    # the parallel is a small circle that bends toward the pole: y = x² tan(lat) / (2 N)
    n = wgs84.WGS84_A / math.sqrt(1.0 - wgs84.WGS84_E2 * math.sin(math.radians(57.7)) ** 2)
    assert y == pytest.approx(x**2 * math.tan(math.radians(57.7)) / (2.0 * n), rel=1e-2)


@given(
    lat0=st.floats(-89.0, 89.0),
    lon0=st.floats(-180.0, 180.0),
    x=st.floats(-5e4, 5e4),
    y=st.floats(-5e4, 5e4),
)
def test_plane_round_trips(lat0, lon0, x, y):
    plane = wgs84.LocalTangentPlane(lat0, lon0)
    lat, lon = plane.to_latlon(x, y)
    back_x, back_y = plane.to_enu(lat, lon)
    assert (back_x, back_y) == (pytest.approx(x, abs=1e-6), pytest.approx(y, abs=1e-6))
    _, _, height = wgs84.ecef_to_geodetic(wgs84.geodetic_to_ecef(lat, lon))
    assert abs(height) < 1e-6


def test_plane_rejects_bad_origin():
    with pytest.raises(ValueError, match="latitude 91"):
        wgs84.LocalTangentPlane(91.0, 0.0)
    with pytest.raises(ValueError, match="longitude nan"):
        wgs84.LocalTangentPlane(0.0, math.nan)


@pytest.mark.parametrize(
    "heading_deg, yaw_deg",
    [(0.0, 90.0), (90.0, 0.0), (180.0, -90.0), (270.0, -180.0), (45.0, 45.0), (315.0, 135.0)],
)
def test_compass_to_yaw_hand_cases(heading_deg, yaw_deg):
    assert wgs84.compass_to_enu_yaw(math.radians(heading_deg)) == pytest.approx(
        math.radians(yaw_deg)
    )
    expected = math.radians(heading_deg)
    assert wgs84.enu_yaw_to_compass(math.radians(yaw_deg)) == pytest.approx(expected)


def test_compass_and_yaw_point_the_same_way():
    heading = np.random.default_rng(3).uniform(0.0, 2.0 * math.pi, 1000)
    yaw = wgs84.compass_to_enu_yaw(heading)
    # a compass heading points (east, north) = (sin h, cos h); an ENU yaw points (cos y, sin y)
    np.testing.assert_allclose(np.cos(yaw), np.sin(heading), atol=1e-12)
    np.testing.assert_allclose(np.sin(yaw), np.cos(heading), atol=1e-12)
    assert np.all((yaw >= -math.pi) & (yaw < math.pi))
    back = wgs84.enu_yaw_to_compass(yaw)
    assert np.all((back >= 0.0) & (back < 2.0 * math.pi))
    np.testing.assert_allclose(np.cos(back - heading), 1.0, atol=1e-12)
    assert wgs84.enu_yaw_to_compass(math.pi / 2 + 1e-17) == 0.0  # never 2π


def test_rate_of_turn_sign():
    # turning to starboard at 3 deg/s: the heading grows, the ENU yaw falls at the same rate
    rate, dt, heading = math.radians(3.0), 0.1, math.radians(10.0)
    yaw0, yaw1 = wgs84.compass_to_enu_yaw(heading), wgs84.compass_to_enu_yaw(heading + rate * dt)
    assert (yaw1 - yaw0) / dt == pytest.approx(wgs84.compass_rate_to_yaw_rate(rate))
