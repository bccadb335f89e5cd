"""The simulated boat on a virtual bus: its frames decoded by canboat's reference decoder (the
``nmea2000`` package) and its positions checked against PROJ's topocentric transform; publishing
rates, the drive ECU's command handling and DBC timeout (timeout read by cantools), and seeded
noise, dropouts and latency."""

import dataclasses
import math

import cantools
import numpy as np
import pytest
from nmea2000 import backend
from pyproj import Transformer

from autopilot.bus.commands import CommandSender, DriveCommand, EngageState
from autopilot.bus.connection import open_bus, unique_virtual_channel
from autopilot.bus.dbc import DEFAULT_DBC
from autopilot.bus.nmea2000 import decode_can_id
from autopilot.drive.clock import SimulatedClock
from autopilot.drive.config import load_drive_toml
from autopilot.sim.can_boat import SimBoat
from taichi_ocean import units

TOML = load_drive_toml()
INTERVALS = TOML.nominal_intervals
CALM = TOML.sim_boat  # the module simulator runs without wind (see the vessel fixture)
ORIGIN = (57.70, 11.90)
DBC = cantools.database.load_file(str(DEFAULT_DBC))
COMMAND_TIMEOUT_S = (
    DBC.get_message_by_name("AP_DriveCmd_Port").dbc.attributes["AP_TimeoutMs"].value * 1e-3
)


@pytest.fixture(scope="module")
def vessel():
    """One compiled one-boat simulator shared by the tests (each SimBoat resets it). Without wind:
    the gust process draws by step count, which runs on across tests sharing the simulator."""
    from vessel.sim import VesselSim

    return VesselSim(1, seed=0, wind=False)


def proj_latlon(x, y):
    """PROJ's inverse topocentric transform of plane point (x, y) at the origin, on the ellipsoid."""
    pipeline = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={ORIGIN[0]} +lon_0={ORIGIN[1]} +h_0=0"
    )
    up = 0.0
    for _ in range(4):  # find the up offset that puts the point on the ellipsoid
        lon, lat, h = pipeline.transform(x, y, up, direction="INVERSE")
        up -= h
    return lat, lon


class Listener:
    """A participant on the clock that collects the boat's frames with their arrival times."""

    def __init__(self, clock, channel):
        self.bus = open_bus("virtual", channel)
        self.me = clock.join()
        self.clock = clock
        self.frames = []  # (time, pgn, instance-free payload, msg)

    def run_until(self, t_end, every=0.05, offset=0.025, act=None):
        t = offset
        while t < t_end:
            self.me.sleep_until(t)
            while (msg := self.bus.recv(timeout=0.0)) is not None:
                self.frames.append((self.clock.now(), decode_can_id(msg.arbitration_id).pgn, msg))
            if act is not None:
                act(t, self.bus)
            t += every

    def close(self):
        self.me.leave()
        self.bus.shutdown()

    def of(self, pgn):
        return [(t, msg) for t, p, msg in self.frames if p == pgn]


def run_boat(vessel, config=CALM, duration=2.0, act=None, **kwargs):
    clock = SimulatedClock()
    channel = unique_virtual_channel("boat")
    bus = open_bus("virtual", channel)
    listener = Listener(clock, channel)
    boat = SimBoat(bus, clock, config, INTERVALS, sim=vessel, origin=ORIGIN, **kwargs)
    boat.start()
    try:
        listener.run_until(duration, act=act)
    finally:
        listener.close()
        boat.stop()
        bus.shutdown()
    assert boat.error is None
    return boat, listener


def reference(msg):
    """{field id: value} by canboat's decoder, SI units."""
    pgn = decode_can_id(msg.arbitration_id).pgn
    return {f.id: f.value for f in backend.decode(pgn, bytes(msg.data), units="si").fields}


