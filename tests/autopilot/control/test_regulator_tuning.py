"""The shipped regulator gains against the Test boat, calm water, no wind.

Three references: the roots (numpy) of the kinematic CTE loop's third-order characteristic polynomial,
with the boat's yaw-rate gain measured from the simulator; the stability margins of the CTE loop with
the course model (side slip included) fitted by scipy to the simulator's step response, at top speed
and at ~21 kn with the speed schedule; and the end conditions of Table 3.1 on a gentle (±6°) track,
which the baselines must finish. The thesis gains read in degrees per metre fail the first
(autopilot/autopilot.toml explains the tuning and the identified numbers).
"""

import dataclasses
import math

import numpy as np
import pytest
import torch

from autopilot.config import PidConfig, TrackConfig, load_autopilot_config
from autopilot.guidance.track import generate_tracks
from autopilot.sim.closed_loop import ClosedLoop
from autopilot.sim.end_conditions import EndReason
from vessel.calibrate import calm_air
from vessel.config import load_boat_config
from vessel.sim import VesselSim

N_WAYPOINTS = 12
TRACK = TrackConfig(num_waypoints=N_WAYPOINTS)
REGULATOR = dataclasses.replace(load_autopilot_config(), track=TRACK)
END = dataclasses.replace(load_autopilot_config().end, finished_n=N_WAYPOINTS)
DRIVE_ANGLE = math.radians(5.0)  # small enough for the linear range of the yaw response


@pytest.fixture(scope="module")
def yaw_gain():
    """Nomoto K (1/s): steady yaw rate per common drive angle, max rpm, top speed (measured)."""
    boat = calm_air(load_boat_config())
    sim = VesselSim(1, boat=boat, wind=False, seed=0)
    rpm = boat.drives[0].max_rpm
    sim.reset(
        torch.ones(1, dtype=torch.bool),
        velocity_body=torch.tensor([[boat.top_speed_ms, 0.0, 0.0]]),
        drives=torch.tensor([[[rpm, 0.0]] * len(boat.drives)]),
    )
    sim.commands.copy_(torch.tensor([[[rpm, DRIVE_ANGLE]] * len(boat.drives)]))
    for _ in range(int(30.0 / sim.config.step_s)):
        sim.step()
    return -float(sim.state.omega[0, 2]) / DRIVE_ANGLE, boat.top_speed_ms


def cte_loop_roots(pid: PidConfig, phase: str, yaw_gain: float, speed: float) -> np.ndarray:
    """Roots of s^3 + U K (Kd s^2 + Kp s + Ki): psi' = K u, e' = U psi, u = PID(e)."""
    c = speed * yaw_gain
    return np.roots(
        [1.0, c * pid.kd_rad_s_per_m(phase), c * pid.kp_rad_per_m, c * pid.ki_rad_per_m_s]
    )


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


# pseudoinverse (25 s) in make test-slow: the default suite keeps pid
@pytest.mark.parametrize(
    "allocator", ["pid", pytest.param("pseudoinverse", marks=pytest.mark.slow)]
)
def test_baselines_finish_a_6_degree_track_at_top_speed_in_calm_water(allocator):
    boat = load_boat_config()
    loop = ClosedLoop(
        2, END, boat=boat, allocator=allocator, autopilot_config=REGULATOR, wind=False, seed=0
    )
    tracks = generate_tracks(2, 3, TRACK, angle_span_rad=math.radians(12.0))
    loop.reset(
        torch.ones(2, dtype=torch.bool),
        tracks,
        target_speed_ms=boat.top_speed_ms,
        max_time_s=60.0,
        initial_rpm=boat.drives[0].max_rpm,
    )
    for _ in range(int(60.0 / loop.dt) + 1):
        loop.step()
        if not bool(loop.active.any()):
            break
    m = loop.metrics()
    assert m.reason.tolist() == [int(EndReason.FINISHED)] * 2
    assert float(m.cte_max_m.max()) < 0.5 * END.max_cte_m
    assert float(m.cte_mean_m.max()) < 2.5
    print(f"{allocator}: mean |CTE| {m.cte_mean_m.tolist()} m, max {m.cte_max_m.tolist()} m")


STEP_S = 8.0  # s of the course step response that is fitted (the linear range of a 2 deg step)
DRIVE_ANGLE_STEP = math.radians(2.0)


def _fit_course_model(t, chi, delta):
    """Least-squares (scipy) fit of chi/delta = (K - Kb s) e^(-tau s) / (s (1 + T s)) to a step."""
    from scipy.optimize import least_squares

    dt = t[1] - t[0]

    def model(p):
        k, kb, tc, tau = p
        d = np.interp(t - tau, t, delta, left=0.0)
        r = b = heading = 0.0
        out = np.empty_like(t)
        for i in range(t.size):
            r += dt * (k * d[i] - r) / tc  # yaw rate and side slip share one lag
            b += dt * (kb * d[i] - b) / tc
            heading += dt * r
            out[i] = heading - b
        return out

    fit = least_squares(
        lambda p: model(p) - chi,
        [0.9, 0.4, 0.3, 0.05],
        bounds=([0.01, 0.0, 0.01, 0.0], [10.0, 5.0, 5.0, 1.0]),
    )
    return fit.x, float(np.sqrt(np.mean(fit.fun**2)))


