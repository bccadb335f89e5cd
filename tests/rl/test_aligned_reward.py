"""rl.aligned_reward: the certification-aligned reward against its formula evaluated with NumPy,
and the property that makes failing never pay: for any discount, continuing (to the time limit or
to a later failure) returns at least what failing now does, whatever the states on the way."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.config import load_autopilot_config
from autopilot.sim.end_conditions import EndReason
from rl import aligned_reward
from rl.config import load_train_config
from taichi_ocean.config import ConfigError

CFG = load_train_config().aligned_reward
MAX_CTE = load_autopilot_config().end.max_cte_m
DT = 0.05
T_MAX = 40


def _state(progress, speed, target, cte, max_before, action, previous, residual=None):
    def t(x):
        return torch.as_tensor(np.asarray(x, dtype=np.float64))

    return aligned_reward.AlignedRewardState(
        t(progress),
        t(speed),
        t(target),
        t(cte),
        t(max_before),
        t(action),
        t(previous),
        None if residual is None else t(residual),
    )


def test_the_terms_are_the_module_s_formula():
    rng = np.random.default_rng(4)
    b = 64
    target = rng.uniform(5.0, 16.0, b)
    progress = rng.uniform(-30.0, 30.0, b)
    speed = rng.uniform(0.0, 30.0, b)
    cte = rng.uniform(-14.0, 14.0, b)
    before = rng.uniform(0.0, 10.0, b)
    action, previous = rng.uniform(-1.5, 1.5, (2, b, 4))
    residual = np.tanh(action)
    got = aligned_reward.step_reward(
        _state(progress, speed, target, cte, before, action, previous, residual), DT, CFG, MAX_CTE
    )
    off = np.minimum(np.abs(cte), MAX_CTE)
    expected = (
        DT
        * (
            CFG.progress_weight * np.clip(progress, -1.5 * target, 1.5 * target) / target
            - CFG.cte_weight * off / CFG.cte_scale_m
            - CFG.speed_weight * np.minimum(np.abs(1.0 - speed / target), 1.0)
            - CFG.action_rate_weight
            * np.mean(((np.clip(action, -1, 1) - np.clip(previous, -1, 1)) / 2.0) ** 2, axis=-1)
            - CFG.residual_weight * np.mean(residual**2, axis=-1)
        )
        - CFG.max_cte_weight * np.maximum(off - before, 0.0) / CFG.cte_scale_m
    )
    assert CFG.progress_cap == 1.5
    np.testing.assert_allclose(got.total.numpy(), expected, rtol=1e-12, atol=1e-12)
    parts = got.progress + got.cte + got.speed + got.action_rate + got.residual + got.max_cte_growth
    np.testing.assert_allclose(parts.numpy(), expected, rtol=1e-12, atol=1e-12)
    # Without a residual (the thesis's increments) the term is zero.
    plain = aligned_reward.step_reward(
        _state(progress, speed, target, cte, before, action, previous), DT, CFG, MAX_CTE
    )
    assert (plain.residual == 0).all()
    np.testing.assert_allclose(
        (plain.total - got.total).numpy(), -got.residual.numpy(), rtol=1e-9, atol=1e-12
    )


def _episode_rewards(draw, steps, max_cte):
    """Rewards of ``steps`` arbitrary steps (any speeds, CTEs and actions) from an episode whose
    largest |CTE| so far is ``max_cte``, carried along as the environment carries it; and that
    largest |CTE| at the end."""
    rewards = []
    previous = np.zeros(4)
    for _ in range(steps):
        progress = draw(st.floats(-50.0, 50.0))
        speed = draw(st.floats(0.0, 50.0))
        cte = draw(st.floats(-20.0, 20.0))
        action = np.array(draw(st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4)))
        terms = aligned_reward.step_reward(
            _state(
                [progress],
                [speed],
                [15.0],
                [cte],
                [max_cte],
                [action],
                [previous],
                [np.tanh(action)],
            ),
            DT,
            CFG,
            MAX_CTE,
        )
        rewards.append(float(terms.total[0]))
        max_cte = max(max_cte, min(abs(cte), MAX_CTE))
        previous = action
    return rewards, max_cte


def _failure(step_count, max_cte, cfg=CFG, gamma=None):
    reason = torch.tensor([int(EndReason.CTE)])
    worst = torch.tensor([max_cte], dtype=torch.float64)
    count = torch.tensor([step_count])
    return float(
        aligned_reward.end_rewards(reason, count, worst, T_MAX, DT, cfg, MAX_CTE, gamma)[0]
    )


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.data(), st.integers(0, T_MAX - 1), st.floats(0.0, 12.0), st.floats(0.5, 1.0), st.booleans()
)
def test_continuing_always_beats_failing(data, t, max_cte, gamma, fails_later):
    """At step t, with the episode's largest |CTE| so far ``max_cte``, the agent can fail now
    (-P(t)) or go on for k steps of any states and then fail (-P(t + k)) or reach the time limit
    (0, as the run bootstraps nothing past it here)."""
    max_cte = min(max_cte, MAX_CTE)
    fail_now = _failure(t, max_cte)
    k = data.draw(st.integers(1, T_MAX - t))
    rewards, max_after = _episode_rewards(data.draw, k, max_cte)
    later = _failure(t + k, max_after) if fails_later and t + k < T_MAX else 0.0
    go_on = sum(r * gamma**i for i, r in enumerate(rewards)) + later * gamma ** len(rewards)
    assert go_on >= fail_now - 1e-9
    # And a failure costs more than the rest of the episode could earn.
    gain, _ = aligned_reward.step_bounds(DT, CFG, MAX_CTE)
    assert -fail_now > (T_MAX - t) * gain
    assert max(rewards) <= gain + 1e-12


DISCOUNTED = dataclasses.replace(CFG, failure_bound="discounted")


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    st.data(), st.integers(0, T_MAX - 1), st.floats(0.0, 12.0), st.floats(0.5, 0.99), st.booleans()
)
def test_with_the_discounted_bound_continuing_beats_failing_for_that_discount(
    data, t, max_cte, gamma, fails_later
):
    """failure_bound = "discounted": the same property for the training discount gamma, with a
    penalty that does not depend on the time left."""
    max_cte = min(max_cte, MAX_CTE)
    fail_now = _failure(t, max_cte, DISCOUNTED, gamma)
    assert fail_now == pytest.approx(_failure(0, max_cte, DISCOUNTED, gamma), rel=1e-12)
    k = data.draw(st.integers(1, T_MAX - t))
    rewards, max_after = _episode_rewards(data.draw, k, max_cte)
    later = _failure(t + k, max_after, DISCOUNTED, gamma) if fails_later else 0.0
    go_on = sum(r * gamma**i for i, r in enumerate(rewards)) + later * gamma ** len(rewards)
    assert go_on >= fail_now - 1e-9
    gain, loss = aligned_reward.step_bounds(DT, CFG, MAX_CTE)
    # The discounted rest of any episode earns less than the failure costs ...
    assert -fail_now > gain / (1.0 - gamma)
    # ... and the penalty is (E + B) / (1 - gamma) plus the margin and the uncharged growth.
    uncharged = CFG.max_cte_weight * (MAX_CTE - max_cte) / CFG.cte_scale_m
    want = CFG.failure_margin + uncharged + (gain + loss) / (1.0 - gamma)
    assert -fail_now == pytest.approx(want, rel=1e-12)


def test_the_discounted_bound_needs_a_discount_below_one():
    with pytest.raises(ValueError, match="discount in"):
        _failure(0, 0.0, DISCOUNTED, None)
    with pytest.raises(ValueError, match="discount in"):
        _failure(0, 0.0, DISCOUNTED, 1.0)


def test_finishing_and_the_time_limit_cost_nothing_and_each_failure_costs_the_same():
    reasons = torch.tensor([int(r) for r in EndReason])
    worst = torch.full((len(reasons),), 3.0, dtype=torch.float64)
    got = aligned_reward.end_rewards(
        reasons, torch.full((len(reasons),), 7), worst, T_MAX, DT, CFG, MAX_CTE
    )
    for reason, reward in zip(EndReason, got.tolist(), strict=True):
        if reason in aligned_reward.FAILURES:
            assert reward == pytest.approx(got[int(EndReason.CTE)].item()) and reward < 0.0
        else:
            assert reward == 0.0, reason


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("reward_law", "curiosity", "reward_law"),
        ("aligned_reward.cte_scale_m", 0.0, "cte_scale_m"),
        ("aligned_reward.speed_weight", -1.0, "speed_weight"),
    ],
)
def test_bad_reward_settings_name_the_field(tmp_path, key, value, match):
    from rl.config import DEFAULT_CONFIG_PATH, load_train_config

    text = DEFAULT_CONFIG_PATH.read_text()
    section, _, field = key.rpartition(".")
    lines = text.splitlines()
    start = lines.index(f"[{section}]") + 1 if section else 0
    for i in range(start, len(lines)):
        if lines[i].split("=")[0].strip() == field:
            lines[i] = f"{field} = {value!r}".replace("'", '"')
            break
    else:
        raise AssertionError(f"{key} not in train.toml")
    path = tmp_path / "train.toml"
    path.write_text("\n".join(lines))
    with pytest.raises(ConfigError, match=match):
        load_train_config(path)


def test_the_shipped_law_is_the_thesis_s():
    """The shipped policy was trained on eqs. 3.30-3.36; the config says so."""
    assert load_train_config().reward_law == "thesis"
    assert dataclasses.is_dataclass(CFG)
