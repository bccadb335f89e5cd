"""Each Table 3.1 end condition fires exactly when its inequality holds."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest
import torch

from autopilot.config import load_autopilot_config
from autopilot.guidance import path_vectors
from autopilot.sim.end_conditions import (
    EndReason,
    EndState,
    dones,
    end_reasons,
    reason_counts,
    time_outs,
)

CFG = load_autopilot_config().end
MAX_STEPS = 1000

# Table 3.1, transcribed: (reason, field, threshold, side on which it fires, reward);
# tests/rl/test_reward.py checks the rewards.
TABLE_3_1 = [
    (EndReason.REVERSED, "track_x", -40.0, "below", -0.005),
    (EndReason.SUNK, "boat_z", -10.0, "below", 0.0),
    (EndReason.CTE, "cte", 10.0, "above", -0.005),
    (EndReason.CTE, "cte", -10.0, "below", -0.005),  # |CTE| > 10 on both sides
    (EndReason.NOT_AIMING, "a_head", 0.7, "below", -0.005),
    (EndReason.OFF_DIRECTION, "a_path", 0.56, "below", -0.005),
    (EndReason.OFF_DIRECTION, "a_path", -0.56, "above", -0.005),  # |Dot(heading, a)| < 0.56
]


def _state(n: int, dtype: torch.dtype, **fields) -> EndState:
    """A batch in which nothing fires, with ``fields`` overriding whole columns (n = 2: in the
    beginning, where every condition of Table 3.1 applies)."""
    base = dict(
        waypoint_n=torch.full((n,), 2, dtype=torch.int64),
        track_x=torch.zeros(n, dtype=dtype),
        boat_z=torch.zeros(n, dtype=dtype),
        cte=torch.zeros(n, dtype=dtype),
        a_head=torch.ones(n, dtype=dtype),
        a_path=torch.ones(n, dtype=dtype),
        step_count=torch.ones(n, dtype=torch.int64),
    )
    base.update(fields)
    return EndState(**base)


def test_config_carries_table_3_1():
    assert (CFG.finished_n, CFG.reversed_x_m, CFG.sunk_z_m, CFG.max_cte_m) == (
        40,
        -40.0,
        -10.0,
        10.0,
    )
    assert CFG.reversed_max_n == 2
    assert (CFG.aiming_min, CFG.direction_min) == (0.7, 0.56)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("reason, field, threshold, side, _reward", TABLE_3_1)
def test_condition_fires_exactly_beyond_its_threshold(
    reason, field, threshold, side, _reward, dtype
):
    at = torch.tensor(threshold, dtype=dtype)
    outward = torch.tensor(-math.inf if side == "below" else math.inf, dtype=dtype)
    beyond = torch.nextafter(at, outward)  # one ulp on the firing side
    inside = torch.nextafter(at, -outward)  # one ulp on the safe side
    values = torch.stack([inside, at, beyond, beyond + (beyond - at) * 1e6])
    got = end_reasons(_state(4, dtype, **{field: values}), CFG, MAX_STEPS).tolist()
    assert got == [EndReason.NONE, EndReason.NONE, reason, reason]


def test_finished_fires_only_past_waypoint_40():
    n = torch.tensor([1, 39, 40, 41, 42])
    got = end_reasons(_state(5, torch.float64, waypoint_n=n), CFG, MAX_STEPS).tolist()
    assert got == [EndReason.NONE] * 3 + [EndReason.FINISHED] * 2


def test_reversed_fires_only_in_the_beginning():
    # 50 m behind the start while heading for waypoint n = 1, 2 (straight ahead), 3, 20.
    n = torch.tensor([1, 2, 3, 20])
    got = end_reasons(
        _state(
            4, torch.float64, waypoint_n=n, track_x=torch.full((4,), -50.0, dtype=torch.float64)
        ),
        CFG,
        MAX_STEPS,
    )
    assert got.tolist() == [EndReason.REVERSED] * 2 + [EndReason.NONE] * 2


def test_timeout_at_the_step_limit():
    steps = torch.tensor([MAX_STEPS - 1, MAX_STEPS, MAX_STEPS + 1])
    got = end_reasons(_state(3, torch.float64, step_count=steps), CFG, MAX_STEPS).tolist()
    assert got == [EndReason.NONE, EndReason.TIMEOUT, EndReason.TIMEOUT]


def test_table_order_decides_between_simultaneous_ends():
    state = _state(
        4,
        torch.float64,
        waypoint_n=torch.tensor([41, 2, 2, 2]),
        track_x=torch.tensor([-50.0, -50.0, 0.0, 0.0]),
        cte=torch.tensor([11.0, 11.0, 11.0, 0.0]),
        a_head=torch.tensor([0.0, 0.0, 0.0, 0.0]),
        a_path=torch.tensor([0.0, 0.0, 0.0, 0.0]),
        step_count=torch.full((4,), MAX_STEPS),
    )
    got = end_reasons(state, CFG, MAX_STEPS).tolist()
    assert got == [EndReason.FINISHED, EndReason.REVERSED, EndReason.CTE, EndReason.NOT_AIMING]


def test_a_boat_turned_away_from_the_path_is_caught_by_the_geometry():
    # Straight path along +x; the boat is on it and turns its bow by 0°, 44°, 46°, 60° and 90°.
    # acos(0.7) = 45.57°: Dot(heading, d) < 0.7 beyond it; |cos 90°| < 0.56 as well.
    yaw_deg = [0.0, 44.0, 46.0, 60.0, 90.0]
    n = len(yaw_deg)
    rep = lambda xy: torch.tensor([xy] * n, dtype=torch.float64)  # noqa: E731
    cos = path_vectors.alignments(
        pos=rep([5.0, 0.0]),
        heading=path_vectors.heading_vector(torch.tensor(np.radians(yaw_deg))),
        velocity=rep([5.0, 0.0]),
        w_prev=rep([0.0, 0.0]),
        w_cur=rep([1000.0, 0.0]),
        w_next=rep([2000.0, 0.0]),
        min_speed_ms=0.1,
    )
    state = _state(n, torch.float64, a_head=cos.a_head, a_path=cos.a_path)
    expected = [
        EndReason.NONE if math.cos(math.radians(y)) >= 0.7 else EndReason.NOT_AIMING
        for y in yaw_deg
    ]
    assert end_reasons(state, CFG, MAX_STEPS).tolist() == expected


def test_dones_time_outs_and_counts():
    rng = np.random.default_rng(3)
    raw = rng.integers(0, len(EndReason), 500)
    reason = torch.tensor(raw)
    np.testing.assert_array_equal(dones(reason).numpy(), raw != 0)
    np.testing.assert_array_equal(time_outs(reason).numpy(), raw == int(EndReason.TIMEOUT))
    counts = collections.Counter(EndReason(int(r)).name for r in raw if r != 0)
    assert reason_counts(reason) == {
        r.name: counts.get(r.name, 0) for r in EndReason if r is not EndReason.NONE
    }
