"""Cross-track error and progress (thesis eqs. 3.1-3.4) on hand-computed geometry."""

import math

import numpy as np
import pytest
import torch

from autopilot.guidance.cte import TrackFollower, cross_track_error


def _t(*rows):
    return torch.tensor(rows, dtype=torch.float64)


def test_straight_segment_sign_to_port_positive():
    # Segment east from (0,0) to (10,0), then on to (20,0). Port of an eastward path is north (+y).
    w0, w1, w2 = _t([0, 0], [0, 0]), _t([10, 0], [10, 0]), _t([20, 0], [20, 0])
    cte, prog_b, prog_c = cross_track_error(_t([3, 2], [3, -2]), w0, w1, w2)
    np.testing.assert_allclose(cte, [2.0, -2.0])
    np.testing.assert_allclose(prog_b, [0.3, 0.3])  # 3/10
    np.testing.assert_allclose(prog_c, [-0.7, -0.7])  # (3 - 10)/10
    # The same point seen from a westward path (10,0) -> (0,0): north is now starboard.
    cte, prog_b, _ = cross_track_error(_t([3, 2]), _t([10, 0]), _t([0, 0]), _t([-10, 0]))
    np.testing.assert_allclose(cte, [-2.0])
    np.testing.assert_allclose(prog_b, [0.7])


def test_left_and_right_bends_blend():
    # b = (10,0); a left bend turns north, c = (0,10); a right bend turns south, c = (0,-10).
    # Boat at (8,-1): prog_b = 0.8, so with f = 0.5 the blend weight is s = (0.8 - 0.5)/0.5 = 0.6.
    # CTE1 = -1 (south of an eastward line = starboard).
    pos, w0, w1 = _t([8, -1]), _t([0, 0]), _t([10, 0])
    # Left bend: the boat is 2 m west of the northward line c: port, CTE2 = +2.
    cte, prog_b, prog_c = cross_track_error(pos, w0, w1, _t([10, 10]), blend_fraction=0.5)
    np.testing.assert_allclose(prog_b, [0.8])
    np.testing.assert_allclose(prog_c, [-0.1])  # (pos - w1)·c/|c|² = (-1·10)/100
    np.testing.assert_allclose(cte, [0.4 * -1 + 0.6 * 2])
    # Right bend: 2 m west of a southward line: starboard, CTE2 = -2.
    cte, _, prog_c = cross_track_error(pos, w0, w1, _t([10, -10]), blend_fraction=0.5)
    np.testing.assert_allclose(prog_c, [0.1])
    np.testing.assert_allclose(cte, [0.4 * -1 + 0.6 * -2])
    # Before the blend starts (prog_b <= 1 - f) the CTE is CTE1 alone; at prog_b >= 1 it is CTE2.
    cte, _, _ = cross_track_error(
        _t([4, -1], [10.5, -1]),
        _t([0, 0], [0, 0]),
        _t([10, 0], [10, 0]),
        _t([10, 10], [10, 10]),
        blend_fraction=0.5,
    )
    np.testing.assert_allclose(cte, [-1.0, -0.5])  # 0.5 m east of a northward line: starboard


def test_magnitude_is_distance_to_error_point_eq_3_3_3_4():
    rng = np.random.default_rng(0)
    w0, w1, w2, pos = (rng.uniform(-50, 50, size=(200, 2)) for _ in range(4))
    cte, prog_b, prog_c = cross_track_error(
        *(torch.tensor(v) for v in (pos, w0, w1, w2)), blend_fraction=1.0
    )
    b, c = w1 - w0, w2 - w1
    pb = np.einsum("ij,ij->i", pos - w0, b) / np.einsum("ij,ij->i", b, b)
    pc = np.einsum("ij,ij->i", pos - w1, c) / np.einsum("ij,ij->i", c, c)
    cte1 = np.linalg.norm(w0 + pb[:, None] * b - pos, axis=1)  # eqs. 3.3-3.4
    cte2 = np.linalg.norm(w1 + pc[:, None] * c - pos, axis=1)
    s = np.clip(pb, 0, 1)  # f = 1: s = prog_b
    np.testing.assert_allclose(prog_b, pb, rtol=1e-12)
    np.testing.assert_allclose(prog_c, pc, rtol=1e-12)
    only1, only2 = s == 0, s == 1
    np.testing.assert_allclose(np.abs(cte.numpy()[only1]), cte1[only1], rtol=1e-9)
    np.testing.assert_allclose(np.abs(cte.numpy()[only2]), cte2[only2], rtol=1e-9)
    assert only1.sum() > 10 and only2.sum() > 10


def _l_track():
    return _t([0, 0], [20, 0], [20, 20], [40, 20]).unsqueeze(0)


