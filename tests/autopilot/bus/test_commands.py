"""Command frames against cantools reading the shipped DBC, and the CRC against crccheck and the
CRC catalogue's check value."""

from __future__ import annotations

import math

import cantools
import pytest
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.bus import commands as cc
from autopilot.bus import crc, dbc, e2e

DB = dbc.CommandDatabase.load()
REF = cantools.database.load_file(str(dbc.DEFAULT_DBC), strict=True)
E2E = (dbc.COUNTER_SIGNAL, dbc.CRC_SIGNAL)


def reference_crc(message: dbc.MessageDef, data: bytes) -> int:
    """crccheck's CRC-8 SAE J1850 over identifier (4 bytes LE) and the payload less the CRC byte."""
    k = message.crc_byte
    return Crc8SaeJ1850.calc(message.frame_id.to_bytes(4, "little") + data[:k] + data[k + 1 :])


# --- CRC -------------------------------------------------------------------------------------


def test_crc_catalogue_check_value():
    # CRC-8/SAE-J1850 in the CRC catalogue: check = 0x4B for b"123456789"
    assert crc.crc8_sae_j1850(b"123456789") == 0x4B


@given(st.binary(max_size=16))
def test_crc_matches_crccheck(data):
    assert crc.crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data)


# --- the DBC as cantools reads it ------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(DB.messages))
def test_dbc_layout_matches_cantools(name):
    ours, ref = DB.message(name), REF.get_message_by_name(name)
    assert ref.is_extended_frame and ours.frame_id == ref.frame_id and ours.dlc == ref.length
    assert ours.sender in ref.senders
    assert ours.cycle_time_s == pytest.approx(ref.cycle_time / 1000.0)
    attributes = ref.dbc.attributes
    assert ours.timeout_s == pytest.approx(attributes["AP_TimeoutMs"].value / 1000.0)
    assert ours.max_counter_jump == attributes["AP_MaxCounterJump"].value
    assert set(ours.signals) == {s.name for s in ref.signals}
    for s in ref.signals:
        o = ours.signals[s.name]
        assert s.byte_order == "little_endian"
        assert (o.start, o.length, o.signed) == (s.start, s.length, s.is_signed), s.name
        assert (o.factor, o.offset, o.minimum, o.maximum) == (
            s.scale,
            s.offset,
            s.minimum,
            s.maximum,
        )
        assert o.unit == (s.unit or "")
        assert dict(o.choices) == {int(k): str(v) for k, v in (s.choices or {}).items()}


def test_enums_match_the_dbc_value_tables():
    def table(message, signal):
        return {
            k: str(v)
            for k, v in REF.get_message_by_name(message).get_signal_by_name(signal).choices.items()
        }

    for message in cc.DRIVE_COMMAND_MESSAGES + (cc.STATUS_MESSAGE,):
        assert {m.value: m.name.replace("_", "").lower() for m in cc.EngageState} == {
            k: v.lower() for k, v in table(message, "EngageState").items() if k in (0, 1, 2)
        }
    assert {m.value: m.name.replace("_", "").lower() for m in cc.EngageRequest} == {
        k: v.lower()
        for k, v in table(cc.ENGAGE_REQUEST_MESSAGE, "EngageRequest").items()
        if k in (0, 1)
    }
    assert {m.value: m.name.replace("_", "").lower() for m in cc.FaultCode} == {
        k: v.lower() for k, v in table(cc.STATUS_MESSAGE, "FaultCode").items()
    }


# --- encode/decode against cantools ----------------------------------------------------------


def payload_signals(message: dbc.MessageDef):
    return {n: s for n, s in message.signals.items() if n not in E2E}


@st.composite
def message_and_raws(draw):
    """A message and, per payload signal, a raw count whose physical value is within range."""
    name = draw(st.sampled_from(sorted(DB.messages)))
    msg = DB.message(name)
    raws = {}
    for n, s in payload_signals(msg).items():
        if s.choices:
            raws[n] = draw(st.sampled_from(sorted(s.choices)))
        else:
            lo = math.ceil((s.minimum - s.offset) / s.factor)
            hi = math.floor((s.maximum - s.offset) / s.factor)
            raws[n] = draw(st.integers(lo, hi))
    return msg, raws, draw(st.integers(0, 15))


