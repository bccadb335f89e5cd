"""Software in the loop: ``ap drive --sim`` drives the simulated boat over python-can's virtual bus.

The SIL runs use the lock-step simulated clock (``--clock simulated``), which runs the unchanged
loop and boat faster than real time; the metrics come from the MCAP log through ``ap review`` (the
log's own reader, not the loop's summary). The SIGKILL test runs on the real clock in a child
process. Route: the thesis's test track 1 (angle span 12 deg, +-6 deg turns, sec. 4.1.1), 40
waypoints from the track generator of sec. 3.4.5, ~880 m.
"""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from autopilot.allocator import make_allocator
from autopilot.bus import open_bus, unique_virtual_channel
from autopilot.clock import SimulatedClock
from autopilot.config import TrackConfig
from autopilot.drive_config import load_drive_toml
from autopilot.drive_loop import DriveLoop
from autopilot.failsafe import Action, AlarmKind, Mode
from autopilot.route import load_route
from autopilot.sim_boat import SimBoat
from autopilot.track import generate_tracks
from certify.review import read_log, run_metrics
from cli import main

REPO = Path(__file__).resolve().parents[2]
TOML = load_drive_toml()


@pytest.fixture
def track_route(write_route):
    """The 40-waypoint +-6 deg test route."""
    import torch

    track = generate_tracks(1, 3, TrackConfig(angle_span_deg=12.0), dtype=torch.float64)[0]
    return write_route(track.numpy())


def test_sil_follows_a_40_waypoint_route_to_the_end(track_route, tmp_path):
    log = tmp_path / "sil.mcap"
    result = CliRunner().invoke(main, ["--arch", "cpu", "drive", "--sim", "--clock", "simulated",
                                       "--engage", "--route", str(track_route), "--log", str(log)])
    assert result.exit_code == 0, result.output
    review = CliRunner().invoke(main, ["review", str(log), "--json", "--out",
                                       str(tmp_path / "review")])
    assert review.exit_code == 0, review.output
    (metrics,) = json.loads(review.output[review.output.index("["):])
    assert metrics["end_condition"] == "finished"
    assert metrics["waypoints_passed"] == 39  # all of them (the first is the start)
    assert metrics["cte_mean_m"] < 2.0
    assert 90.0 < metrics["velocity_pct"] < 110.0
    events = [m for _, _, m in read_log(log).runs["drive"].events]
    assert not [e for e in events if e.startswith("ALARM")]
    assert events[-2:] == ["neutral sent before exit", "run drive ended: finished"]


def test_sil_position_stops_neutral_follows_and_the_loop_stays_up(track_route):
    """Mid-route the GNSS goes silent: neutral within the position deadline, disengage later, the
    loop keeps cycling, and the simulated drives end in neutral."""
    from vessel.sim import VesselSim

    route = load_route(track_route)
    config = TOML.drive
    channel = unique_virtual_channel("sil")
    loop_bus, boat_bus = open_bus("virtual", channel), open_bus("virtual", channel)
    clock = SimulatedClock()
    speed = config.command.target_speed_ms
    first = route.enu[1] - route.enu[0]
    boat = SimBoat(boat_bus, clock, TOML.sim_boat, TOML.nominal_intervals,
                   sim=VesselSim(1, seed=0), origin=route.origin,
                   start_heading_rad=math.atan2(first[1], first[0]), start_speed_ms=speed)
    loop = DriveLoop(loop_bus, route, make_allocator("pid", boat.sim.boat), config,
                     TOML.nominal_intervals, clock, target_speed_ms=speed, engage_at_start=True)
    t_fault = 20.0
    results = []
    cycle = loop.cycle

    def recording(now):
        if now >= t_fault:
            boat.dropout["position_rapid"] = 1.0
        results.append(cycle(now))
        return results[-1]

    loop.cycle = recording
    me = clock.join()
    boat.start()
    try:
        summary = loop.run(duration_s=30.0, participant=me)
    finally:
        boat.stop()
        loop_bus.shutdown()
        boat_bus.shutdown()
    assert boat.error is None
    deadline = config.alarms.deadline_intervals * TOML.nominal_intervals.position_rapid
    before = [r for r in results if r.t < t_fault]
    assert all(r.mode is Mode.ENGAGED for r in before[3:]) and not loop.finished
    neutral = next(r for r in results if r.neutral and r.t >= t_fault)
    assert neutral.t - t_fault <= deadline + 1e-9  # the first frame missed is the one due at t_fault
    assert (AlarmKind.INPUT_STALE, Action.NEUTRAL) in {(a.kind, a.action) for a in neutral.alarms}
    assert results[-1].mode is Mode.FAULT
    assert summary.cycles == len(results) == pytest.approx(30.0 / config.loop.period_s, abs=1)
    assert boat.sim.commands[0].abs().max().item() == 0.0  # the drives got neutral
    assert boat.counters.command_timeouts == 0  # commands kept coming: the loop stayed up


def _state_samples(path: Path) -> int:
    try:
        return len(read_log(path).runs.get("drive").cte_m)
    except Exception:  # noqa: BLE001 -- the file may not be readable yet
        return 0


def test_sigkill_mid_run_leaves_a_log_that_ap_review_reads(track_route, tmp_path):
    log = tmp_path / "killed.mcap"
    env = {**os.environ, "AP_ARCH": "cpu"}
    child = subprocess.Popen([sys.executable, "-m", "cli", "drive", "--sim", "--engage", "--route",
                              str(track_route), "--log", str(log), "--duration", "300"],
                             cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        give_up = time.monotonic() + 240.0
        while _state_samples(log) < 30:  # 3 s of driving flushed
            assert child.poll() is None, "ap drive exited early"
            assert time.monotonic() < give_up, "ap drive did not start logging"
            time.sleep(0.5)
        time.sleep(1.3)
        killed_at = time.time()
        child.send_signal(signal.SIGKILL)
        child.wait(30)
    finally:
        if child.poll() is None:
            child.kill()
    contents = read_log(log)
    assert contents.truncated
    run = contents.runs["drive"]
    metrics = run_metrics(run, contents.truncated)
    assert metrics.end_condition == "log truncated" and metrics.samples >= 30
    # E's writer flushes every second: at most the last second before the kill is lost
    assert max(run.state_t) >= killed_at - 1.0 - 0.5  # 0.5 s: scheduling slack on a busy host
    review = CliRunner().invoke(main, ["review", str(log), "--out", str(tmp_path / "r")])
    assert review.exit_code == 0, review.output
    assert "truncated" in review.output
    assert np.isfinite(metrics.cte_mean_m)
