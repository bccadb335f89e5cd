"""The NMEA 2000 codec against canboat's database (compiled into the ``nmea2000`` package) and
against frames packed by hand with ``struct``.

The ``nmea2000`` package maps not-available to None, but decodes truncated frames into
numbers and can raise on random frames, so the reference side is guarded: frames where it raises
are skipped, and it is only asked about 8-byte payloads.
"""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from nmea2000 import _canboat as canboat
from nmea2000 import backend

from autopilot.bus import nmea2000 as n2k
from taichi_ocean import units
from taichi_ocean.config import ConfigError, load_toml

REFERENCE_DB = canboat.Database("si")
PGN_LIST = sorted(n2k.PGNS)


def camel(name: str) -> str:
    """Our snake_case field name as canboat's camelCase id."""
    head, *rest = name.split("_")
    return head + "".join(part.capitalize() for part in rest)


def reference_decode(pgn: int, data: bytes):
    """canboat's decoding of a payload: {field id: NMEA2000Field}, or None if it fails or raises."""
    try:
        message = backend.decode(pgn, data, units="si")
    except Exception:  # the reference raises on some random frames
        return None
    return None if message is None else {f.id: f for f in message.fields}


def canboat_si(spec: n2k.FieldSpec, value: float) -> float:
    """Our value in canboat's SI unit (shaft speed: rpm -> Hz, i.e. rev/s)."""
    return units.rpm_to_rev_s(value) if spec.unit == "rpm" else value


def reference_id(pgn: int) -> str:
    (variant,) = REFERENCE_DB.pgn_variants(pgn)
    return variant.id


# --- layouts ---------------------------------------------------------------------------------


@pytest.mark.parametrize("pgn", PGN_LIST)
def test_layout_matches_canboat_database(pgn):
    (variant,) = REFERENCE_DB.pgn_variants(pgn)
    assert variant.packet_type == "Single"
    ref = {f.id: f for f in variant.fields}
    for f in n2k.PGNS[pgn].fields:
        r = ref[camel(f.name)]
        assert (f.bit_offset, f.bit_length) == (r.bit_offset, r.bit_length), f.name
        if not (f.lookup or f.integer):
            # canboat's SI resolution: rad, m/s, Pa, Hz (= rev/s), ratio; latitude in degrees
            assert canboat_si(f, f.scale) == pytest.approx(r.resolution, rel=1e-12), f.name
    named = {camel(f.name) for f in n2k.PGNS[pgn].fields}
    # everything we leave out is reserved bits
    assert all(r.field_type == "RESERVED" for fid, r in ref.items() if fid not in named)


# --- CAN identifier --------------------------------------------------------------------------


@given(st.integers(0, n2k.CAN_ID_MASK))
@settings(max_examples=2000)
def test_can_id_matches_canboat_and_round_trips(can_id):
    ours = n2k.decode_can_id(can_id)
    assert tuple(ours) == canboat.can_id_decompose(can_id)
    assert n2k.encode_can_id(*ours) == can_id


def test_can_id_hand_computed():
    # priority 2, PGN 127250 = 0x1F112 (PDU2: PF 0xF1 >= 240), source 7
    assert n2k.decode_can_id(0x09F11207) == (2, 127250, 7, 255)
    # PDU1 PGN 59904 (ISO request, PF 0xEA) addressed to 0x23 from 0x42
    assert n2k.decode_can_id((6 << 26) | (0xEA23 << 8) | 0x42) == (6, 59904, 0x42, 0x23)
    assert n2k.encode_can_id(6, 59904, 0x42, destination=0x23) == (6 << 26) | (0xEA23 << 8) | 0x42


@pytest.mark.parametrize(
    "args, match",
    [
        ((8, 127250, 1), "priority"),
        ((2, 1 << 18, 1), "18 bits"),
        ((2, 127250, 256), "source"),
        ((2, 59905, 1), "low byte"),
        ((2, 127250, 1, 3), "broadcast"),
    ],
)
def test_encode_can_id_rejects_bad_arguments(args, match):
    with pytest.raises(ValueError, match=match):
        n2k.encode_can_id(*args)


# --- hand-built frames -----------------------------------------------------------------------


def decode(pgn: int, data: bytes) -> n2k.N2kMessage:
    message = n2k.N2kDecoder().decode(n2k.encode_can_id(2, pgn, 1), data)
    assert isinstance(message, n2k.N2kMessage), message
    return message


def test_hand_built_position():
    m = decode(129025, struct.pack("<ii", 577_000_000, -119_876_543))
    assert m["latitude"] == pytest.approx(57.7, abs=1e-12)
    assert m["longitude"] == pytest.approx(-11.9876543, abs=1e-12)