def test_inputs_at_their_nominal_rates_in_wgs84_and_compass_angles(vessel):
    start_xy, yaw, speed = (120.0, -80.0), math.radians(30.0), 8.0
    boat, heard = run_boat(vessel, start_xy=start_xy, start_heading_rad=yaw, start_speed_ms=speed)
    duration = 2.0
    for pgn, interval, per_frame in (
        (129025, INTERVALS.position_rapid, 1),
        (129026, INTERVALS.cog_sog_rapid, 1),
        (127250, INTERVALS.vessel_heading, 1),
        (127251, INTERVALS.rate_of_turn, 1),
        (127488, INTERVALS.engine_rapid, 2),
        (127245, INTERVALS.rudder, 2),
    ):
        expected = per_frame * duration / interval
        assert expected <= len(heard.of(pgn)) <= expected + per_frame, pgn
    # the first frame of each PGN is the start state (sent before the first physics step)
    lat, lon = proj_latlon(*start_xy)
    first = reference(heard.of(129025)[0][1])
    assert first["latitude"] == pytest.approx(lat, abs=2e-7)  # 1e-7 deg resolution
    assert first["longitude"] == pytest.approx(lon, abs=2e-7)
    compass = math.radians(90.0 - 30.0)  # ENU yaw 30 deg is compass 060
    assert reference(heard.of(127250)[0][1])["heading"] == pytest.approx(compass, abs=2e-4)
    cog_sog = reference(heard.of(129026)[0][1])
    assert cog_sog["cog"] == pytest.approx(compass, abs=2e-4)
    assert cog_sog["sog"] == pytest.approx(speed, abs=0.01)
    engines = [reference(m) for _, m in heard.of(127488)[:2]]
    rpm0 = 3500.0 * speed / vessel.boat.top_speed_ms
    assert [e["speed"] for e in engines] == pytest.approx([units.rpm_to_rev_s(rpm0)] * 2, abs=0.01)
    # the drive ECUs have no command: neutral, so the rpm decays at the slew rate
    last = reference(heard.of(127488)[-1][1])["speed"]
    assert last < units.rpm_to_rev_s(rpm0) - 1.0
    assert boat.counters.command_timeouts == 0 and boat.drive_timed_out(0)


def commanding(rpm, angle, engage=EngageState.ENGAGED, until=math.inf, corrupt=False):
    """A listener action: both drives' commands every 100 ms (on the 0.025 s + k 0.1 s grid)."""
    sender = CommandSender()

    def act(t, bus):
        if t >= until or round((t - 0.025) / 0.05) % 2:
            return
        for k in range(2):
            msg = sender.drive_command(DriveCommand(k, rpm, angle, engage)).to_can_message()
            if corrupt:
                msg.data[0] ^= 0xFF
            bus.send(msg)

    return act


def test_turning_boat_reports_rate_of_turn_positive_to_starboard(vessel):
    boat, heard = run_boat(
        vessel, duration=4.0, start_speed_ms=6.0, act=commanding(2500.0, math.radians(20.0))
    )
    assert boat.counters.commands_used > 0
    rates = [reference(m)["rate"] for _, m in heard.of(127251)]
    assert rates[-1] > 0.05  # drive angle +20 deg turns to starboard: clockwise, positive ROT
    headings = np.unwrap([reference(m)["heading"] for _, m in heard.of(127250)])
    assert headings[-1] > headings[0] + 0.2  # the compass heading increases
    rudder = [reference(m)["position"] for _, m in heard.of(127245)[-2:]]
    assert rudder == pytest.approx([math.radians(20.0)] * 2, abs=2e-4)


def test_engaged_commands_apply_and_the_dbc_timeout_brings_neutral(vessel):
    stop = 1.025  # the last command goes out at 0.925 s
    boat, heard = run_boat(
        vessel, duration=1.6, act=commanding(2500.0, math.radians(10.0), until=stop)
    )
    assert boat.counters.command_timeouts == 2
    assert boat.sim.commands[0].tolist() == [[0.0, 0.0], [0.0, 0.0]]
    # the rudder feedback's angle order shows the command the ECU applied at each tick
    orders = [(t, reference(m)["angleOrder"]) for t, m in heard.of(127245)]
    applied = [t for t, o in orders if o is not None and o > 0.1]
    released = [t for t, o in orders if t > applied[-1]]
    tick = vessel.config.step_s
    received = 0.95  # the boat's first tick after the last command (sent at 0.925 s)
    neutral = released[0] - 0.025  # the tick whose rudder frame the listener read at released[0]
    assert applied[0] <= 0.25  # the first frame synchronises the E2E counter, the second acts
    assert COMMAND_TIMEOUT_S < neutral - received <= COMMAND_TIMEOUT_S + tick + 1e-9


