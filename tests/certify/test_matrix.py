"""``ap certify --matrix``: bad matrix files fail in one line before anything is written; a small
matrix's cells are the single certifications of the same seeds, and its table their statistics
(oracles: ``ap certify`` itself, Python's statistics, scipy's Wilson interval)."""

from __future__ import annotations

import json
import statistics

import pytest
from click.testing import CliRunner
from scipy.stats import binomtest

from cli import main


def certify(out, config, *args):
    return CliRunner().invoke(
        main,
        ["--arch", "cpu", "certify", "--config", str(config), "--out", str(out), "--no-progress"]
        + list(args),
    )


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ('allocators = ["pid", "nope"]\nseeds = [0]\n', "unknown allocator 'nope'"),
        ('allocators = ["pid"]\nseeds = [0]\nboats = ["no_such_boat.toml"]\n', "no_such_boat.toml"),
        ('allocators = ["pid"]\nseeds = [0, 0]\n', "seeds repeat"),
        ('allocators = ["pid"]\n', "seeds"),
    ],
)
def test_a_bad_matrix_file_is_one_clear_line_and_writes_nothing(
    tmp_path, small_certify_toml, body, message
):
    matrix = tmp_path / "m.toml"
    matrix.write_text(body)
    result = certify(tmp_path / "out", small_certify_toml, "--matrix", str(matrix))
    assert result.exit_code != 0
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("Error: ") and message in last, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]


@pytest.mark.slow
def test_a_matrix_is_its_single_certifications_and_their_statistics(tmp_path, small_certify_toml):
    matrix = tmp_path / "m.toml"
    matrix.write_text('allocators = ["pid", "damped"]\nseeds = [3, 4]\n')
    result = certify(tmp_path / "out", small_certify_toml, "--matrix", str(matrix))
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "out" / "matrix.json").read_text())
    assert [(c["allocator"], c["seed"]) for c in summary["cells"]] == [
        ("pid", 3),
        ("damped", 3),
        ("pid", 4),
        ("damped", 4),
    ]
    # A cell is the single certification of its allocator and seed.
    single = certify(
        tmp_path / "single", small_certify_toml, "--seed", "4", "--allocator", "damped"
    )
    assert single.exit_code == 0, single.output
    cell = next(c for c in summary["cells"] if (c["allocator"], c["seed"]) == ("damped", 4))
    reports = {}
    for c in summary["cells"]:
        reports[(c["allocator"], c["seed"])] = json.loads(
            (tmp_path / "out" / c["cell"] / "report.json").read_text()
        )
    ref = json.loads((tmp_path / "single" / "report.json").read_text())
    got = dict(reports[("damped", 4)])
    ref.pop("execution"), got.pop("execution")
    assert got == ref, cell
    # The rows: mean and sample std of the scores, pooled reliability with Wilson's interval.
    for row in summary["rows"]:
        mine = [reports[(row["allocator"], s)] for s in (3, 4)]
        scores = [r["score"] for r in mine]
        assert row["score_mean"] == pytest.approx(statistics.fmean(scores))
        assert row["score_std"] == pytest.approx(statistics.stdev(scores))
        k = sum(r["reliability"]["finished"] for r in mine)
        n = sum(r["reliability"]["runs"] for r in mine)
        assert (row["reliability_finished"], row["reliability_runs"]) == (k, n) and n == 16
        ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
        assert row["ci95"] == pytest.approx([ci.low, ci.high], abs=1e-9)
        rows = [x for r in mine for x in r["capability_loss"]]
        assert row["capability_rows"] == len(rows) == 6
        assert row["capability_rows_finished"] == sum(x["finished"] for x in rows)
    text = (tmp_path / "out" / "matrix.md").read_text()
    assert "`pid`" in text and "`damped`" in text and "Wilson" in text
