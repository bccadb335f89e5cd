"""Certification scenarios and the streaming batch runner, on a small test-only configuration."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from autopilot.config import load_autopilot_config
from autopilot.sim.end_conditions import EndReason
from certify.runner import batch_size_for, certify_sim_config, merge, simulate
from certify.scenarios import (
    KIND_CAPABILITY,
    KIND_PATH,
    KIND_RELIABILITY,
    KINDS,
    build_plan,
    load_certify_config,
)
from taichi_ocean.units import knots_to_ms
from vessel.config import load_boat_config

REL, CAP = KINDS.index(KIND_RELIABILITY), KINDS.index(KIND_CAPABILITY)

FULL = load_certify_config()
SMALL = dataclasses.replace(
    FULL,
    runs=6,
    tests=dataclasses.replace(FULL.tests, capability_cases=("L2",), replicates=1),
    track=dataclasses.replace(FULL.track, num_waypoints=5),
    simulation=dataclasses.replace(FULL.simulation, batch_size=8),
)
TARGET = 10.0


def turn_angles(tracks: torch.Tensor) -> np.ndarray:
    seg = np.diff(tracks.double().numpy(), axis=1)
    heading = np.arctan2(seg[..., 1], seg[..., 0])
    return np.angle(np.exp(1j * np.diff(heading, axis=1)))


def test_the_plan_holds_the_thesis_tables_and_the_reliability_runs():
    plan = build_plan(FULL, seed=3, target_speed_ms=TARGET, n_drives=2, runs=50)
    reps = FULL.tests.replicates
    assert plan.num_runs == (6 + 15) * reps + 50
    assert [(r.angle_deg, r.disturbance) for r in plan.rows if r.kind == KIND_PATH] == [
        (6, "low"),
        (6, "high"),
        (19, "low"),
        (19, "high"),
        (26, "low"),
        (26, "high"),
    ]
    cap_rows = [(r.case, r.angle_deg) for r in plan.rows if r.kind == KIND_CAPABILITY]
    assert cap_rows == [(c, a) for c in ("L1", "L2", "L3", "L4", "L5") for a in (6, 19, 26)]
    # Test runs first (they are traced), then the reliability runs.
    assert (plan.kind[: 21 * reps] != REL).all() and (
        plan.indices(KIND_RELIABILITY) >= 21 * reps
    ).all()
    # Turn angles within +-span/2 (eq. 3.29); the capability rows reuse the path rows' tracks.
    for r, spec in enumerate(plan.rows):
        runs = np.flatnonzero(plan.row == r)
        assert np.abs(turn_angles(plan.tracks[runs])).max() <= math.radians(spec.angle_deg) + 1e-6
        same_span = [i for i, s in enumerate(plan.rows) if s.angle_span_deg == spec.angle_span_deg]
        first = np.flatnonzero(plan.row == same_span[0])[0]
        assert torch.equal(plan.tracks[runs[0]], plan.tracks[first])
    rel = plan.indices(KIND_RELIABILITY)
    assert np.abs(turn_angles(plan.tracks[rel])).max() <= math.radians(30.0) + 1e-6
    assert np.abs(turn_angles(plan.tracks[rel])).max() > math.radians(25.0)
    # Chapter 4's disturbance levels; medium V_w(0) varied per run within 5 +- 1 kn.
    v0_kn = plan.wind_initial_ms / knots_to_ms(1.0)
    assert np.allclose(v0_kn[plan.row == 1], 10.0) and np.allclose(v0_kn[plan.row == 0], 1.0)
    assert np.allclose(plan.wind_max_ms[rel], knots_to_ms(10.0))
    assert 4.0 <= v0_kn[rel].min() and v0_kn[rel].max() <= 6.0 and np.std(v0_kn[rel]) > 0.3
    # Each medium run sits in the sea of its 0.25 kn bin; waves and wind run the same way.
    sea_kn = plan.seas.wind_speeds_ms[plan.sea_index[rel]] / knots_to_ms(1.0)
    assert np.abs(sea_kn - v0_kn[rel]).max() <= 0.125 + 1e-9
    assert np.allclose(
        plan.wind_direction_rad[rel], plan.seas.wind_directions_rad[plan.sea_index[rel]]
    )
    assert plan.seas.wind_speeds_ms[plan.sea_index[plan.row == 0]].max() == 0.0  # low: calm
    # Capability rows: one drive hit per run (sec. 4.2), the rest healthy.
    hit = (plan.capability < 1.0).any(dim=-1).sum(dim=-1)
    assert (hit[torch.from_numpy(plan.kind == CAP)] == 1).all()
    assert (hit[torch.from_numpy(plan.kind != CAP)] == 0).all()
    # Time limit: timeout_factor x the time the track takes at the target speed.
    seg = np.linalg.norm(np.diff(plan.tracks.double().numpy(), axis=1), axis=-1).sum(axis=1)
    expected = FULL.run.timeout_factor * (seg + FULL.track.start_ahead_m[0]) / TARGET
    assert np.allclose(plan.max_time_s, expected)


def test_the_plan_is_a_function_of_the_seed():
    a, b, c = (
        build_plan(FULL, seed=s, target_speed_ms=TARGET, n_drives=2, runs=20) for s in (1, 1, 2)
    )
    assert torch.equal(a.tracks, b.tracks) and np.array_equal(a.sea_offset, b.sea_offset)
    assert torch.equal(a.capability, b.capability)
    assert not torch.equal(a.tracks, c.tracks)


def test_bad_plan_input_is_named():
    with pytest.raises(ValueError, match="runs"):
        build_plan(FULL, seed=0, target_speed_ms=TARGET, n_drives=2, runs=0)
    with pytest.raises(ValueError, match="target speed"):
        build_plan(FULL, seed=0, target_speed_ms=0.0, n_drives=2)
    with pytest.raises(ValueError, match="capability case"):
        dataclasses.replace(FULL.tests, capability_cases=("L9",))
    with pytest.raises(ValueError, match="multiple"):
        certify_sim_config(
            dataclasses.replace(
                FULL, simulation=dataclasses.replace(FULL.simulation, control_period_s=0.105)
            )
        )


def test_batch_size_spreads_the_runs_over_whole_rounds():
    assert batch_size_for(12063, 4096) == 4021
    assert batch_size_for(10, 4096) == 10
    assert batch_size_for(17, 8) == 6
    for total, cap in ((12063, 4096), (17, 8), (100, 7)):
        b = batch_size_for(total, cap)
        assert b <= cap and math.ceil(total / b) == math.ceil(total / cap)


def test_the_streaming_batch_runs_every_run_to_an_end_and_its_traces_agree_with_its_metrics():
    plan = build_plan(SMALL, seed=0, target_speed_ms=TARGET, n_drives=2)
    total = plan.num_runs
    assert total == 6 + 3 + 6
    ticks = []

    class Progress:
        def update(self, n):
            ticks.append(n)

    res = simulate(
        plan,
        SMALL,
        "pid",
        load_autopilot_config().end,
        boat=load_boat_config(),
        progress=Progress(),
    )
    assert sum(ticks) == total
    assert res.batch_size == batch_size_for(total, 8) < total  # slots are refilled
    assert (res.reason != EndReason.NONE).all()
    assert (res.time_s <= plan.max_time_s + 0.1 + 1e-9).all()
    finished = res.reason == EndReason.FINISHED
    assert (res.waypoints_passed[finished] == 4).all() and (res.waypoints_passed <= 4).all()
    assert (res.cte_max_m >= res.cte_mean_m).all()
    assert np.allclose(res.speed_mean_ms * res.time_s, res.distance_m)
    assert res.run_steps <= res.batch_size * res.control_steps
    assert len(res.sea_hs_m) == plan.seas.wind_speeds_ms.size
    # Every test run has a trace; reliability runs have none.
    assert sorted(res.traces) == list(np.flatnonzero(plan.kind != REL))
    for run, trace in res.traces.items():
        assert trace.t_s[-1] == pytest.approx(res.time_s[run])
        assert np.abs(trace.cte).mean() == pytest.approx(res.cte_mean_m[run], rel=1e-5, abs=1e-6)
        assert np.abs(trace.cte).max() == pytest.approx(res.cte_max_m[run], rel=1e-5, abs=1e-6)
        assert trace.waypoints_passed[-1] == res.waypoints_passed[run]
        # The run starts start_ahead_m behind w0 on the first segment's line; the distance driven
        # is the polyline from there through every sample.
        w0, w1 = plan.tracks[run, 0].double().numpy(), plan.tracks[run, 1].double().numpy()
        start = w0 - SMALL.track.start_ahead_m[0] * (w1 - w0) / np.linalg.norm(w1 - w0)
        xy = np.vstack((start, trace.position[:, :2]))
        path = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
        assert res.distance_m[run] == pytest.approx(path, rel=1e-4)
        assert trace.drives.shape == (trace.t_s.size, 2, 2)
        assert np.allclose(np.linalg.norm(trace.quaternion, axis=1), 1.0, atol=1e-4)


def test_a_run_is_the_same_run_in_a_plan_of_any_size():
    """Run-keyed draws: run r of a 20-run plan is run r of a 60-run plan, field for field (drawn in
    sequence, the reliability tracks of the larger plan would all differ)."""
    small = build_plan(FULL, seed=4, target_speed_ms=TARGET, n_drives=2, runs=20)
    large = build_plan(FULL, seed=4, target_speed_ms=TARGET, n_drives=2, runs=60)
    n = small.num_runs
    assert torch.equal(small.tracks, large.tracks[:n])
    assert torch.equal(small.capability, large.capability[:n])
    for name in ("wind_initial_ms", "wind_direction_rad", "sea_index", "sea_offset", "max_time_s"):
        assert np.array_equal(getattr(small, name), getattr(large, name)[:n]), name
    assert small.sim_seed == large.sim_seed
    # The drive that carries a loss is drawn per run: both drives occur.
    cap = large.indices(KIND_CAPABILITY)
    hit = (large.capability[cap] < 1).any(dim=-1).int().argmax(dim=-1)
    assert set(hit.tolist()) == {0, 1}


METRICS = ("time_s", "distance_m", "speed_mean_ms", "cte_mean_m", "cte_max_m", "waypoints_passed")


def assert_same_runs(a, b):
    for name in (*METRICS, "reason"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert sorted(a.traces) == sorted(b.traces)
    for run, trace in a.traces.items():
        other = b.traces[run]
        for name in ("t_s", "position", "quaternion", "cte", "speed", "u", "drives"):
            assert np.array_equal(getattr(trace, name), getattr(other, name)), (run, name)


@pytest.mark.slow
def test_a_runs_metrics_do_not_depend_on_the_batch_size_or_the_lanes_beside_it():
    """The plan in one batch of all its lanes, and as two shards of lanes (odd, even) in
    batches of 3, merged: identical per-run metrics and traces, bit for bit. Before run-keyed wind
    noise and per-lane sea clocks the cte columns differed by up to 1 m."""
    plan = build_plan(SMALL, seed=1, target_speed_ms=TARGET, n_drives=2)
    kwargs = dict(boat=load_boat_config())
    end = load_autopilot_config().end
    whole = simulate(plan, SMALL, "pid", end, **kwargs)
    lanes = whole.lanes
    assert whole.batch_size == lanes < plan.num_runs
    odd, even = np.arange(1, lanes, 2)[::-1], np.arange(0, lanes, 2)
    parts = [
        simulate(plan, SMALL, "pid", end, lanes=odd, slots=3, **kwargs),
        simulate(plan, SMALL, "pid", end, lanes=even, slots=3, **kwargs),
    ]
    assert parts[1].batch_size == 3 and sorted(parts[0].runs % lanes) == sorted(
        np.repeat(odd, [len(range(k, plan.num_runs, lanes)) for k in odd])
    )
    merged = merge(parts, plan.num_runs)
    assert_same_runs(whole, merged)
    assert merged.run_steps == whole.run_steps
    with pytest.raises(ValueError, match=r"no results for \d+ runs \(runs 0"):
        merge(parts[:1], plan.num_runs)


@pytest.mark.slow
def test_batches_of_64_and_of_1000_give_identical_per_run_metrics():
    """Issue 21's check: one 1000-lane plan, certified in one batch of 1000 and in batches of 64."""
    config = dataclasses.replace(
        SMALL, runs=1000 - 9, simulation=dataclasses.replace(SMALL.simulation, batch_size=1000)
    )
    plan = build_plan(config, seed=2, target_speed_ms=TARGET, n_drives=2)
    assert plan.num_runs == 1000
    kwargs = dict(boat=load_boat_config())
    end = load_autopilot_config().end
    big = simulate(plan, config, "pid", end, **kwargs)
    small = simulate(plan, config, "pid", end, slots=64, **kwargs)
    assert big.batch_size == 1000 and small.batch_size == 64
    assert_same_runs(big, small)