def test_hand_built_cog_sog():
    m = decode(129026, struct.pack("<BBHHH", 9, 0b11111101, 31416, 1234, 0xFFFF))
    assert (m["sid"], m["cog_reference"]) == (9, n2k.DirectionReference.MAGNETIC)
    assert m["cog"] == pytest.approx(3.1416, abs=1e-12)
    assert m["sog"] == pytest.approx(12.34, abs=1e-12)


def test_hand_built_heading():
    m = decode(127250, struct.pack("<BHhhB", 200, 15708, -100, 0x7FFF, 0b11111100))
    assert m["heading"] == pytest.approx(1.5708, abs=1e-12)
    assert m["deviation"] == pytest.approx(-0.01, abs=1e-12)
    assert m["variation"] is None and m.status["variation"] is n2k.FieldStatus.NOT_AVAILABLE
    assert m["reference"] is n2k.DirectionReference.TRUE


def test_hand_built_rate_of_turn():
    # -1 deg/s = -0.0174533 rad/s = -558505.4 counts of 1/32 µrad/s
    raw = round(-math.radians(1.0) * 32e6)
    m = decode(127251, struct.pack("<Bi", 0, raw) + b"\xff\xff\xff")
    assert m["rate"] == pytest.approx(-math.radians(1.0), abs=1e-6 / 32)


def test_hand_built_engine():
    m = decode(127488, struct.pack("<BHHb", 1, 4 * 2000, 1500, -7) + b"\xff\xff")
    assert m["instance"] == 1
    assert m["speed"] == pytest.approx(2000.0, abs=1e-12)  # rpm
    assert m["boost_pressure"] == pytest.approx(150_000.0)
    assert m["tilt_trim"] == pytest.approx(-0.07, abs=1e-12)


def test_hand_built_rudder():
    m = decode(127245, struct.pack("<BBhh", 0, 0b11111010, -5236, 0x7FFE) + b"\xff\xff")
    assert m["direction_order"] is n2k.RudderDirectionOrder.MOVE_TO_PORT
    assert m["angle_order"] == pytest.approx(-0.5236, abs=1e-12)
    assert m["position"] is None and m.status["position"] is n2k.FieldStatus.ERROR


@pytest.mark.parametrize(
    "raw, status",
    [
        (0xFFFF, n2k.FieldStatus.NOT_AVAILABLE),
        (0xFFFE, n2k.FieldStatus.ERROR),
        (0xFFFD, n2k.FieldStatus.RESERVED),
        (0xFFFC, n2k.FieldStatus.OUT_OF_RANGE),
        (62832, n2k.FieldStatus.OK),  # 2π rounded to the resolution is still a heading
    ],
)
def test_unsigned_special_codes(raw, status):
    m = decode(127250, struct.pack("<BHhhB", 0, raw, 0, 0, 0))
    assert m.status["heading"] is status
    assert (m["heading"] is None) == (status is not n2k.FieldStatus.OK)


@pytest.mark.parametrize(
    "raw, status",
    [
        (0x7FFF, n2k.FieldStatus.NOT_AVAILABLE),
        (0x7FFE, n2k.FieldStatus.ERROR),
        (0x7FFD, n2k.FieldStatus.RESERVED),
        (-32768, n2k.FieldStatus.OUT_OF_RANGE),
        (-31416, n2k.FieldStatus.OK),
        (31417, n2k.FieldStatus.OUT_OF_RANGE),
    ],
)
def test_signed_special_codes(raw, status):
    m = decode(127245, struct.pack("<BBhh", 0, 0, 0, raw) + b"\xff\xff")
    assert m.status["position"] is status


def test_sentinels_of_every_field_decode_as_none():
    for pgn in PGN_LIST:
        payload = n2k.encode_payload(pgn, {})  # everything 'not available'
        m = decode(pgn, payload)
        assert all(v is None for v in m.values.values()), (pgn, m.values)
        ref = reference_decode(pgn, payload)
        assert all(ref[camel(f.name)].value is None for f in n2k.PGNS[pgn].fields), pgn
        assert set(m.invalid_fields) == {f.name for f in n2k.PGNS[pgn].fields}


# --- random frames against the reference -----------------------------------------------------