def test_waypoint_pass_and_continuity():
    follower = TrackFollower(_l_track(), blend_fraction=0.5)
    # East along y = 1 (1 m to port of the first segment) to x = 21, then north along x = 21
    # (1 m to starboard of the northward second segment), in 1 cm steps.
    path = [(x, 1.0) for x in np.arange(0.0, 21.0, 0.01)] + [
        (21.0, y) for y in np.arange(1.0, 10.0, 0.01)
    ]
    ctes, passes = [], []
    for p in path:
        step = follower.update(_t(p))
        ctes.append(float(step.cte[0]))
        passes.append(bool(step.passed[0]))
    ctes = np.array(ctes)
    # Exactly one pass, at the first sample where prog_b = x / 20 exceeds 1 (sec. 3.4.5).
    assert sum(passes) == 1
    k = passes.index(True)
    assert path[k][0] > 20.0 and path[k - 1][0] <= 20.0
    assert follower.waypoints_passed.item() == 1 and not follower.finished.item()
    # Continuous across the blend and the pass: 1 cm steps change the CTE by ~1 cm at most.
    assert abs(ctes[k] - ctes[k - 1]) < 0.02
    assert np.max(np.abs(np.diff(ctes))) < 0.02
    np.testing.assert_allclose(ctes[0], 1.0, atol=1e-9)  # port of the first segment
    np.testing.assert_allclose(ctes[-1], -1.0, atol=1e-9)  # starboard of the second, s = 0


def test_finishes_after_the_last_waypoint():
    track = _t([0, 0], [10, 0], [20, 0], [30, 0]).unsqueeze(0)
    follower = TrackFollower(track)
    n_passes, finished_at = 0, None
    for x in np.arange(0.0, 40.0, 0.5):
        step = follower.update(_t([x, 2.0]))
        n_passes += int(step.passed[0])
        if finished_at is None and bool(step.finished[0]):
            finished_at = x
    assert n_passes == 3  # N - 1 passes for N = 4 waypoints
    assert finished_at == 30.5  # first sample with x / 10 - 2 > 1
    assert follower.index.item() == 4 and follower.waypoints_passed.item() == 3
    # Past the end the follower keeps the straight continuation of the last segment.
    np.testing.assert_allclose(step.cte, [2.0])
    w_prev, w_cur, w_next = follower.waypoints()
    np.testing.assert_allclose(torch.cat([w_prev, w_cur, w_next]), [[30, 0], [40, 0], [50, 0]])


def test_reset_subset_only():
    tracks = torch.stack([_l_track()[0]] * 3)
    follower = TrackFollower(tracks)
    follower.update(_t([25, 0], [25, 0], [25, 0]))  # all pass w1
    new = tracks + 100.0
    follower.reset(torch.tensor([True, False, True]), new)
    assert follower.index.tolist() == [1, 2, 1]
    assert torch.equal(follower.tracks[1], tracks[1])
    assert torch.equal(follower.tracks[0], new[0]) and torch.equal(follower.tracks[2], new[2])
    follower.reset(torch.tensor([False, True, False]), new[1:2])  # compact form: one track
    assert follower.index.tolist() == [1, 1, 1] and torch.equal(follower.tracks[1], new[1])
    with pytest.raises(ValueError, match="mask"):
        follower.reset(torch.tensor([1, 0, 1]))


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="zero-length"):
        TrackFollower(_t([0, 0], [0, 0], [1, 0]).unsqueeze(0))
    with pytest.raises(ValueError, match="shape"):
        TrackFollower(torch.zeros(2, 5))
    with pytest.raises(ValueError, match="blend_fraction"):
        cross_track_error(*([_t([0, 0])] * 4), blend_fraction=0.0)
    with pytest.raises(ValueError, match="pos"):
        TrackFollower(_l_track()).update(torch.zeros(3, 2, dtype=torch.float64))


def test_measured_rate_is_the_derivative_of_the_blended_cte_with_the_blend_held():
    from autopilot.guidance.cte import cross_track_rate

    # Reference: a central finite difference of eqs. 3.3-3.4 per line, blended with the weight s at
    # the point itself (numpy), for random points, velocities and bends.
    rng = np.random.default_rng(3)
    n, f, h = 64, 0.7, 1e-6
    w0 = rng.uniform(-5, 5, (n, 2))
    w1 = w0 + rng.uniform(10, 30, (n, 1)) * np.array([1.0, 0.0])
    q = rng.uniform(-0.8, 0.8, n)
    w2 = w1 + rng.uniform(10, 30, (n, 1)) * np.stack((np.cos(q), np.sin(q)), axis=-1)
    pos = w0 + rng.uniform(-0.2, 1.2, (n, 1)) * (w1 - w0) + rng.normal(0, 3, (n, 2))
    vel = rng.normal(0, 10, (n, 2))

    def line_cte(p, a, b):
        d = b - a
        return (d[:, 0] * (p - a)[:, 1] - d[:, 1] * (p - a)[:, 0]) / np.linalg.norm(d, axis=1)

    def fd(a, b):
        return (line_cte(pos + h * vel, a, b) - line_cte(pos - h * vel, a, b)) / (2 * h)

    prog = np.einsum("ij,ij->i", pos - w0, w1 - w0) / np.einsum("ij,ij->i", w1 - w0, w1 - w0)
    s = np.clip((prog - (1 - f)) / f, 0, 1)
    expected = (1 - s) * fd(w0, w1) + s * fd(w1, w2)
    got = cross_track_rate(*(torch.tensor(x) for x in (pos, vel, w0, w1, w2)), blend_fraction=f)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-6, atol=1e-6)
    assert 0 < s.mean() < 1  # both lines and the blend are hit


