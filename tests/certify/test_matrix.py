"""``ap certify --matrix`` and ``--compare``: bad matrix files and option sets fail in one line
before anything is written; a small matrix's cells are the single certifications of the same
seeds, and its table their statistics (oracles: ``ap certify`` itself, Python's statistics, scipy's
Wilson interval); the paired comparison's McNemar test against the binomial sum by hand, its
matched pairs against plain counting, and ``--compare`` against the matrix file it stands for."""

from __future__ import annotations

import json
import math
import statistics

import pytest
from click.testing import CliRunner
from scipy.stats import binomtest

from certify.matrix import mcnemar_exact, paired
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


def exact_mcnemar_by_hand(a_only: int, b_only: int) -> float:
    """Twice the smaller tail of binomial(a_only + b_only, 1/2), capped at 1 (the textbook
    exact McNemar test, summed with math.comb)."""
    n, k = a_only + b_only, min(a_only, b_only)
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n)


@pytest.mark.parametrize(("a_only", "b_only"), [(0, 0), (1, 9), (9, 1), (5, 5), (0, 7), (30, 12)])
def test_mcnemar_exact_is_the_two_sided_binomial_sum_of_the_discordant_pairs(a_only, b_only):
    assert mcnemar_exact(a_only, b_only) == pytest.approx(exact_mcnemar_by_hand(a_only, b_only))
    assert mcnemar_exact(a_only, b_only) == mcnemar_exact(b_only, a_only)


def test_mcnemar_exact_refuses_negative_counts():
    with pytest.raises(ValueError, match="discordant"):
        mcnemar_exact(-1, 3)


def test_paired_counts_the_matched_tracks_and_differences_the_scores_per_seed():
    """Three allocators on two seeds' plans: every pair's 2 x 2 table pooled over the seeds and
    its score differences, against counting the same outcomes with plain Python."""
    import numpy as np

    rng = np.random.default_rng(7)
    outcomes = {
        (a, s): rng.random(40) < p for a, p in (("x", 0.9), ("y", 0.6), ("z", 0.5)) for s in (0, 1)
    }
    scores = {(a, s): float(rng.uniform(0, 60)) for a in "xyz" for s in (0, 1)}
    cells = [
        {"boat": "b.toml", "target_speed_kn": 30.0, "allocator": a, "seed": s,
         "finished_runs": outcomes[a, s], "report": {"score": scores[a, s]}}
        for s in (0, 1) for a in "xyz"
    ]  # fmt: skip
    rows = paired(cells)
    assert [(r["a"], r["b"]) for r in rows] == [("x", "y"), ("x", "z"), ("y", "z")]
    for r in rows:
        pairs = [(bool(fa), bool(fb)) for s in (0, 1)
                 for fa, fb in zip(outcomes[r["a"], s], outcomes[r["b"], s])]  # fmt: skip
        assert r["runs"] == len(pairs) == 80
        assert r["both"] == pairs.count((True, True))
        assert r["a_only"] == pairs.count((True, False))
        assert r["b_only"] == pairs.count((False, True))
        assert r["neither"] == pairs.count((False, False))
        assert r["mcnemar_p"] == pytest.approx(exact_mcnemar_by_hand(r["a_only"], r["b_only"]))
        diffs = [scores[r["a"], s] - scores[r["b"], s] for s in (0, 1)]
        assert r["score_difference_mean"] == pytest.approx(sum(diffs) / 2)
        assert r["seeds_a_scores_higher"] == sum(d > 0 for d in diffs)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "3"], "--seeds goes with --compare"),
        (["--compare", "pid"], "two or more different allocators"),
        (["--compare", "pid,pid"], "two or more different allocators"),
        (["--compare", "pid,damped", "--allocator", "nn"], "leave out --allocator"),
        (["--compare", "pid,nope"], "unknown allocator 'nope'"),
    ],
)
def test_bad_compare_options_are_one_clear_line_and_write_nothing(
    tmp_path, small_certify_toml, args, message
):
    result = certify(tmp_path / "out", small_certify_toml, *args)
    assert result.exit_code != 0
    assert message in result.output.strip().splitlines()[-1], result.output
    assert not any(tmp_path.iterdir())


def test_compare_and_matrix_exclude_each_other(tmp_path, small_certify_toml):
    matrix = tmp_path / "m.toml"
    matrix.write_text('allocators = ["pid"]\nseeds = [0]\n')
    result = certify(
        tmp_path / "out", small_certify_toml, "--matrix", str(matrix), "--compare", "pid,damped"
    )
    assert result.exit_code != 0 and "exclude each other" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]


@pytest.mark.slow
def test_compare_is_the_matrix_of_its_allocators_and_seeds(tmp_path, small_certify_toml):
    """``--compare pid,damped --seed 3 --seeds 2`` gives the table and pairs of the matrix file
    naming pid, damped and seeds 3, 4; each pair's table adds up to each allocator's own finished
    count in its cells' reports."""
    matrix = tmp_path / "m.toml"
    matrix.write_text('allocators = ["pid", "damped"]\nseeds = [3, 4]\n')
    by_file = certify(tmp_path / "file", small_certify_toml, "--matrix", str(matrix))
    assert by_file.exit_code == 0, by_file.output
    args = ["--compare", "pid,damped", "--seed", "3", "--seeds", "2"]
    compared = certify(tmp_path / "cmp", small_certify_toml, *args)
    assert compared.exit_code == 0, compared.output
    want = json.loads((tmp_path / "file" / "matrix.json").read_text())
    got = json.loads((tmp_path / "cmp" / "matrix.json").read_text())
    assert got == want
    (pair,) = got["paired"]
    assert (pair["a"], pair["b"], pair["seeds"]) == ("pid", "damped", [3, 4])
    finished = {}
    for c in got["cells"]:
        report = json.loads((tmp_path / "cmp" / c["cell"] / "report.json").read_text())
        finished[c["allocator"]] = (
            finished.get(c["allocator"], 0) + report["reliability"]["finished"]
        )
    assert pair["both"] + pair["a_only"] == finished["pid"]
    assert pair["both"] + pair["b_only"] == finished["damped"]
    assert pair["both"] + pair["a_only"] + pair["b_only"] + pair["neither"] == pair["runs"] == 16
    assert "McNemar" in (tmp_path / "cmp" / "matrix.md").read_text()
