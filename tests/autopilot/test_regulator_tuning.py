"""The shipped regulator gains against the Test boat at top speed, calm water, no wind.

Two references: the roots (numpy) of the kinematic CTE loop's third-order characteristic polynomial,
with the boat's yaw-rate gain measured from the simulator, and the end conditions of Table 3.1 on a
gentle (±6°) track, which the baselines must finish. The thesis gains
read in degrees per metre fail both (autopilot/autopilot.toml explains the tuning).
"""

import dataclasses
import math

import numpy as np
import pytest
import torch

from autopilot.closed_loop import ClosedLoop
from autopilot.config import PidConfig, TrackConfig, load_autopilot_config
from autopilot.end_conditions import EndReason
from autopilot.track import generate_tracks
from rl.config import load_train_config
from vessel.calibrate import calm_air
from vessel.config import load_boat_config
from vessel.sim import VesselSim

N_WAYPOINTS = 12
TRACK = TrackConfig(num_waypoints=N_WAYPOINTS)
REGULATOR = dataclasses.replace(load_autopilot_config(), track=TRACK)
END = dataclasses.replace(load_train_config().end, finished_n=N_WAYPOINTS)
DRIVE_ANGLE = math.radians(5.0)   # small enough for the linear range of the yaw response


@pytest.fixture(scope="module")
def yaw_gain():
    """Nomoto K (1/s): steady yaw rate per common drive angle, max rpm, top speed (measured)."""
    boat = calm_air(load_boat_config())
    sim = VesselSim(1, boat=boat, wind=False, seed=0)
    rpm = boat.drives[0].max_rpm
    sim.reset(torch.ones(1, dtype=torch.bool),
              velocity_body=torch.tensor([[boat.top_speed_ms, 0.0, 0.0]]),
              drives=torch.tensor([[[rpm, 0.0]] * len(boat.drives)]))
    sim.commands.copy_(torch.tensor([[[rpm, DRIVE_ANGLE]] * len(boat.drives)]))
    for _ in range(int(30.0 / sim.config.step_s)):
        sim.step()
    return -float(sim.state.omega[0, 2]) / DRIVE_ANGLE, boat.top_speed_ms


def cte_loop_roots(pid: PidConfig, phase: str, yaw_gain: float, speed: float) -> np.ndarray:
    """Roots of s^3 + U K (Kd s^2 + Kp s + Ki): psi' = K u, e' = U psi, u = PID(e)."""
    c = speed * yaw_gain
    return np.roots([1.0, c * pid.kd_rad_s_per_m(phase), c * pid.kp_rad_per_m,
                     c * pid.ki_rad_per_m_s])


def test_shipped_gains_keep_the_kinematic_cte_loop_damped_the_thesis_gains_do_not(yaw_gain):
    k, speed = yaw_gain
    assert 0.3 < k < 3.0, f"implausible yaw gain {k:.2f} 1/s"
    for phase in ("train", "run"):
        roots = cte_loop_roots(REGULATOR.pid, phase, k, speed)
        assert np.all(roots.real < 0.0)
        damping = -roots.real / np.abs(roots)
        assert damping.min() > 0.4, f"{phase}: roots {roots}"
        # Slower than the drive slew can follow: the loop's fastest root stays below 2 rad/s.
        assert np.abs(roots).max() < 2.0
    # The thesis training gains (D = 10) violate Routh outright; D = 15 leaves lightly damped roots.
    assert np.any(cte_loop_roots(PidConfig(), "train", k, speed).real > 0.0)
    thesis_run = cte_loop_roots(PidConfig(), "run", k, speed)
    assert (-thesis_run.real / np.abs(thesis_run)).min() < 0.1


@pytest.mark.parametrize("allocator", ["pid", "pseudoinverse"])
def test_baselines_finish_a_6_degree_track_at_top_speed_in_calm_water(allocator):
    boat = load_boat_config()
    loop = ClosedLoop(2, END, boat=boat, allocator=allocator, autopilot_config=REGULATOR,
                      wind=False, seed=0)
    tracks = generate_tracks(2, 3, TRACK, angle_span_rad=math.radians(12.0))
    loop.reset(torch.ones(2, dtype=torch.bool), tracks, target_speed_ms=boat.top_speed_ms,
               max_time_s=60.0, initial_rpm=boat.drives[0].max_rpm)
    for _ in range(int(60.0 / loop.dt) + 1):
        loop.step()
        if not bool(loop.active.any()):
            break
    m = loop.metrics()
    assert m.reason.tolist() == [int(EndReason.FINISHED)] * 2
    assert float(m.cte_max_m.max()) < 0.5 * END.max_cte_m
    assert float(m.cte_mean_m.max()) < 2.5
    print(f"{allocator}: mean |CTE| {m.cte_mean_m.tolist()} m, max {m.cte_max_m.tolist()} m")
