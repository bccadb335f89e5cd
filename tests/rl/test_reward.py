"""The reward terms of eqs. 3.30-3.36 against values computed by hand from the equations.

Every expected number is computed here with plain ``math`` / numpy from the thesis formulas, on
hand-built states; the code under test is torch.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from autopilot.guidance import path_vectors
from autopilot.sim.end_conditions import EndReason
from rl import reward
from rl.config import load_train_config

CFG = load_train_config().reward
ENDS = load_train_config().end_rewards
LIMITS = reward.VesselLimits(max_angle_rad=math.radians(30.0), max_rpm=3500.0, max_speed_ms=15.0)


def t(values, dtype=torch.float64):
    return torch.tensor(np.asarray(values, dtype=np.float64), dtype=dtype)


def test_config_carries_the_thesis_constants():
    assert CFG.step_penalty == pytest.approx(1 / 2000)  # eq. 3.31
    assert CFG.sway_penalty_s_per_m == pytest.approx(1 / 200)  # eq. 3.31
    assert CFG.cte_scale_m == 5.0 and CFG.heading_weight == 1.5 and CFG.waypoint_weight == 10.0
    assert CFG.reward_factor_k == pytest.approx(1 / 700)  # eq. 3.35
    assert CFG.rudder_factor_floor == 0.15


def test_r0_penalises_every_step_and_sideways_speed():
    v = [0.0, 2.0, -3.0, 0.25]
    expected = [-1 / 2000 - abs(x) / 200 for x in v]  # eq. 3.31
    np.testing.assert_allclose(reward.r0_penalty(t(v), CFG).numpy(), expected, rtol=1e-12)


def test_cte_term_maps_the_error_from_one_to_zero():
    cte = [0.0, 2.5, -5.0, 5.0, 100.0]
    expected = [1.0 - math.tanh(abs(x) / 5.0) for x in cte]  # eq. 3.30
    np.testing.assert_allclose(reward.cte_term(t(cte), CFG).numpy(), expected, rtol=1e-12)
    assert reward.cte_term(t([100.0]), CFG).item() == pytest.approx(0.0, abs=1e-15)


def test_heading_term_is_zero_at_the_break_point_and_negative_below():
    a_min = CFG.heading_min
    a_head = [1.0, a_min, 0.4, -1.0, 0.85]
    expected = [1.5 * (a - a_min) / (1 - a_min) for a in a_head]  # eq. 3.30
    got = reward.heading_term(t(a_head), CFG).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)
    assert got[0] == pytest.approx(1.5) and got[1] == pytest.approx(0.0, abs=1e-15)
    assert got[2] < 0 and got[3] < 0


def _eq_3_34(diff: float, max_diff: float, c: float) -> float:
    return min(1.0, c - (c + 1.0) * (diff / max_diff) ** 3)


@pytest.mark.parametrize(
    "angles_deg",
    [(0.0, 0.0), (30.0, -30.0), (10.0, -5.0), (20.0, -20.0), (-12.0, 25.0), (5.0, 5.0)],
)
def test_rudder_term_eq_3_34(angles_deg):
    expected = _eq_3_34(abs(angles_deg[0] - angles_deg[1]), 60.0, CFG.rudder_c)
    got = reward.rudder_term(t([[math.radians(a) for a in angles_deg]]), LIMITS, CFG).item()
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_rudder_term_limits_stated_in_the_thesis():
    both = t([[0.0, 0.0], [math.radians(30), -math.radians(30)]])
    got = reward.rudder_term(both, LIMITS, CFG)
    # parallel rudders: min(1, c); opposite full lock: -1 (sec. 3.5.4)
    assert got[0].item() == pytest.approx(min(1.0, CFG.rudder_c))
    assert got[1].item() == pytest.approx(-1.0)
    small_c = dataclasses.replace(CFG, rudder_c=0.5)
    assert reward.rudder_term(both, LIMITS, small_c)[0].item() == pytest.approx(0.5)


@pytest.mark.parametrize(
    "rpm", [(2000.0, 2000.0), (3500.0, 0.0), (3000.0, 1000.0), (1200.0, 2100.0)]
)
def test_rpm_term_same_concept_over_the_rpm_range(rpm):
    expected = _eq_3_34(abs(rpm[0] - rpm[1]), 3500.0, CFG.rpm_c)
    got = reward.rpm_term(t([list(rpm)]), LIMITS, CFG).item()
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_a_sum_adds_the_five_terms():
    parts = [t([0.1, -0.5]), t([0.9, 0.6]), t([0.3, 1.0]), t([1.0, -1.0]), t([0.5, 0.2])]
    np.testing.assert_allclose(reward.a_sum(*parts).numpy(), [2.8, 0.3], rtol=1e-12)


def test_waypoint_term_is_ten_on_a_pass():
    got = reward.waypoint_term(torch.tensor([True, False]), CFG)
    np.testing.assert_allclose(got.numpy(), [10.0, 0.0])


def test_reward_factor_eq_3_35():
    a_min = CFG.heading_min
    cases = [  # speed, a_head, a_path, a_rudder
        (10.0, 0.85, 0.9, 0.1),  # a_rudder below the 0.15 floor
        (7.5, 1.0, 0.7, 0.8),
        (20.0, 1.0, 1.0, 1.0),  # pushed past v_boatMax: the product is capped at 1
        (5.0, 0.75, -0.6, 1.0),  # heading against the path: the one negative case
    ]
    expected = [
        min(1.0, abs(v) / 15.0 * (ah - a_min) / (1 - a_min) * ap * max(0.15, ar)) / 700
        for v, ah, ap, ar in cases
    ]
    cols = [t([c[i] for c in cases]) for i in range(4)]
    got = reward.reward_factor(*cols, LIMITS, CFG).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert got[2] == pytest.approx(1 / 700) and got[3] < 0


def test_clear_reward_eq_3_36():
    finished = torch.tensor([True, False, True, True])
    steps = torch.tensor([500, 10, 1000, 250])
    got = reward.clear_reward(finished, steps, 1000)
    np.testing.assert_allclose(got.numpy(), [2.0, 0.0, 1.0, 4.0])  # MaxStep / StepCount


def test_end_rewards_follow_table_3_1():
    reasons = torch.tensor([int(r) for r in EndReason])
    steps = torch.full((len(EndReason),), 250)
    got = dict(zip(EndReason, reward.end_rewards(reasons, steps, 1000, ENDS).tolist()))
    assert got[EndReason.NONE] == 0.0
    assert got[EndReason.FINISHED] == pytest.approx(1000 / 250)  # eq. 3.36
    for reason in (
        EndReason.REVERSED,
        EndReason.CTE,
        EndReason.NOT_AIMING,
        EndReason.OFF_DIRECTION,
    ):
        assert got[reason] == pytest.approx(-0.005)  # Table 3.1
    assert got[EndReason.SUNK] == 0.0
    assert got[EndReason.TIMEOUT] == 0.0


def _numpy_reward(s: dict) -> np.ndarray:
    """Eq. 3.30 written out independently in numpy."""
    a_min, c_r, c_n = CFG.heading_min, CFG.rudder_c, CFG.rpm_c
    r0 = -1 / 2000 - np.abs(s["sway"]) / 200
    head = (s["a_head"] - a_min) / (1 - a_min)
    rud = np.minimum(
        1,
        c_r
        - (c_r + 1) * (np.abs(s["ang"][:, 0] - s["ang"][:, 1]) / (2 * LIMITS.max_angle_rad)) ** 3,
    )
    rpm = np.minimum(1, c_n - (c_n + 1) * (np.abs(s["rpm"][:, 0] - s["rpm"][:, 1]) / 3500) ** 3)
    a_a = s["a_vel"] + s["a_path"] + s["a_vel_head"] + rud + rpm
    arf = np.minimum(1, np.abs(s["speed"]) / 15 * head * s["a_path"] * np.maximum(0.15, rud)) / 700
    inner = 1 - np.tanh(np.abs(s["cte"]) / 5) + 1.5 * head + a_a + 10 * s["wp"]
    return r0 + inner * arf


def test_step_reward_matches_eq_3_30_on_random_states():
    rng = np.random.default_rng(7)
    n = 64
    s = {
        "cte": rng.uniform(-10, 10, n),
        "sway": rng.uniform(-2, 2, n),
        "speed": rng.uniform(0, 20, n),
        "a_head": rng.uniform(0.7, 1, n),
        "a_vel": rng.uniform(-1, 1, n),
        "a_path": rng.uniform(0.56, 1, n),
        "a_vel_head": rng.uniform(-1, 1, n),
        "ang": rng.uniform(-0.52, 0.52, (n, 2)),
        "rpm": rng.uniform(0, 3500, (n, 2)),
        "wp": rng.random(n) < 0.3,
    }
    state = reward.RewardState(
        cte=t(s["cte"]),
        sway_speed=t(s["sway"]),
        speed=t(s["speed"]),
        a_head=t(s["a_head"]),
        a_vel=t(s["a_vel"]),
        a_path=t(s["a_path"]),
        a_vel_head=t(s["a_vel_head"]),
        drive_angle=t(s["ang"]),
        drive_rpm=t(s["rpm"]),
        waypoint_passed=torch.tensor(s["wp"]),
    )
    terms = reward.step_reward(state, LIMITS, CFG)
    np.testing.assert_allclose(terms.total.numpy(), _numpy_reward(s), rtol=1e-9, atol=1e-15)
    logged = terms.means()
    assert all(k.startswith("/reward/") for k in logged)
    assert logged["/reward/total"].item() == pytest.approx(float(_numpy_reward(s).mean()))


def test_a_waypoint_pass_earns_about_one_over_seventy():
    # On the path, aimed straight, parallel drives at top speed: the bracket is
    # 1 + 1.5 + 5 (A_a) + 10 and A_RF = 1/700; the whole step is R_0 + 17.5/700.
    one = t([1.0])
    state = reward.RewardState(
        cte=t([0.0]),
        sway_speed=t([0.0]),
        speed=t([15.0]),
        a_head=one,
        a_vel=one,
        a_path=one,
        a_vel_head=one,
        drive_angle=t([[0.0, 0.0]]),
        drive_rpm=t([[3000.0, 3000.0]]),
        waypoint_passed=torch.tensor([True]),
    )
    got = reward.step_reward(state, LIMITS, CFG).total.item()
    assert got == pytest.approx(-1 / 2000 + 17.5 / 700, rel=1e-12)


def test_vessel_limits_from_a_boat_config():
    boat = SimpleNamespace(
        drives=(
            SimpleNamespace(max_angle_rad=0.5, max_rpm=3000.0),
            SimpleNamespace(max_angle_rad=0.4, max_rpm=3500.0),
        ),
        top_speed_ms=12.0,
    )
    limits = reward.VesselLimits.from_boat(boat)
    assert (limits.max_angle_rad, limits.max_rpm, limits.max_speed_ms) == (0.5, 3500.0, 12.0)


# --- the vectors of eq. 3.32 -------------------------------------------------------------------


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_alignments_on_a_hand_built_track():
    w_prev, w_cur, w_next = np.array([0.0, 0.0]), np.array([20.0, 0.0]), np.array([30.0, 10.0])
    yaw = math.radians(30.0)
    boats = [  # position, velocity
        ((10.0, 0.0), (5.0, 0.0)),  # half way along b: heading point half way along c
        ((-5.0, 3.0), (3.0, 4.0)),  # before the segment: heading point = w_n
        ((25.0, 2.0), (0.0, -6.0)),  # past w_n: heading point = w_{n+1}
        ((15.0, -4.0), (0.05, 0.0)),  # too slow to have a velocity direction
    ]
    h = np.array([math.cos(yaw), math.sin(yaw)])
    expected = []
    for pos, vel in boats:
        pos = np.array(pos)
        prog = np.dot(pos - w_prev, w_cur - w_prev) / np.dot(w_cur - w_prev, w_cur - w_prev)
        point = w_cur + min(max(prog, 0.0), 1.0) * (w_next - w_cur)
        d = _unit(point - pos)
        u = _unit(vel) if np.linalg.norm(vel) > CFG.min_speed_for_direction_ms else np.zeros(2)
        expected.append((h @ d, u @ d, h @ _unit(w_cur - w_prev), h @ u))
    n = len(boats)
    got = path_vectors.alignments(
        pos=t([b[0] for b in boats]),
        heading=path_vectors.heading_vector(t([yaw] * n)) * 3.0,
        velocity=t([b[1] for b in boats]),
        w_prev=t([w_prev] * n),
        w_cur=t([w_cur] * n),
        w_next=t([w_next] * n),
        min_speed_ms=CFG.min_speed_for_direction_ms,
    )
    np.testing.assert_allclose(
        torch.stack(list(got), dim=-1).numpy(), np.array(expected), rtol=1e-12, atol=1e-12
    )
    assert got.a_vel[3].item() == 0.0 and got.a_vel_head[3].item() == 0.0


def test_heading_point_slides_from_w_n_to_w_next():
    w_prev, w_cur, w_next = t([[0.0, 0.0]] * 3), t([[20.0, 0.0]] * 3), t([[20.0, 20.0]] * 3)
    pos = t([[0.0, 1.0], [5.0, -1.0], [20.0, 3.0]])  # prog_b = 0, 0.25, 1
    got = path_vectors.heading_point(pos, w_prev, w_cur, w_next).numpy()
    np.testing.assert_allclose(got, [[20.0, 0.0], [20.0, 5.0], [20.0, 20.0]])


def test_track_frame_x_is_distance_along_the_start_direction():
    start, heading = t([[100.0, 50.0], [0.0, 0.0]]), t([[0.0, 2.0], [1.0, 1.0]])
    pos = t([[100.0, 10.0], [3.0, 1.0]])
    got = path_vectors.track_frame_x(pos, start, heading).numpy()
    np.testing.assert_allclose(got, [-40.0, 4.0 / math.sqrt(2.0)], rtol=1e-12)