def check_field_against_reference(spec: n2k.FieldSpec, value, status, ref_field):
    if spec.lookup is not None:
        ok = ref_field.value is not None and ref_field.value != "Error"
        assert (status is n2k.FieldStatus.OK) == ok, (spec.name, status, ref_field)
        if ok:
            assert int(value) == ref_field.raw_value
    elif status is n2k.FieldStatus.OK and spec.integer:
        # canboat reads engine instances as a two-entry lookup (label None from 2 on): compare codes
        assert value == ref_field.raw_value, spec.name
    elif status is n2k.FieldStatus.OK:
        assert ref_field.value is not None, (spec.name, value)
        assert canboat_si(spec, value) == pytest.approx(
            ref_field.value, rel=1e-12, abs=1e-9 * spec.scale
        ), spec.name
    elif status is n2k.FieldStatus.OUT_OF_RANGE:
        # we are stricter than canboat on physical ranges; the reference value must be outside them
        if ref_field.value is not None:
            lo, hi = spec.limits
            assert not lo - spec.scale / 2 <= ref_field.value <= hi + spec.scale / 2
    else:
        assert ref_field.value is None, (spec.name, status, ref_field)


@given(pgn=st.sampled_from(PGN_LIST), data=st.binary(min_size=8, max_size=8))
@settings(max_examples=3000, suppress_health_check=[HealthCheck.too_slow])
def test_random_payloads_agree_with_canboat(pgn, data):
    ref = reference_decode(pgn, data)
    assume(ref is not None)
    values, status = n2k.decode_payload(pgn, data)
    for spec in n2k.PGNS[pgn].fields:
        check_field_against_reference(
            spec, values[spec.name], status[spec.name], ref[camel(spec.name)]
        )


@given(
    can_id=st.one_of(
        st.integers(-(1 << 31), 1 << 32),
        st.builds(n2k.encode_can_id, st.just(2), st.sampled_from(PGN_LIST), st.integers(0, 255)),
    ),
    data=st.binary(max_size=16),
    extended=st.booleans(),
)
@settings(max_examples=3000)
def test_decoder_never_raises_and_counts_every_frame(can_id, data, extended):
    decoder = n2k.N2kDecoder(n2k.N2kSourceFilter(rudder=(0, 1)))
    result = decoder.decode(can_id, data, is_extended_id=extended)
    assert isinstance(result, n2k.N2kMessage | n2k.Rejected)
    assert decoder.counters.frames() == 1
    if isinstance(result, n2k.N2kMessage):
        assert len(data) == 8 and extended
        assert all(
            (v is None) == (s is not n2k.FieldStatus.OK)
            for v, s in zip(result.values.values(), result.status.values())
        )
        assert all(isinstance(v, int | float) for v in result.values.values() if v is not None)


def test_truncated_frame_rejected_where_the_reference_reads_a_latitude():
    data = b"\x01\x02"
    assert reference_decode(129025, data)["latitude"].value is not None  # its quirk
    decoder = n2k.N2kDecoder()
    result = decoder.decode(n2k.encode_can_id(2, 129025, 3), data)
    assert isinstance(result, n2k.Rejected) and result.reason is n2k.RejectReason.LENGTH
    assert decoder.counters.per_pgn[129025].rejected_length == 1
    assert decoder.counters.per_pgn[129025].accepted == 0


# --- encoders --------------------------------------------------------------------------------


def valid_values(spec: n2k.PgnSpec):
    """A strategy of encodable field values (or None) for every field of ``spec``."""

    def one(f: n2k.FieldSpec):
        if f.lookup is not None:
            return st.sampled_from(list(f.lookup))
        top = f.raw_max - (3 if f.bit_length >= 4 else 2)
        if f.integer:
            return st.integers(f.raw_min, top)
        lo, hi = f.limits if f.limits else (f.raw_min * f.scale, top * f.scale)
        return st.floats(max(lo, f.raw_min * f.scale), min(hi, top * f.scale))

    return st.fixed_dictionaries({f.name: st.one_of(st.none(), one(f)) for f in spec.fields})


@st.composite
def pgn_and_values(draw):
    pgn = draw(st.sampled_from(PGN_LIST))
    return pgn, draw(valid_values(n2k.PGNS[pgn]))


@given(pgn_and_values(), st.integers(0, n2k.MAX_SOURCE_ADDRESS))
@settings(max_examples=1500)
def test_encode_decode_round_trip_and_canboat_agrees(pv, source):
    pgn, values = pv
    frame = n2k.encode_frame(pgn, values, source=source)
    message = n2k.N2kDecoder().decode(*frame)
    assert isinstance(message, n2k.N2kMessage)
    assert (message.pgn, message.source, message.priority) == (pgn, source, n2k.PGNS[pgn].priority)
    ref = reference_decode(pgn, frame.data)
    assert ref is not None
    for f in n2k.PGNS[pgn].fields:
        sent, got = values[f.name], message[f.name]
        if sent is None:
            assert got is None and ref[camel(f.name)].value is None
            continue
        assert got == pytest.approx(sent, abs=f.scale / 2 * (1 + 1e-9))
        check_field_against_reference(f, got, message.status[f.name], ref[camel(f.name)])