@pytest.fixture(scope="module")
def course_models():
    """(K, Kb, T, tau), fit rms and speed of the course response to a 2 deg step of both drives,
    calm water and air, at max rpm (top speed) and at 87 % rpm (~19 kn), from the simulator."""
    boat = calm_air(load_boat_config())
    rpm = boat.drives[0].max_rpm * np.array([1.0, 0.87])
    n = len(boat.drives)
    sim = VesselSim(2, boat=boat, wind=False, seed=0)
    sim.reset(
        torch.ones(2, dtype=torch.bool),
        velocity_body=torch.tensor([[boat.top_speed_ms, 0.0, 0.0]] * 2),
        drives=torch.tensor([[[r, 0.0]] * n for r in rpm], dtype=torch.float32),
    )
    sim.commands.copy_(torch.tensor([[[r, 0.0]] * n for r in rpm], dtype=torch.float32))
    for _ in range(int(40.0 / sim.config.step_s)):
        sim.step()
    speed = sim.state.speed_over_ground.numpy().copy()
    sim.commands.copy_(
        torch.tensor([[[r, DRIVE_ANGLE_STEP]] * n for r in rpm], dtype=torch.float32)
    )
    heading0 = sim.state.heading.numpy().copy()
    steps = int(STEP_S / sim.config.step_s)
    chi, delta = np.zeros((steps, 2)), np.zeros((steps, 2))
    for i in range(steps):
        sim.step()
        v = sim.state.velocity[:, :2].numpy()
        course = np.arctan2(v[:, 1], v[:, 0])
        chi[i] = -np.angle(np.exp(1j * (course - heading0)))  # starboard positive
        delta[i] = sim.state.drives[:, 0, 1].numpy()
    t = sim.config.step_s * np.arange(1, steps + 1)
    return [(*_fit_course_model(t, chi[:, j], delta[:, j]), float(speed[j])) for j in range(2)]


def loop_margins(kp, ki, kd, model, speed, control_period_s):
    """Crossover (rad/s), phase margin (deg) and gain margin (dB) of the CTE loop
    L = U (K - Kb s) e^(-(tau + dt/2) s) (Kd s^2 + Kp s + Ki) / (s^3 (1 + T s)), gains in rad."""
    k, kb, tc, tau = model
    w = np.logspace(-2, 1.5, 40000)
    s = 1j * w
    loop = (
        speed
        * (k - kb * s)
        * (kd * s**2 + kp * s + ki)
        / (s**3 * (1 + tc * s))
        * np.exp(-(tau + 0.5 * control_period_s) * s)
    )
    i = int(np.argmax(np.abs(loop) < 1.0))
    phase_margin = 180.0 - abs(math.degrees(np.angle(loop[i])))
    im = loop.imag
    cross = np.flatnonzero((im[:-1] * im[1:] < 0) & (loop.real[:-1] < 0) & (w[:-1] > w[i]))
    gain_margin = -20.0 * math.log10(abs(loop[cross[0]])) if cross.size else math.inf
    return float(w[i]), phase_margin, gain_margin


def test_identified_cte_loop_margins_of_the_shipped_gains_and_schedule(course_models):
    pid, dt = REGULATOR.pid, 0.05
    for model, rms, speed in course_models:
        k, kb, tc, tau = model
        # 0.1 deg: < 1 % of the ~10-16 deg course change over the window
        assert rms < math.radians(0.1), f"course model misfit {math.degrees(rms):.3f} deg"
        # The side slip puts a right-half-plane zero K/Kb at 1-4 rad/s: the course starts the
        # wrong way.
        assert 1.0 < k / kb < 4.0, model
        gain = min(max(pid.schedule_speed_ms / speed, 1.0), pid.schedule_max_gain)
        # The schedule scales Kd alone (autopilot.control.pid).
        wc, pm, gm = loop_margins(
            pid.kp_rad_per_m, pid.ki_rad_per_m_s, gain * pid.kd_rad_s_per_m("run"), model, speed, dt
        )
        print(
            f"U {speed:.1f} m/s: K {k:.3f} Kb {kb:.3f} T {tc:.3f} tau {tau:.3f}; "
            f"schedule x{gain:.2f}: crossover {wc:.2f} rad/s, PM {pm:.0f} deg, GM {gm:.1f} dB"
        )
        assert 0.4 < wc < 1.2 and pm > 15.0 and gm > 4.0
        # Doubling the run-time Kd leaves < 3 dB or < 15 deg of margin: why the gains stay low.
        _, pm2, gm2 = loop_margins(
            pid.kp_rad_per_m,
            pid.ki_rad_per_m_s,
            2 * gain * pid.kd_rad_s_per_m("run"),
            model,
            speed,
            dt,
        )
        print(f"  with 2 Kd: PM {pm2:.0f} deg, GM {gm2:.1f} dB")
        assert gm2 < 3.0 or pm2 < 15.0
