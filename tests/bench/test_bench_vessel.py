"""Smoke test of `ap bench vessel` at tiny sizes: the command runs and its numbers are consistent."""

import json

from click.testing import CliRunner

from cli import main


def test_bench_vessel_json_is_consistent(tmp_path):
    config = tmp_path / "bench.toml"
    config.write_text("calls = 1\nrepeats = 1\nnumpy_boats = 2\nnumpy_repeats = 1\nocean_n = 64\n")
    result = CliRunner().invoke(
        main,
        ["--arch", "cpu", "bench", "vessel", "--boats", "3", "--json", "--config", str(config)],
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert [t["boats"] for t in report["timings"]] == [3]
    for t in report["timings"]:
        physics_steps_per_s = 1e3 / t["step_ms"] * t["substeps"]
        assert abs(t["boat_steps_per_s"] / (t["boats"] * physics_steps_per_s) - 1.0) < 1e-9
        assert abs(t["triangles_per_s"] / t["boat_steps_per_s"] - report["triangles"]) < 1e-6
        # one fused simulator kernel plus the ocean's update launches, per step() call
        assert 2.0 <= t["launches_per_step"] <= 20.0
        # at least the per-triangle slamming history (4 B) and the per-vertex depths
        assert t["bytes_per_boat"] > 4 * report["triangles"]
    assert report["numpy_over_taichi"] > 0.0
    assert report["peak_rss_bytes"] > 0


def test_bench_vessel_rejects_bad_boat_counts():
    result = CliRunner().invoke(main, ["--arch", "cpu", "bench", "vessel", "--boats", "0,2"])
    assert result.exit_code != 0
    assert "boat count" in result.output