@given(pgn_and_values())
@settings(max_examples=1500)
def test_canboat_encoded_frames_decode(pv):
    pgn, values = pv
    specs = {f.name: f for f in n2k.PGNS[pgn].fields}
    fields = {
        camel(k): int(v) if isinstance(v, int) else canboat_si(specs[k], v)
        for k, v in values.items()
        if v is not None
    }
    try:
        data = REFERENCE_DB.encode(reference_id(pgn), fields)
    except canboat.EncodeError:
        assume(False)  # canboat's own range is narrower on a few fields (e.g. lookups)
    decoded, _ = n2k.decode_payload(pgn, data)
    for f in n2k.PGNS[pgn].fields:
        sent = values[f.name]
        if sent is None:
            assert decoded[f.name] is None
        else:
            assert decoded[f.name] == pytest.approx(sent, abs=f.scale / 2 * (1 + 1e-9)), f.name


def test_encoder_sends_error_code_for_fault_injection():
    data = n2k.encode_payload(127250, {"heading": n2k.FieldStatus.ERROR})
    assert data[1:3] == b"\xfe\xff"
    assert n2k.decode_payload(127250, data)[1]["heading"] is n2k.FieldStatus.ERROR
    assert reference_decode(127250, data)["heading"].value is None


@pytest.mark.parametrize(
    "pgn, values, match",
    [
        (127250, {"headin": 1.0}, "unknown field"),
        (127250, {"heading": math.nan}, "not finite"),
        (127250, {"heading": 7.0}, "physical range"),
        (129026, {"sog": 655.33}, "reserved"),
        (129026, {"sog": -0.01}, "outside 0..65535"),
        (127488, {"instance": 1.5}, "integer"),
        (127250, {"reference": 2}, "reserved"),
        (127250, {"heading": n2k.FieldStatus.RESERVED}, "only NOT_AVAILABLE or ERROR"),
        (130306, {}, "not one this codec knows"),
    ],
)
def test_encoder_rejects_bad_values(pgn, values, match):
    with pytest.raises(ValueError, match=match):
        n2k.encode_payload(pgn, values)


def test_decode_payload_rejects_wrong_length_with_a_clear_error():
    with pytest.raises(ValueError, match="7 bytes, expected 8"):
        n2k.decode_payload(129025, bytes(7))


# --- source filter and counters --------------------------------------------------------------


def test_source_filter_rejects_and_counts(tmp_path):
    toml = tmp_path / "n2k.toml"
    toml.write_text("[sources]\nposition_rapid = [3]\nvessel_heading = [5, 6]\n")
    decoder = n2k.N2kDecoder(load_toml(n2k.N2kSourceFilter, toml, section="sources"))
    position = {"latitude": 57.7, "longitude": 11.9}
    frames = [n2k.encode_frame(129025, position, source=s) for s in (3, 4, 3)]
    frames += [n2k.encode_frame(127250, {"heading": 1.0}, source=s) for s in (5, 7)]
    frames += [n2k.encode_frame(127251, {"rate": 0.1}, source=99)]  # unfiltered PGN
    frames += [n2k.Frame(n2k.encode_can_id(2, 130306, 3), bytes(8))]  # wind: not handled
    results = [decoder.decode(*f) for f in frames]
    reasons = [r.reason if isinstance(r, n2k.Rejected) else None for r in results]
    assert reasons == [
        None,
        n2k.RejectReason.SOURCE,
        None,
        None,
        n2k.RejectReason.SOURCE,
        None,
        n2k.RejectReason.UNKNOWN_PGN,
    ]
    c = decoder.counters
    assert (c.per_pgn[129025].accepted, c.per_pgn[129025].rejected_source) == (2, 1)
    assert (c.per_pgn[127250].accepted, c.per_pgn[127250].rejected_source) == (1, 1)
    assert c.per_pgn[127250].invalid_field == 4  # sid, deviation, variation, reference were N/A
    assert c.per_pgn[127251].accepted == 1 and c.unknown_pgn == 1 and c.frames() == len(frames)


def test_standard_identifier_rejected():
    decoder = n2k.N2kDecoder()
    result = decoder.decode(0x123, bytes(8), is_extended_id=False)
    assert isinstance(result, n2k.Rejected) and result.reason is n2k.RejectReason.BAD_ID
    assert decoder.counters.bad_id == 1


def test_source_filter_rejects_bad_address(tmp_path):
    toml = tmp_path / "n2k.toml"
    toml.write_text("rudder = [254]\n")
    with pytest.raises(ConfigError, match="rudder.*254"):
        load_toml(n2k.N2kSourceFilter, toml)
