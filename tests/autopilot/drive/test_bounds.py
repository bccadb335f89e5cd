"""Bounded inputs of ``ap drive``: the rate, target speed and route limits of ``drive.toml``, and bad
files (routes, drive configs, boats, hull meshes) as one-line errors, never tracebacks; the hint of
an ``ap drive --sim`` that nothing can engage, and ``ap review`` refusing path metrics of its log.

The fuzz tests run random bytes and mutated copies of valid files through the CLI (click's
CliRunner). The command fails on purpose after the files are read (a SocketCAN channel that does not
exist), so every example ends in an error: what is checked is that it is a clean one (rc != 0, no
exception escaping click, no traceback in the output).
"""

import shutil
import tomllib
from pathlib import Path

import gpxpy.gpx
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.drive.config import DEFAULT_DRIVE_TOML, load_drive_toml
from autopilot.nav.wgs84 import LocalTangentPlane
from cli import main
from taichi_ocean.config import ConfigError
from vessel.config import DEFAULT_BOAT_TOML

SHIPPED = tomllib.loads(DEFAULT_DRIVE_TOML.read_text())["drive"]
ROUTE_ORIGIN = (57.70, 11.90)
"""Latitude, longitude (deg) of the first waypoint of the routes here."""
MISSING_CHANNEL = "ap-no-such-can"
"""A SocketCAN channel no machine has: the drive fails after reading its files."""


def invoke(*args):
    return CliRunner().invoke(main, ["--arch", "cpu", *args])


def clean_failure(result) -> str:
    """The output of a run that failed cleanly: rc != 0 and no traceback."""
    assert result.exit_code != 0, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(
        result.exception
    )
    assert "Traceback" not in result.output, result.output
    return result.output


def route_csv(path: Path, n: int, spacing_m: float = 25.0) -> Path:
    lat, lon = LocalTangentPlane(*ROUTE_ORIGIN).to_latlon(np.arange(n) * spacing_m, np.zeros(n))
    path.write_text("lat,lon\n" + "".join(f"{a:.10f},{b:.10f}\n" for a, b in zip(lat, lon)))
    return path


def drive_on_missing_bus(route: Path, *extra: str):
    return invoke("drive", "--can", MISSING_CHANNEL, "--route", str(route), *extra)


# --- limits ----------------------------------------------------------------------------------


def test_rate_above_its_limit_is_refused_from_the_cli_and_from_drive_toml(tmp_path):
    route = route_csv(tmp_path / "r.csv", 5)
    limit = SHIPPED["loop"]["max_rate_hz"]
    out = clean_failure(drive_on_missing_bus(route, "--rate", "1e9"))
    assert "--rate" in out and f"max_rate_hz {limit:g} Hz" in out
    config = tmp_path / "fast.toml"
    config.write_text("[drive.loop]\nrate_hz = 1e9\n")
    out = clean_failure(drive_on_missing_bus(route, "--config", str(config)))
    assert str(config) in out and "rate_hz" in out and f"max_rate_hz {limit:g}" in out
    config.write_text(f"[drive.loop]\nrate_hz = {limit}\n")
    assert load_drive_toml(config).drive.loop.rate_hz == limit  # the limit itself is accepted


def test_target_speed_above_its_limit_is_refused(tmp_path):
    route = route_csv(tmp_path / "r.csv", 5)
    limit = SHIPPED["command"]["max_target_speed_kn"]
    for speed in ("1e6", "inf", "nan", "0"):
        out = clean_failure(drive_on_missing_bus(route, "--target-speed", speed))
        assert "--target-speed" in out and f"max_target_speed_kn {limit:g} kn" in out
    config = tmp_path / "c.toml"
    config.write_text(f"[drive.command]\ntarget_speed_kn = {limit * 2}\n")
    with pytest.raises(ConfigError, match="max_target_speed_kn"):
        load_drive_toml(config)


def test_a_route_over_the_shipped_point_limit_is_refused_before_anything_is_logged(tmp_path):
    limit = SHIPPED["route"]["max_points"]
    route = route_csv(tmp_path / "long.csv", limit + 1, spacing_m=1.0)
    log = tmp_path / "never.mcap"
    out = clean_failure(drive_on_missing_bus(route, "--log", str(log)))
    assert f"{limit + 1} points exceed max_points {limit}" in out
    assert not log.exists()
    out = clean_failure(drive_on_missing_bus(route_csv(tmp_path / "ok.csv", limit, 1.0)))
    assert "max_points" not in out and MISSING_CHANNEL in out  # read, then the bus failed


def test_sim_with_a_boat_whose_hull_mesh_is_not_a_mesh_fails_cleanly(tmp_path):
    route = route_csv(tmp_path / "r.csv", 5)
    (tmp_path / "hull.stl").write_bytes(b"solid hull\n this is not a mesh\n")
    boat = tmp_path / "boat.toml"
    text = DEFAULT_BOAT_TOML.read_text()
    assert 'hull_mesh = "test_boat_hull.stl"' in text
    boat.write_text(text.replace('hull_mesh = "test_boat_hull.stl"', 'hull_mesh = "hull.stl"'))
    shutil.copy(DEFAULT_BOAT_TOML.with_name("ips_d6.toml"), tmp_path)  # its propulsion file
    log = tmp_path / "never.mcap"
    out = clean_failure(
        invoke("drive", "--sim", "--route", str(route), "--boat", str(boat), "--log", str(log))
    )
    assert str(tmp_path / "hull.stl") in out and len(out.strip().splitlines()) == 1
    assert not log.exists()