def test_measured_rate_is_continuous_across_a_waypoint_pass_and_its_sign():
    # A boat moving north-east across w1 = (10, 0) of a track that turns north: the rate just
    # before the pass (s = 1, line c) equals the rate just after (line c is the new b).
    follower = TrackFollower(_t([[0, 0], [10, 0], [10, 10], [10, 20]]), blend_fraction=0.5)
    vel = _t([3.0, 4.0])
    before = follower.update(_t([9.9999999, 0.5]))
    rate_before = follower.cross_track_rate(_t([9.9999999, 0.5]), vel)
    after = follower.update(_t([10.0000001, 0.5]))
    rate_after = follower.cross_track_rate(_t([10.0000001, 0.5]), vel)
    assert not bool(before.passed[0]) and bool(after.passed[0])
    np.testing.assert_allclose(rate_before, rate_after, atol=1e-6)
    # Moving east (+x) across the northward line c: toward its starboard side, CTE falling at 3 m/s.
    np.testing.assert_allclose(rate_after, [-3.0], atol=1e-12)
    with pytest.raises(ValueError, match="blend_fraction"):
        from autopilot.guidance.cte import cross_track_rate

        cross_track_rate(_t([0, 0]), vel, _t([0, 0]), _t([1, 0]), _t([2, 0]), blend_fraction=0.0)


def test_preview_gives_the_turns_at_the_next_two_waypoints_and_the_distance_left():
    # Segments of 20 m: east, then 30 deg to port, then 10 deg back to starboard, then straight.
    headings = np.radians([0.0, 30.0, 20.0, 20.0])
    points = np.concatenate(
        [
            [[0.0, 0.0]],
            np.cumsum(20.0 * np.stack([np.cos(headings), np.sin(headings)], axis=-1), axis=0),
        ]
    )
    follower = TrackFollower(torch.tensor(points[None], dtype=torch.float64))
    ahead = follower.preview(torch.tensor([[5.0, 1.0]], dtype=torch.float64))
    assert float(ahead.turn_1[0]) == pytest.approx(math.radians(30.0), abs=1e-12)
    assert float(ahead.turn_2[0]) == pytest.approx(math.radians(-10.0), abs=1e-12)
    assert float(ahead.distance[0]) == pytest.approx(15.0, abs=1e-12)
    # Past the last waypoint the path runs straight on, and the distance never goes negative.
    for _ in range(len(points)):
        follower.update(torch.tensor([points[-1] + [100.0, 40.0]], dtype=torch.float64))
    assert bool(follower.finished[0])
    ahead = follower.preview(torch.tensor([points[-1] + [100.0, 40.0]], dtype=torch.float64))
    assert (float(ahead.turn_1[0]), float(ahead.turn_2[0])) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert float(ahead.distance[0]) >= 0.0


@pytest.mark.parametrize("turn_deg", [-26.0, -6.0, 19.0, 30.0])
def test_the_whole_segment_blend_puts_its_zero_cte_path_outside_the_bend(turn_deg):
    # The path a boat at zero blended CTE drives (blend_fraction 1, the shipped value). On segment b
    # at fraction s, a point y to port of b has CTE1 = y and CTE2 = (1 - s) L sin q + y cos q (its
    # distance to port of the line of c, which passes behind w_n on the outside of the bend), so
    # (1 - s) CTE1 + s CTE2 = 0 at  y = -s (1 - s) L sin q / (1 - s (1 - cos q)):
    # outside a bend of turn q by up to ~L q / 4 at mid-segment, reaching w_n heading along c.
    q, length = math.radians(turn_deg), 22.5
    w0, w1 = _t([0.0, 0.0]), _t([length, 0.0])
    w2 = _t([length + 20.0 * math.cos(q), 20.0 * math.sin(q)])
    s = np.linspace(0.05, 0.95, 19)
    lo, hi = np.full_like(s, -10.0), np.full_like(s, 10.0)
    for _ in range(60):  # bisection on y: the blended CTE grows with y
        mid = 0.5 * (lo + hi)
        pos = torch.tensor(np.stack([s * length, mid], axis=1))
        cte, _, _ = cross_track_error(
            pos,
            w0.expand(len(s), 2),
            w1.expand(len(s), 2),
            w2.expand(len(s), 2),
            blend_fraction=1.0,
        )
        above = cte.numpy() > 0.0
        hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
    expected = -s * (1 - s) * length * math.sin(q) / (1 - s * (1 - math.cos(q)))
    np.testing.assert_allclose(0.5 * (lo + hi), expected, atol=1e-9)
    assert np.all(np.sign(expected) == -np.sign(q))  # to starboard of a bend to port
