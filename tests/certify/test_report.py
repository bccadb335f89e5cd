"""``ap certify`` end to end on a small test-only scenario file: report fields, reproducibility,
outputs, bad input. References: eq. 5.1/5.2 and Table 5.1 typed in here, scipy's Wilson interval,
mcap's reader."""

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner
from mcap.reader import make_reader
from scipy.stats import binomtest

from autopilot.config import DEFAULT_CONFIG_PATH as AUTOPILOT_TOML
from certify.report import FAILURES
from cli import main


def certify(out: Path, config: Path, *args: str):
    return CliRunner().invoke(
        main,
        [
            "--arch",
            "cpu",
            "certify",
            "--config",
            str(config),
            "--out",
            str(out),
            "--no-progress",
            *args,
        ],
    )


def eq_5_1(angle, ratio, mean, peak):
    """Thesis eq. 5.1 with the zero rules of eq. 5.2, typed from the text."""
    if mean >= 5 or peak >= 10 or abs(1 - ratio) >= 0.5:
        return 0.0
    return 2 * angle * (5 - mean) / 5 * (10 - peak) / 10 * (1.045 - abs(1 - ratio))


def table_5_1(score):
    return (
        0
        if score == 0
        else 1
        if score < 25
        else 2
        if score < 65
        else 3
        if score < 85
        else 4
        if score < 95
        else 5
    )


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory, small_certify_toml):
    base = tmp_path_factory.mktemp("certify")
    results = [certify(base / name, small_certify_toml, "--seed", "5") for name in ("a", "b")]
    return base, results


def test_report_fields_are_present_and_consistent(two_runs):
    base, results = two_runs
    assert results[0].exit_code == 0, results[0].output
    report = json.loads((base / "a" / "report.json").read_text())
    assert report["allocator"] == "pid" and report["seed"] == 5 and report["arch"] == "cpu"
    assert {"ap", "taichi", "torch", "numpy"} <= set(report["versions"])
    rel = report["reliability"]
    assert rel["runs"] == 8 and 0 <= rel["finished"] <= rel["runs"]
    assert rel["success_rate"] == pytest.approx(rel["finished"] / rel["runs"])
    lo, hi = rel["ci95"]
    assert lo <= rel["success_rate"] <= hi
    ref = binomtest(rel["finished"], rel["runs"]).proportion_ci(0.95, method="wilson")
    assert (lo, hi) == pytest.approx((ref.low, ref.high), abs=1e-5)
    assert set(rel["failures"]) == set(FAILURES)
    assert rel["finished"] + sum(rel["failures"].values()) == rel["runs"]
    assert rel["km"] > 0 and rel["km_finished"] <= rel["km"] + 1e-9

    assert [(r["angle_deg"], r["disturbance"]) for r in report["tracks"]] == [
        (6, "low"),
        (6, "high"),
        (19, "low"),
        (19, "high"),
        (26, "low"),
        (26, "high"),
    ]
    assert [(r["case"], r["angle_deg"]) for r in report["capability_loss"]] == [
        ("L2", 6),
        ("L2", 19),
        ("L2", 26),
    ]
    for row in report["tracks"] + report["capability_loss"]:
        assert {
            "angle_deg",
            "disturbance",
            "velocity_pct",
            "cte_mean_m",
            "cte_max_m",
            "finished",
        } <= set(row)
        assert row["cte_max_m"] >= row["cte_mean_m"] >= 0 and row["velocity_pct"] > 0
        assert row["finished"] == (row["finished_runs"] == row["runs"])
    # Score: eq. 5.1 over the high-disturbance rows (an unfinished row scores 0), Table 5.1 tier.
    expected = sum(
        eq_5_1(r["angle_deg"], r["velocity_pct"] / 100, r["cte_mean_m"], r["cte_max_m"])
        if r["finished"]
        else 0.0
        for r in report["tracks"]
        if r["disturbance"] == "high"
    )
    assert report["score"] == pytest.approx(expected, abs=1e-3)
    assert report["tier"] == table_5_1(report["score"])
    assert report["target_speed_kn"] == pytest.approx(30.0)  # the Test boat's top speed
    # The regulator pid ran behind: the shipped [pid] of autopilot.toml, as read by tomllib.
    shipped = tomllib.loads(AUTOPILOT_TOML.read_text())["pid"]
    assert report["regulator"] == pytest.approx(shipped)
    assert f"Kd {shipped['kd_run_deg_s_per_m']:g} deg s/m" in results[0].output


def test_the_same_seed_gives_identical_json(two_runs):
    base, results = two_runs
    assert all(r.exit_code == 0 for r in results), results[1].output
    assert (base / "a" / "report.json").read_bytes() == (base / "b" / "report.json").read_bytes()


def test_outputs_tables_plots_and_a_log_that_ap_review_reads(two_runs, tmp_path):
    base, results = two_runs
    out = base / "a"
    for text in (results[0].output, (out / "report.md").read_text()):
        assert "Table 4.1" in text and "Table 4.5" in text and "Wilson" in text
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 6 + 3
    assert all((out / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    timing = json.loads((out / "timing.json").read_text())
    assert timing["wall_s"] > 0 and timing["boat_steps_per_s"] > 0
    report = json.loads((out / "report.json").read_text())
    assert "wall" not in json.dumps(report)
    with open(out / "certify.mcap", "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    runs = {t.split("/")[2] for t in topics}
    assert len(runs) == 6 + 3
    assert all(f"/run/{r}/hull" in topics and f"/run/{r}/end" in topics for r in runs)
    review = CliRunner().invoke(
        main,
        [
            "review",
            str(out / "certify.mcap"),
            "--out",
            str(tmp_path / "review"),
            "--json",
            "--no-plots",
        ],
    )
    assert review.exit_code == 0, review.output
    metrics = json.loads(review.output[review.output.index("[") :])
    ends = {m["run_id"]: m["end_condition"] for m in metrics}
    rows = report["tracks"] + report["capability_loss"]
    assert sorted(ends.values()) == sorted(c.lower() for r in rows for c in r["end_conditions"])


def test_bad_input_gives_a_clear_error_and_leaves_nothing(
    tmp_path, small_certify_toml, small_certify_config, write_certify_toml
):
    cases = [
        (["--allocator", "nope"], "unknown allocator 'nope'"),
        (["--allocator", str(tmp_path / "missing_policy.pt")], "not found"),
        (["--runs", "0"], "--runs"),
        (["--target-speed", "0"], "--target-speed"),
    ]
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00not a policy\xff" * 10)
    cases.append((["--allocator", str(corrupt)], "corrupt"))  # via the trained allocator's loader
    for args, message in cases:
        result = certify(tmp_path / "out", small_certify_toml, *args)
        assert result.exit_code != 0 and message in result.output, (args, result.output)
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    result = certify(blocker / "out", small_certify_toml)
    assert result.exit_code != 0 and "cannot write the report" in result.output
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("x")
    result = certify(full, small_certify_toml)
    assert result.exit_code != 0 and "--force" in result.output
    assert sorted(p.name for p in full.iterdir()) == ["keep.txt"]
    # A failure after the output was started (a bad ocean grid) removes the partial directory.
    small = small_certify_config
    bad = dataclasses.replace(small, ocean=dataclasses.replace(small.ocean, resolution=100))
    bad_toml = write_certify_toml(bad, tmp_path / "bad.toml")
    result = certify(tmp_path / "late", bad_toml)
    assert result.exit_code != 0 and "resolution" in result.output
    leftovers = {p.name for p in tmp_path.iterdir()} - {"a_file", "full", "corrupt.pt", "bad.toml"}
    assert leftovers == set(), leftovers
