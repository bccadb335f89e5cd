"""The latched failsafe state machine: escalation thresholds computed by hand from the nominal
intervals and the alarm multiples, latching until re-engagement, engage refusal, modes and the
engage state and fault code they send."""

import math

import pytest

from autopilot.bus.commands import EngageState, FaultCode
from autopilot.drive.config import AlarmConfig, NominalIntervals, load_drive_toml
from autopilot.drive.failsafe import Action, AlarmKind, Failsafe, InputDeadline, Mode
from autopilot.drive.inputs import input_streams

ALARMS = AlarmConfig(warn_intervals=3.0, deadline_intervals=4.0, disengage_intervals=20.0)
EPS = 1e-9


def make_failsafe() -> Failsafe:
    intervals = NominalIntervals()
    return Failsafe(
        {
            s.name: InputDeadline.from_interval(intervals.of(s.pgn_name), ALARMS, s.feedback)
            for s in input_streams(2)
        }
    )


def fresh(fs: Failsafe) -> dict[str, float]:
    return {name: 0.0 for name in fs.deadlines}


def test_deadlines_are_the_multiples_of_the_canboat_intervals():
    fs = make_failsafe()
    # 129025 and 127250 at 100 ms, 129026 at 250 ms: 3, 4 and 20 intervals
    assert fs.deadlines["position"].warn_s == pytest.approx(0.3)
    assert fs.deadlines["position"].neutral_s == pytest.approx(0.4)
    assert fs.deadlines["position"].disengage_s == pytest.approx(2.0)
    assert fs.deadlines["heading"].neutral_s == pytest.approx(0.4)
    assert fs.deadlines["cog_sog"].neutral_s == pytest.approx(1.0)
    assert fs.deadlines["cog_sog"].disengage_s == pytest.approx(5.0)
    assert fs.deadlines["engine_1"].feedback and not fs.deadlines["position"].feedback
    # the shipped deadlines lie within the accepted 3-5 intervals
    shipped = load_drive_toml().drive.alarms
    assert 3.0 <= shipped.deadline_intervals <= 5.0


def test_stale_input_escalates_warn_neutral_disengage_at_the_thresholds():
    fs = make_failsafe()
    assert fs.engage(fresh(fs)) is None and fs.mode is Mode.ENGAGED
    ages = fresh(fs)
    steps = [
        (0.3, None),
        (0.3 + EPS, Action.WARN),
        (0.4, None),
        (0.4 + EPS, Action.NEUTRAL),
        (2.0, None),
        (2.0 + EPS, Action.DISENGAGE),
    ]
    for age, expected in steps:
        ages["position"] = age
        raised = fs.check_inputs(ages, now=age)
        assert [a.action for a in raised] == ([] if expected is None else [expected]), age
    assert fs.mode is Mode.FAULT
    assert fs.fault is FaultCode.INPUT_TIMEOUT
    assert fs.engage_state is EngageState.FAULT


def test_mode_after_each_stage():
    fs = make_failsafe()
    fs.engage(fresh(fs))
    ages = fresh(fs)
    ages["heading"] = 0.35
    fs.check_inputs(ages, 0.0)
    assert fs.mode is Mode.ENGAGED  # a warning does not touch the drives
    ages["heading"] = 0.45
    fs.check_inputs(ages, 0.0)
    assert fs.mode is Mode.NEUTRAL and fs.engage_state is EngageState.ENGAGED
    assert fs.in_control


def test_a_jump_past_several_thresholds_raises_only_the_highest():
    fs = make_failsafe()
    fs.engage(fresh(fs))
    ages = fresh(fs)
    ages["engine_0"] = 5.0
    (alarm,) = fs.check_inputs(ages, 1.0)
    assert (alarm.kind, alarm.action, alarm.source) == (
        AlarmKind.DRIVE_FEEDBACK_STALE,
        Action.DISENGAGE,
        "engine_0",
    )
    assert alarm.fault_code is FaultCode.DRIVE_FEEDBACK_LOST
    assert fs.mode is Mode.FAULT


def test_alarms_latch_until_the_operator_re_engages():
    fs = make_failsafe()
    fs.engage(fresh(fs))
    ages = fresh(fs)
    ages["cog_sog"] = 1.5
    assert len(fs.check_inputs(ages, 1.0)) == 1
    assert fs.check_inputs(ages, 1.1) == []  # latched: not raised again
    ages["cog_sog"] = 0.0  # the input comes back ...
    assert fs.check_inputs(ages, 1.2) == []
    assert fs.mode is Mode.NEUTRAL  # ... and neutral holds
    assert fs.engage(ages) is None  # the operator re-engages: latches cleared
    assert fs.mode is Mode.ENGAGED and fs.fault is FaultCode.NONE
    ages["cog_sog"] = 1.5
    assert len(fs.check_inputs(ages, 2.0)) == 1  # raised anew after re-engagement


def test_engage_is_refused_while_an_input_is_missing_or_stale():
    fs = make_failsafe()
    ages = fresh(fs)
    del ages["rate_of_turn"]
    ages["drive_angle_1"] = 0.41
    refusal = fs.engage(ages)
    assert "rate_of_turn" in refusal and "drive_angle_1" in refusal
    assert fs.mode is Mode.STANDBY
    ages["rate_of_turn"], ages["drive_angle_1"] = 0.0, 0.4  # exactly at the deadline: accepted
    assert fs.engage(ages) is None


def test_nothing_escalates_while_disengaged():
    fs = make_failsafe()
    assert fs.check_inputs({}, 0.0) == []
    assert fs.mode is Mode.STANDBY and fs.engage_state is EngageState.STANDBY


def test_alarm_actions_and_operator_transitions():
    fs = make_failsafe()
    warn = fs.alarm(AlarmKind.CAN_ERROR, "bus", Action.NEUTRAL, "x", 0.0)
    assert warn is not None and fs.mode is Mode.STANDBY  # logged, but no drives to neutralise
    fs.engage(fresh(fs))
    fs.alarm(AlarmKind.NONFINITE_OUTPUT, "allocator", Action.NEUTRAL, "nan", 1.0)
    assert fs.mode is Mode.NEUTRAL and fs.fault is FaultCode.INPUT_INVALID
    fs.alarm(AlarmKind.ENGAGE_LINK_LOST, "helm", Action.DISENGAGE, "lost", 2.0)
    assert fs.mode is Mode.FAULT and fs.fault is FaultCode.ENGAGE_LINK_LOST
    fs.engage(fresh(fs))
    fs.disengage()
    assert fs.mode is Mode.STANDBY
    fs.engage(fresh(fs))
    fs.alarm(AlarmKind.CROSS_TRACK_LIMIT, "route", Action.NEUTRAL, "far", 3.0)
    assert fs.fault is FaultCode.CROSS_TRACK_LIMIT
    fs.finish_route()
    assert fs.mode is Mode.STANDBY and fs.fault is FaultCode.ROUTE_FINISHED


def test_every_alarm_kind_has_a_fault_code():
    for kind in AlarmKind:
        alarm = make_failsafe().alarm(kind, "x", Action.WARN, "m", 0.0)
        assert isinstance(alarm.fault_code, FaultCode)


def test_bad_alarm_config_is_named():
    with pytest.raises(ValueError, match="warn_intervals < deadline_intervals"):
        AlarmConfig(warn_intervals=5.0, deadline_intervals=4.0)
    with pytest.raises(ValueError, match="cte_limit_m"):
        AlarmConfig(cte_limit_m=-1.0)
    with pytest.raises(ValueError, match="position_rapid"):
        NominalIntervals(position_rapid=math.nan)