def test_standby_and_corrupted_commands_leave_the_drives_neutral(vessel):
    boat, _ = run_boat(
        vessel, duration=1.0, act=commanding(3000.0, 0.3, engage=EngageState.STANDBY)
    )
    assert boat.counters.commands_used > 0
    assert boat.sim.commands[0].tolist() == [[0.0, 0.0], [0.0, 0.0]]
    boat, _ = run_boat(vessel, duration=1.0, act=commanding(3000.0, 0.3, corrupt=True))
    assert boat.counters.commands_used == 0 and boat.counters.commands_refused > 0
    assert boat.sim.commands[0].tolist() == [[0.0, 0.0], [0.0, 0.0]]


def payloads(heard):
    return [bytes(m.data) for _, _, m in heard.frames]


def test_noise_and_dropouts_are_seeded(vessel):
    noisy = dataclasses.replace(
        CALM, position_noise_m=0.5, heading_noise_deg=1.0, dropout_probability=0.3, seed=5
    )
    _, a = run_boat(vessel, config=noisy)
    _, b = run_boat(vessel, config=noisy)
    _, c = run_boat(vessel, config=dataclasses.replace(noisy, seed=6))
    assert payloads(a) == payloads(b)
    assert payloads(a) != payloads(c)
    # dropouts: each of the ~200 scheduled frames survives with probability 0.7
    boat, heard = run_boat(vessel, config=dataclasses.replace(CALM, dropout_probability=0.3))
    n = boat.counters.frames_sent + boat.counters.frames_dropped
    p = boat.counters.frames_dropped / n
    assert abs(p - 0.3) < 5 * math.sqrt(0.3 * 0.7 / n)
    assert len(heard.frames) == boat.counters.frames_sent
    # position noise: the fixes scatter around the (resting) boat with the configured std
    xy = np.array([TO_PLANE(reference(m)) for _, m in a.of(129025)])
    assert 0.2 < xy.std(axis=0).mean() < 1.0


def TO_PLANE(fields):
    pipeline = Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={ORIGIN[0]} +lon_0={ORIGIN[1]} +h_0=0"
    )
    x, y, _ = pipeline.transform(fields["longitude"], fields["latitude"], 0.0)
    return x, y


def test_a_silenced_pgn_and_latency(vessel):
    def silence(t, bus):
        if t > 0.5:
            boat_ref[0].dropout["position_rapid"] = 1.0

    boat_ref = [None]
    clock = SimulatedClock()
    channel = unique_virtual_channel("boat")
    bus = open_bus("virtual", channel)
    listener = Listener(clock, channel)
    late = dataclasses.replace(CALM, latency_s=0.2)
    boat = boat_ref[0] = SimBoat(bus, clock, late, INTERVALS, sim=vessel, origin=ORIGIN)
    boat.start()
    try:
        listener.run_until(1.5, act=silence)
    finally:
        listener.close()
        boat.stop()
        bus.shutdown()
    times = [t for t, _ in listener.of(129025)]
    assert times[0] >= 0.2  # nothing before the latency has passed
    assert max(times) <= 0.5 + 0.2 + 0.1  # silenced at 0.5 s: what was sampled before still arrives
    assert len(listener.of(127250)) >= 12  # the other inputs go on


def test_sim_boat_command(tmp_path):
    from click.testing import CliRunner

    from cli import main

    channel = unique_virtual_channel("cli-boat")
    result = CliRunner().invoke(
        main,
        [
            "--arch",
            "cpu",
            "sim-boat",
            "--can",
            channel,
            "--interface",
            "virtual",
            "--duration",
            "0.5",
            "--speed",
            "5",
            "--heading",
            "90",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "frames sent" in result.output and "0 commands used" in result.output
    route = tmp_path / "r.csv"
    route.write_text("57.7,11.9\n57.7,11.91\n")
    result = CliRunner().invoke(
        main,
        [
            "sim-boat",
            "--can",
            channel,
            "--interface",
            "virtual",
            "--route",
            str(route),
            "--origin",
            "57",
            "11",
        ],
    )
    assert result.exit_code != 0 and "--origin and --route" in result.output
    result = CliRunner().invoke(main, ["sim-boat", "--can", "can9", "--duration", "1"])
    assert result.exit_code != 0 and "'socketcan' channel 'can9'" in result.output
