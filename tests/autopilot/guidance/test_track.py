"""Waypoint generation (thesis sec. 3.4.5, eqs. 3.26-3.29) against numpy geometry and scipy statistics."""

import math

import numpy as np
import pytest
import torch
from scipy import stats

from autopilot.config import PidConfig, TrackConfig, load_autopilot_config
from autopilot.guidance.track import generate_tracks
from taichi_ocean.config import ConfigError


def _turns_and_lengths(tracks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed turn between consecutive segments (rad) and segment lengths (m), with numpy."""
    seg = np.diff(tracks, axis=1)
    heading = np.arctan2(seg[..., 1], seg[..., 0])
    turn = np.angle(np.exp(1j * np.diff(heading, axis=1)))
    return turn, np.hypot(seg[..., 0], seg[..., 1])


def test_shape_and_first_two_points_straight_ahead():
    rng = np.random.default_rng(3)
    start = rng.uniform(-100, 100, size=(64, 2))
    heading = rng.uniform(-math.pi, math.pi, size=64)
    tracks = generate_tracks(
        64,
        11,
        start_xy=torch.tensor(start),
        start_heading_rad=torch.tensor(heading),
        dtype=torch.float64,
    ).numpy()
    assert tracks.shape == (64, 40, 2)
    forward = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    near, far = TrackConfig().start_ahead_m
    np.testing.assert_allclose(tracks[:, 0], start + near * forward, atol=1e-9)
    np.testing.assert_allclose(tracks[:, 1], start + far * forward, atol=1e-9)


def test_turns_within_span_and_distances_within_limits_are_uniform():
    span = math.radians(60.0)
    tracks = generate_tracks(500, 5, angle_span_rad=span, dtype=torch.float64).numpy()
    turn, length = _turns_and_lengths(tracks)
    turn, length = turn.ravel(), length[:, 1:].ravel()  # segment 0 is the fixed start segment
    assert np.all(np.abs(turn) <= span / 2 + 1e-9)
    assert np.all((length >= 15.0 - 1e-9) & (length <= 30.0 + 1e-9))
    # Uniform q and d (eq. 3.29): Kolmogorov-Smirnov against scipy's uniform distributions.
    assert stats.kstest(turn, stats.uniform(loc=-span / 2, scale=span).cdf).pvalue > 1e-3
    assert stats.kstest(length, stats.uniform(loc=15.0, scale=15.0).cdf).pvalue > 1e-3
    # The track continues forward (the intended reading of eq. 3.26): no segment turns back.
    assert np.all(np.abs(turn) < math.pi / 2)


def test_per_boat_span_and_straight_track():
    spans = torch.tensor([0.0, math.radians(12.0), math.radians(52.0)], dtype=torch.float64)
    tracks = generate_tracks(3, 8, angle_span_rad=spans, dtype=torch.float64).numpy()
    turn, _ = _turns_and_lengths(tracks)
    np.testing.assert_allclose(turn[0], 0.0, atol=1e-12)  # span 0: a straight line
    assert np.abs(turn[1]).max() <= math.radians(6.0) + 1e-9
    assert np.abs(turn[2]).max() <= math.radians(26.0) + 1e-9
    assert np.abs(turn[2]).max() > math.radians(6.0)


def test_determinism_by_seed():
    a = generate_tracks(16, 42)
    b = generate_tracks(16, 42)
    c = generate_tracks(16, 43)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)
    gen = torch.Generator().manual_seed(42)
    first = generate_tracks(16, gen)
    second = generate_tracks(16, gen)  # the generator has advanced
    assert torch.equal(first, a) and not torch.allclose(first, second)


def test_device_and_dtype_follow_the_request():
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    ref = generate_tracks(4, 1, dtype=torch.float64)
    for device in devices:
        got = generate_tracks(4, 1, device=device, dtype=torch.float32)
        assert got.device.type == device and got.dtype == torch.float32
        torch.testing.assert_close(got.cpu().double(), ref, rtol=1e-6, atol=1e-4)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="num_tracks"):
        generate_tracks(0, 1)
    with pytest.raises(ValueError, match="start_xy"):
        generate_tracks(3, 1, start_xy=torch.zeros(2, 2))
    with pytest.raises(TypeError, match="seed"):
        generate_tracks(3, 1.5)
    with pytest.raises(ValueError, match="distance_min_m"):
        TrackConfig(distance_min_m=20.0, distance_max_m=10.0)


def test_shipped_config_and_bad_toml(tmp_path):
    cfg = load_autopilot_config()
    assert cfg.track.num_waypoints == 40 and cfg.track.angle_span_deg == 60.0
    # The code defaults are the thesis gains (sec. 3.3.1, 6.2); the shipped TOML tunes them for the
    # Test boat (tests/autopilot/control/test_regulator_tuning.py) and trains behind the run-time Kd (the
    # thesis's 1.5x rise of D was for its own loop; autopilot.toml gives the measurements).
    default = PidConfig()
    thesis = (default.kp_deg_per_m, default.ki_deg_per_m_s, default.kd_deg_s_per_m)
    assert thesis == (0.5, 1.4, 10.0)
    assert default.kd_run_deg_s_per_m == 15.0
    assert cfg.pid.kd_run_deg_s_per_m == cfg.pid.kd_deg_s_per_m
    bad = tmp_path / "ap.toml"
    bad.write_text("[track]\ndistance_min_m = 'far'\n")
    with pytest.raises(ConfigError, match=r"ap\.toml.*track\.distance_min_m"):
        load_autopilot_config(bad)
    bad.write_text("[pid]\nkp = 1.0\n")
    with pytest.raises(ConfigError, match=r"ap\.toml.*unknown field.*kp"):
        load_autopilot_config(bad)