def dbc_to_project(signal: dbc.SignalDef, dbc_value: float) -> float:
    """Independent of the module: the only unit conversion in the contract is deg -> rad."""
    return math.radians(dbc_value) if signal.unit == "deg" else dbc_value


@given(message_and_raws())
@settings(max_examples=1000)
def test_our_frames_decode_in_cantools(case):
    msg, raws, counter = case
    sigs = payload_signals(msg)
    values = {
        n: raws[n] if s.choices else dbc_to_project(s, raws[n] * s.factor + s.offset)
        for n, s in sigs.items()
    }
    frame = DB.encode(msg.name, values, counter)
    assert frame.arbitration_id == msg.frame_id and len(frame.data) == msg.dlc
    decoded = REF.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
    for n, s in sigs.items():
        assert decoded[n] == pytest.approx(raws[n] * s.factor + s.offset, abs=abs(s.factor) / 2)
    assert decoded[dbc.COUNTER_SIGNAL] == counter
    assert decoded[dbc.CRC_SIGNAL] == reference_crc(msg, frame.data)
    # byte for byte what cantools packs from the same physical values and E2E fields
    physical = {n: raws[n] * s.factor + s.offset for n, s in sigs.items()}
    physical.update({dbc.COUNTER_SIGNAL: counter, dbc.CRC_SIGNAL: decoded[dbc.CRC_SIGNAL]})
    assert REF.encode_message(msg.frame_id, physical) == frame.data


@given(message_and_raws())
@settings(max_examples=1000)
def test_cantools_frames_decode_in_ours(case):
    msg, raws, counter = case
    sigs = payload_signals(msg)
    physical = {n: raws[n] * s.factor + s.offset for n, s in sigs.items()}
    physical.update({dbc.COUNTER_SIGNAL: counter, dbc.CRC_SIGNAL: 0})
    data = bytearray(REF.encode_message(msg.frame_id, physical))
    data[msg.crc_byte] = reference_crc(msg, bytes(data))
    decoded = DB.decode(msg.frame_id, bytes(data))
    assert decoded.crc_ok and decoded.counter == counter and decoded.out_of_range == ()
    for n, s in sigs.items():
        expected = raws[n] if s.choices else dbc_to_project(s, physical[n])
        assert decoded.values[n] == pytest.approx(expected, abs=1e-12 + abs(s.factor) * 1e-9)


@given(
    drive=st.integers(0, 1),
    rpm=st.floats(-8000, 8000),
    angle_deg=st.floats(-90, 90),
    engage=st.sampled_from(list(cc.EngageState)),
)
@settings(max_examples=500)
def test_drive_command_round_trip_in_si(drive, rpm, angle_deg, engage):
    sender = cc.CommandSender(DB)
    command = cc.DriveCommand(drive, rpm, math.radians(angle_deg), engage)
    frame = sender.drive_command(command)
    back = cc.drive_command_from(DB.decode(*frame))
    assert back.drive == drive and back.engage is engage
    assert back.rpm == pytest.approx(rpm, abs=0.125 + 1e-9)
    assert back.angle == pytest.approx(command.angle, abs=math.radians(0.005) + 1e-12)
    ref = REF.decode_message(*frame)
    assert ref["DriveAngle"] == pytest.approx(angle_deg, abs=0.005 + 1e-9)
    assert ref["EngageState"] == {0: "Standby", 1: "Engaged", 2: "Fault"}[engage]
    assert (
        REF.get_message_by_frame_id(frame.arbitration_id).name == cc.DRIVE_COMMAND_MESSAGES[drive]
    )