@pytest.mark.parametrize(
    "text, reason",
    [
        ("[drive.loop]\nrate_hz = " + "[" * 100_000, "nested too deeply"),
        ("[drive.loop]\nmax_frames_per_cycle = 1" + "0" * 4300, "4300 digits"),
        (b"\xff\xfe[drive]", "cannot read config file"),
    ],
)
def test_what_tomllib_refuses_is_a_config_error(tmp_path, text, reason):
    config = tmp_path / "bad.toml"
    config.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = clean_failure(
        drive_on_missing_bus(route_csv(tmp_path / "r.csv", 5), "--config", str(config))
    )
    assert str(config) in out and reason in out and len(out.strip().splitlines()) == 1


# --- fuzzing through the CLI -----------------------------------------------------------------


def _valid_routes() -> dict[str, bytes]:
    lat, lon = LocalTangentPlane(*ROUTE_ORIGIN).to_latlon(np.arange(4) * 25.0, np.zeros(4))
    gpx = gpxpy.gpx.GPX()
    rte = gpxpy.gpx.GPXRoute()
    rte.points = [gpxpy.gpx.GPXRoutePoint(a, b) for a, b in zip(lat, lon)]
    gpx.routes.append(rte)
    coords = ",".join(f"[{b:.8f},{a:.8f}]" for a, b in zip(lat, lon))
    return {
        ".csv": ("lat,lon\n" + "".join(f"{a:.8f},{b:.8f}\n" for a, b in zip(lat, lon))).encode(),
        ".gpx": gpx.to_xml().encode(),
        ".geojson": f'{{"type":"LineString","coordinates":[{coords}]}}'.encode(),
    }


VALID_ROUTES = _valid_routes()


STRAY = (b'"', b"[", b"{", b"<", b"\x00", b"\xff")
"""Inserted bytes: stray quotes and brackets, a NUL, invalid UTF-8."""
HOSTILE = (b"[" * 100_000, b"1" * 140_000)
"""Inserted runs: nesting 100 k deep, a number of 140 k digits (over int()'s 4300 and the csv
module's 128 KiB field limit)."""


@st.composite
def mutated(draw, valid: bytes) -> bytes:
    """Random bytes, or ``valid`` with bytes flipped, cut, repeated or inserted."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=400))
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        at = draw(st.integers(0, max(len(data) - 1, 0)))
        kind = draw(st.sampled_from(["flip", "cut", "insert", "hostile", "repeat"]))
        if kind == "flip" and data:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            del data[at : at + draw(st.integers(1, 40))]
        elif kind == "insert":
            data[at:at] = draw(st.sampled_from(STRAY))
        elif kind == "hostile":
            data[at:at] = draw(st.sampled_from(HOSTILE))
        else:
            data[at:at] = bytes(data[at : at + 30]) * draw(st.integers(2, 300))
    return bytes(data)


FUZZ = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@FUZZ
@given(data=st.data(), suffix=st.sampled_from(sorted(VALID_ROUTES)))
def test_mutated_route_files_fail_cleanly(tmp_path, data, suffix):
    route = tmp_path / f"route{suffix}"
    route.write_bytes(data.draw(mutated(VALID_ROUTES[suffix])))
    out = clean_failure(drive_on_missing_bus(route))
    assert len(out.strip().splitlines()) == 1, out


@FUZZ
@given(data=st.data(), which=st.sampled_from(["config", "boat"]))
def test_mutated_drive_and_boat_configs_fail_cleanly(tmp_path, data, which):
    route = tmp_path / "r.csv"
    route.write_bytes(VALID_ROUTES[".csv"])
    source = DEFAULT_DRIVE_TOML if which == "config" else DEFAULT_BOAT_TOML
    path = tmp_path / "c.toml"
    path.write_bytes(data.draw(mutated(source.read_bytes())))
    # a boat TOML resolves its hull mesh beside itself: give it the shipped one
    (tmp_path / "test_boat_hull.stl").write_bytes(
        (DEFAULT_BOAT_TOML.parent / "test_boat_hull.stl").read_bytes()
    )
    out = clean_failure(drive_on_missing_bus(route, f"--{which}", str(path)))
    assert len(out.strip().splitlines()) == 1, out


# --- a simulated drive nothing engages --------------------------------------------------------


def test_sim_without_engage_or_keyboard_hints_and_review_refuses_its_path_metrics(tmp_path):
    from autopilot.drive.commands import SIM_NO_ENGAGE_HINT

    route = route_csv(tmp_path / "r.csv", 8, spacing_m=50.0)
    log = tmp_path / "standby.mcap"
    result = invoke(
        "drive", "--sim", "--clock", "simulated", "--duration", "3", "--route", str(route),
        "--log", str(log),
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert result.output.count(SIM_NO_ENGAGE_HINT) == 1
    review = invoke("review", str(log), "--out", str(tmp_path / "review"))
    out = clean_failure(review)
    assert "never engaged" in out and "mean|CTE|" not in out
    assert not (tmp_path / "review" / "metrics.json").exists()
