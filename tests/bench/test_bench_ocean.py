"""Smoke tests of `ap bench ocean` with tiny sizes (no assertion on speed)."""

import json
import time

import pytest
from click.testing import CliRunner

from bench import ocean as ocean_bench
from cli import main
from taichi_ocean.config import ConfigError

TINY = "2x16,1x32"


def _invoke(*args: str):
    return CliRunner().invoke(main, ["--arch", "cpu", "bench", "ocean", *args])


def test_json_report_has_one_consistent_row_per_size():
    result = _invoke("--json", "--repeats", "2", "--sizes", TINY, "--no-ocean")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)  # Taichi's banner must not reach stdout
    assert report["arch"] == "cpu" and report["repeats"] == 2
    assert [(row["batch"], row["n"]) for row in report["fft"]] == [(2, 16), (1, 32)]
    for row in report["fft"]:
        assert row["taichi_ms"] > 0 and row["numpy_ms"] > 0
        assert row["ratio"] == pytest.approx(row["taichi_ms"] / row["numpy_ms"])
        assert row["rel_error"] <= 1e-5
        assert row["torch_ms"] is None  # torch.fft is compared only on CUDA
    assert report["ocean"] == [] and "no-ocean" in report["ocean_note"]


def test_table_lists_every_size():
    result = _invoke("--repeats", "1", "--sizes", TINY, "--no-ocean")
    assert result.exit_code == 0, result.output
    assert "2 x 16^2" in result.stdout and "1 x 32^2" in result.stdout
    assert "numpy ms" in result.stdout


@pytest.mark.parametrize(
    "sizes, word", [("3", "'3'"), ("2x12", "power of two"), ("0x16", "B >= 1")]
)
def test_bad_sizes_are_a_usage_error(sizes, word):
    result = _invoke("--sizes", sizes)
    assert result.exit_code == 2
    assert word in result.output


def test_config_file_overrides_defaults(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text("repeats = 1\nfft_sizes = [[1, 8]]\n")
    result = _invoke("--json", "--config", str(path), "--no-ocean")
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["repeats"] == 1
    assert [(row["batch"], row["n"]) for row in report["fft"]] == [(1, 8)]


def test_config_errors_name_file_and_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("fft_sizes = [[4, 48]]\n")
    with pytest.raises(ConfigError, match=r"bad\.toml.*fft_sizes"):
        ocean_bench.load_config(path)


def test_median_ms_measures_at_least_the_work():
    # A 5 ms sleep can only be measured as longer, never shorter.
    assert ocean_bench.median_ms(lambda: time.sleep(0.005), 3, lambda: None) >= 5.0


@pytest.mark.filterwarnings(
    "ignore:sea state"
)  # a 32² grid truncates the spectrum; fine for timing
def test_ocean_update_rows_for_every_sea_count_and_size(tmp_path):
    path = tmp_path / "ocean.toml"
    path.write_text("repeats = 1\nfft_sizes = [[1, 8]]\nocean_seas = [1, 3]\nocean_n = [32]\n")
    result = _invoke("--json", "--config", str(path))
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert [(row["seas"], row["n"]) for row in report["ocean"]] == [(1, 32), (3, 32)]
    assert all(row["update_ms"] > 0 for row in report["ocean"])
    assert report["ocean_note"] == ""
