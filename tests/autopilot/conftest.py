"""Fixtures shared by the drive-loop tests (drive/test_loop, sim/test_can_boat, drive/test_sil)."""

import numpy as np
import pytest

from autopilot.nav.wgs84 import LocalTangentPlane

ROUTE_ORIGIN = (57.70, 11.90)
"""Latitude, longitude (deg) of the first waypoint of every test route."""


@pytest.fixture
def write_route(tmp_path):
    """``write_route(enu (N, 2) m, name) -> path``: a CSV route through those local ENU points."""

    def write(enu, name: str = "route.csv"):
        enu = np.asarray(enu, dtype=float)
        lat, lon = LocalTangentPlane(*ROUTE_ORIGIN).to_latlon(
            enu[:, 0] - enu[0, 0], enu[:, 1] - enu[0, 1]
        )
        path = tmp_path / name
        path.write_text("lat,lon\n" + "".join(f"{a:.10f},{b:.10f}\n" for a, b in zip(lat, lon)))
        return path

    return write