def test_status_and_engage_request_round_trip():
    sender = cc.CommandSender(DB)
    status = cc.Status(cc.EngageState.FAULT, cc.FaultCode.ENGAGE_LINK_LOST, -1.23, 17)
    frame = sender.status(status)
    assert cc.status_from(DB.decode(*frame)) == status
    ref = REF.decode_message(*frame)
    assert (ref["FaultCode"], ref["CrossTrackError"], ref["WaypointIndex"]) == (
        "EngageLinkLost",
        pytest.approx(-1.23),
        17,
    )
    frame = sender.engage_request(cc.EngageRequest.ENGAGE)
    assert cc.engage_request_from(DB.decode(*frame)) is cc.EngageRequest.ENGAGE
    assert REF.decode_message(*frame)["EngageRequest"] == "Engage"


def test_engage_request_error_and_not_available_mean_no_request():
    msg = DB.message(cc.ENGAGE_REQUEST_MESSAGE)
    for code in (2, 3):
        frame = DB.encode(msg.name, {"EngageRequest": code}, counter=0)
        assert cc.engage_request_from(DB.decode(*frame)) is None


def test_engage_state_not_available_reads_as_standby():
    frame = DB.encode(
        "AP_DriveCmd_Stbd", {"DriveRpm": 100.0, "DriveAngle": 0.0, "EngageState": 3}, 0
    )
    assert REF.decode_message(*frame)["EngageState"] == "NotAvailable"
    assert cc.drive_command_from(DB.decode(*frame)).engage is cc.EngageState.STANDBY


def test_sender_counter_rolls_over():
    sender = cc.CommandSender(DB)
    counters = [
        REF.decode_message(*sender.engage_request(cc.EngageRequest.DISENGAGE))["MsgCounter"]
        for _ in range(18)
    ]
    assert counters == list(range(16)) + [0, 1]


@pytest.mark.parametrize(
    "values, match",
    [
        ({"DriveRpm": 0.0, "DriveAngle": 0.0}, "missing signal"),
        ({"DriveRpm": 0.0, "DriveAngle": 0.0, "EngageState": 1, "Extra": 1}, "unknown signal"),
        (
            {"DriveRpm": 8001.0, "DriveAngle": 0.0, "EngageState": 1},
            "DriveRpm.*outside the DBC range",
        ),
        (
            {"DriveRpm": 0.0, "DriveAngle": math.radians(91), "EngageState": 1},
            "DriveAngle.*outside",
        ),
        ({"DriveRpm": math.nan, "DriveAngle": 0.0, "EngageState": 1}, "DriveRpm.*not a finite"),
        ({"DriveRpm": 0.0, "DriveAngle": 0.0, "EngageState": 7}, "EngageState.*not one of"),
    ],
)
def test_encoder_rejects_bad_values(values, match):
    with pytest.raises(ValueError, match=match):
        DB.encode("AP_DriveCmd_Port", values, counter=0)


def test_encoder_rejects_bad_counter_and_drive():
    with pytest.raises(ValueError, match="counter 16"):
        DB.encode(cc.ENGAGE_REQUEST_MESSAGE, {"EngageRequest": 1}, counter=16)
    with pytest.raises(ValueError, match="drive index 2"):
        cc.CommandSender(DB).drive_command(cc.DriveCommand(2, 0.0, 0.0, cc.EngageState.STANDBY))


# --- the receiver's checks -------------------------------------------------------------------


def drive_frames(n: int) -> list:
    sender = cc.CommandSender(DB)
    return [
        sender.drive_command(cc.DriveCommand(0, 1000.0, 0.1, cc.EngageState.ENGAGED))
        for _ in range(n)
    ]


def statuses(monitor, frames_and_times):
    return [monitor.check(*f, now=t).status for f, t in frames_and_times]


def test_monitor_sequence_checks():
    f = drive_frames(20)
    monitor = e2e.LinkMonitor(DB)
    S = e2e.LinkStatus
    got = statuses(
        monitor, [(f[0], 0.0), (f[1], 0.1), (f[1], 0.2), (f[3], 0.3), (f[8], 0.4), (f[9], 0.5)]
    )
    assert got == [S.INITIAL, S.OK, S.REPEATED, S.OK_LOST, S.WRONG_SEQUENCE, S.OK]
    c = monitor.counters["AP_DriveCmd_Port"]
    assert (c.initial, c.accepted, c.repeated, c.lost, c.wrong_sequence) == (1, 3, 1, 1, 1)


