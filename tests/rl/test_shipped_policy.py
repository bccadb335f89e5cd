"""The shipped policy driven through a short certification, against the report recorded with it.

`rl/policies/check_report.json` is what `ap --arch cpu certify --allocator nn --config
rl/policies/check_certify.toml --seed 0` wrote for the policy in `rl/policies/`. Certification is
deterministic for a seed and arch (docs/certification.md), so the same command must give the same
figures: a change of the plant, the regulator, the observation, the action mapping or the policy
files that moves what the shipped `nn` does fails here, and the policy is then retrained, or the
check re-recorded, on purpose (rl/policies/README.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli import main

POLICIES = Path(__file__).resolve().parents[2] / "rl" / "policies"
CHECK_CONFIG = POLICIES / "check_certify.toml"
CHECK_REPORT = POLICIES / "check_report.json"
REL = 1e-3
"""Relative tolerance of the continuous figures, which the report rounds to 4-6 digits: another
CPU's float rounding may move the last digit, a change of behaviour moves more."""


def _rows(report: dict) -> list[tuple]:
    """Every test-track and capability row: its identity and whether it finished."""
    return [
        (r.get("disturbance"), r.get("case"), r["angle_deg"], r["finished"])
        for r in report["tracks"] + report["capability_loss"]
    ]


@pytest.mark.slow
def test_the_shipped_policy_certifies_as_recorded(tmp_path):
    out = tmp_path / "check"
    args = ["--arch", "cpu", "certify", "--allocator", "nn", "--config", str(CHECK_CONFIG)]
    result = CliRunner().invoke(main, args + ["--seed", "0", "--out", str(out), "--no-progress"])
    assert result.exit_code == 0, result.output
    got = json.loads((out / "report.json").read_text())
    want = json.loads(CHECK_REPORT.read_text())
    assert got["allocator"] == want["allocator"] == "nn"
    assert _rows(got) == _rows(want)
    assert got["reliability"]["finished"] == want["reliability"]["finished"]
    assert got["reliability"]["failures"] == want["reliability"]["failures"]
    assert got["score"] == pytest.approx(want["score"], rel=REL)
    for g, w in zip(
        got["tracks"] + got["capability_loss"], want["tracks"] + want["capability_loss"]
    ):
        for key in ("cte_mean_m", "cte_max_m", "velocity_pct"):
            assert g[key] == pytest.approx(w[key], rel=REL), (g, key)
