"""Score (eqs. 5.1, 5.2) and tier (Table 5.1) against the thesis's own numbers (sec. 5.4)."""

import math

import pytest

import certify
from certify.score import ScoreStandard

# Table 4.1, autopilot, high disturbance: (angle deg, velocity % of max speed, mean CTE m, max CTE m).
TABLE_4_1_HIGH = [(6, 92.36, 0.594, 1.96), (19, 91.80, 0.832, 2.21), (26, 88.58, 1.157, 3.62)]


def test_thesis_autopilot_scores_55_73_tier_2():
    rows = [(a, v / 100.0, mean, peak) for a, v, mean, peak in TABLE_4_1_HIGH]
    total = sum(certify.track_score(*row) for row in rows)
    assert round(total, 2) == 55.73  # sec. 5.4
    assert certify.total_score(rows) == pytest.approx(total)
    assert certify.tier(total) == 2


def test_first_row_by_hand():
    # 2·6 · (5 - 0.594)/5 · (10 - 1.96)/10 · (1.045 - |1 - 0.9236|) = 8.2349
    by_hand = 12 * (4.406 / 5) * (8.04 / 10) * (1.045 - 0.0764)
    assert certify.track_score(6, 0.9236, 0.594, 1.96) == pytest.approx(by_hand, rel=1e-12)


def test_theoretical_maximum_and_perfect_score():
    assert certify.max_score() == pytest.approx(106.59)  # 2·(6+19+26)·1.045
    assert certify.total_score([(a, 1.0, 0.0, 0.0) for a in (6, 19, 26)]) == pytest.approx(106.59)
    # "99.94 ≈ 100 when all CTE_mean = 0.1, CTE_max = 0.15 and v_mean differs 3 % from the target".
    for ratio in (0.97, 1.03):
        perfect = certify.total_score([(a, ratio, 0.1, 0.15) for a in (6, 19, 26)])
        assert round(perfect, 2) == 99.94


@pytest.mark.parametrize(
    "args",
    [
        (19, 0.9, 5.0, 6.0),  # CTE_mean >= 5 m
        (19, 0.9, 1.0, 10.0),  # CTE_max >= 10 m
        (19, 0.5, 1.0, 2.0),  # |1 - v/v_target| >= 0.5, slow
        (19, 1.5, 1.0, 2.0),  # and fast
    ],
)
def test_zero_rules_eq_5_2(args):
    assert certify.track_score(*args) == 0.0


def test_just_inside_the_zero_rules_is_positive():
    assert certify.track_score(19, 0.5001, 4.999, 9.999) > 0.0


def test_tiers_table_5_1():
    assert certify.tier(0.0) == 0
    assert [
        certify.tier(s) for s in (0.01, 24.99, 25.0, 64.99, 65.0, 84.99, 85.0, 94.99, 95.0, 106.59)
    ] == [1, 1, 2, 2, 3, 3, 4, 4, 5, 5]


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="cte_mean_m"):
        certify.track_score(6, 1.0, -0.1, 1.0)
    with pytest.raises(ValueError, match="velocity_ratio"):
        certify.track_score(6, math.nan, 0.1, 1.0)
    with pytest.raises(ValueError, match="cte_max_m.*below"):
        certify.track_score(6, 1.0, 2.0, 1.0)
    with pytest.raises(ValueError, match="score"):
        certify.tier(-1.0)
    with pytest.raises(ValueError, match="tier_upper_bounds"):
        ScoreStandard(tier_upper_bounds=(25.0, 20.0))