def test_monitor_counter_wraps():
    f = drive_frames(18)
    monitor = e2e.LinkMonitor(DB)
    got = statuses(monitor, [(fr, 0.1 * i) for i, fr in enumerate(f)])
    assert got == [e2e.LinkStatus.INITIAL] + [e2e.LinkStatus.OK] * 17


def test_monitor_times_out_and_resynchronises():
    f = drive_frames(6)
    monitor = e2e.LinkMonitor(DB)
    name = "AP_DriveCmd_Port"
    timeout = DB.message(name).timeout_s
    assert monitor.timed_out(name, 0.0)
    statuses(monitor, [(f[0], 0.0), (f[1], 0.1)])
    assert not monitor.timed_out(name, 0.1 + timeout - 1e-9)
    assert monitor.timed_out(name, 0.1 + timeout + 1e-6)
    # a stalled sender that keeps repeating its last frame (send_periodic) never refreshes the link
    assert statuses(monitor, [(f[1], 0.2), (f[1], 0.3)]) == [e2e.LinkStatus.REPEATED] * 2
    assert monitor.timed_out(name, 0.5)
    # after a gap longer than the timeout the first frame only re-synchronises
    assert statuses(monitor, [(f[2], 1.0), (f[3], 1.1)]) == [
        e2e.LinkStatus.INITIAL,
        e2e.LinkStatus.OK,
    ]
    assert not monitor.timed_out(name, 1.1)


@given(st.integers(0, 63))
def test_any_single_bit_flip_fails_the_crc(bit):
    f = drive_frames(2)
    monitor = e2e.LinkMonitor(DB)
    monitor.check(*f[0], now=0.0)
    corrupted = bytearray(f[1].data)
    corrupted[bit // 8] ^= 1 << (bit % 8)
    assert (
        monitor.check(f[1].arbitration_id, bytes(corrupted), now=0.1).status
        is e2e.LinkStatus.BAD_CRC
    )
    assert monitor.counters["AP_DriveCmd_Port"].bad_crc == 1


def test_port_frame_under_starboard_identifier_fails_the_crc():
    port = drive_frames(1)[0]
    starboard_id = DB.message("AP_DriveCmd_Stbd").frame_id
    result = e2e.LinkMonitor(DB).check(starboard_id, port.data, now=0.0)
    assert result.status is e2e.LinkStatus.BAD_CRC


def test_out_of_range_value_with_valid_crc_is_refused():
    msg = DB.message("AP_DriveCmd_Port")
    monitor = e2e.LinkMonitor(DB)
    frames = []
    for counter, angle in ((0, 10.0), (1, 120.0)):
        data = bytearray(
            REF.encode_message(
                msg.frame_id,
                {
                    "DriveRpm": 0,
                    "DriveAngle": angle,
                    "EngageState": 1,
                    "MsgCounter": counter,
                    "MsgCrc": 0,
                },
                strict=False,
            )
        )
        data[msg.crc_byte] = reference_crc(msg, bytes(data))
        frames.append(bytes(data))
    assert monitor.check(msg.frame_id, frames[0], now=0.0).status is e2e.LinkStatus.INITIAL
    result = monitor.check(msg.frame_id, frames[1], now=0.1)
    assert result.status is e2e.LinkStatus.OUT_OF_RANGE and result.frame.out_of_range == (
        "DriveAngle",
    )
    assert not result.status.usable


@given(
    can_id=st.one_of(
        st.sampled_from([m.frame_id for m in DB.messages.values()]), st.integers(0, 0x1FFFFFFF)
    ),
    data=st.binary(max_size=9),
    now=st.floats(0, 1e6),
)
@settings(max_examples=2000)
def test_monitor_never_raises_on_random_frames(can_id, data, now):
    monitor = e2e.LinkMonitor(DB)
    result = monitor.check(can_id, data, now)
    assert isinstance(result.status, e2e.LinkStatus) and not result.status.usable  # first frame
    if result.status is e2e.LinkStatus.INITIAL:
        assert result.frame.crc_ok


# --- DBC errors ------------------------------------------------------------------------------

GOOD_MESSAGE = """BO_ 2365526242 X: 8 AP
 SG_ A : 0|16@1- (0.25,0) [-10|10] "rpm" B
 SG_ MsgCounter : 48|4@1+ (1,0) [0|15] "" B
 SG_ MsgCrc : 56|8@1+ (1,0) [0|255] "" B
BA_DEF_DEF_ "GenMsgCycleTime" 100;
BA_DEF_DEF_ "AP_TimeoutMs" 300;
BA_DEF_DEF_ "AP_MaxCounterJump" 2;
"""


def test_minimal_dbc_loads(tmp_path):
    path = tmp_path / "x.dbc"
    path.write_text('CM_ "a comment\nBO_ 1 FAKE: 8 AP\nspanning lines";\n' + GOOD_MESSAGE)
    db = dbc.CommandDatabase.load(path)
    assert list(db.messages) == ["X"] and db.message("X").timeout_s == pytest.approx(0.3)


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("@1- (0.25", "@0- (0.25", "line 2: signal A is big-endian"),
        ('"rpm"', '"km/h"', "line 2: signal A has unit 'km/h'"),
        (' SG_ MsgCrc : 56|8@1+ (1,0) [0|255] "" B\n', "", "no MsgCrc"),
        ("48|4@1+", "8|4@1+", "MsgCounter overlaps"),
        ("0|16@1- (0.25,0)", "0|16@1- (0.25 0)", "line 2: malformed SG_"),
        ("BO_ 2365526242", "BO_ 218042594", "11-bit identifier"),
        ('"AP_TimeoutMs" 300', '"AP_TimeoutMs" 0', "AP_TimeoutMs missing"),
        ("56|8@1+", "57|8@1+", "runs past"),
        (
            'BA_DEF_DEF_ "GenMsgCycleTime" 100;',
            'VAL_ 2365526242 B 0 "Off" ;',
            "VAL_ for unknown signal B",
        ),
        (
            " SG_ MsgCounter",
            ' SG_ A : 32|4@1+ (1,0) [0|15] "" B\n SG_ MsgCounter',
            "A defined twice",
        ),
    ],
)
def test_bad_dbc_is_a_clear_error(tmp_path, old, new, match):
    path = tmp_path / "bad.dbc"
    assert old in GOOD_MESSAGE
    path.write_text(GOOD_MESSAGE.replace(old, new))
    with pytest.raises(dbc.CommandDbcError, match=match):
        dbc.CommandDatabase.load(path)


def test_missing_dbc_is_a_clear_error(tmp_path):
    with pytest.raises(dbc.CommandDbcError, match="cannot read DBC"):
        dbc.CommandDatabase.load(tmp_path / "none.dbc")


def test_frames_cross_a_python_can_virtual_bus():
    import can

    from autopilot.bus import nmea2000 as n2k

    channel = "ap-test-commands"
    with (
        can.Bus(interface="virtual", channel=channel) as tx,
        can.Bus(interface="virtual", channel=channel) as rx,
    ):
        sender = cc.CommandSender(DB)
        for _ in range(2):
            tx.send(
                sender.drive_command(
                    cc.DriveCommand(1, -500.0, -0.2, cc.EngageState.ENGAGED)
                ).to_can_message()
            )
        tx.send(n2k.encode_frame(127250, {"heading": 2.0}, source=5).to_can_message())
        monitor, decoder = e2e.LinkMonitor(DB), n2k.N2kDecoder()
        received = [rx.recv(timeout=1.0) for _ in range(3)]
    assert all(m is not None and m.is_extended_id for m in received)
    results = [
        monitor.check(m.arbitration_id, bytes(m.data), now=0.1 * i)
        for i, m in enumerate(received[:2])
    ]
    assert [r.status for r in results] == [e2e.LinkStatus.INITIAL, e2e.LinkStatus.OK]
    command = cc.drive_command_from(results[1].frame)
    assert (command.drive, command.rpm) == (1, -500.0)
    assert command.angle == pytest.approx(-0.2, abs=math.radians(0.005))
    heading = decoder.decode(received[2].arbitration_id, bytes(received[2].data))
    assert heading.source == 5 and heading["heading"] == pytest.approx(2.0)
