"""The project's own NMEA 2000 codec for the autopilot's input PGNs (single-frame, 8 bytes).

Layouts follow canboat's PGN database (the open reference; field offsets, lengths, signedness and
resolutions cross-checked against the canboat database compiled into the ``nmea2000`` package):

======  ==============  ======================================================================
PGN     name            fields (bit offset:length, s = signed, resolution)
======  ==============  ======================================================================
129025  position_rapid  latitude 0:32 s 1e-7 deg, longitude 32:32 s 1e-7 deg
129026  cog_sog_rapid   sid 0:8, cog_reference 8:2, cog 16:16 1e-4 rad, sog 32:16 0.01 m/s
127250  vessel_heading  sid 0:8, heading 8:16 1e-4 rad, deviation 24:16 s 1e-4 rad,
                        variation 40:16 s 1e-4 rad, reference 56:2
127251  rate_of_turn    sid 0:8, rate 8:32 s 3.125e-8 rad/s
127488  engine_rapid    instance 0:8, speed 8:16 0.25 rpm, boost_pressure 24:16 100 Pa,
                        tilt_trim 40:8 s 1 %
127245  rudder          instance 0:8, direction_order 8:3, angle_order 16:16 s 1e-4 rad,
                        position 32:16 s 1e-4 rad
======  ==============  ======================================================================

Decoded values are SI (rad, rad/s, m/s, Pa, a ratio for trim) with two exceptions: latitude and
longitude stay in degrees, as geodesy (:mod:`autopilot.nav.wgs84`) and route files use them, and shaft
speed is in rpm, the project's shaft-speed unit (:mod:`vessel.drives`, :mod:`autopilot.control.allocator`).
Headings and courses are as the PGNs define them: clockwise from north (compass). Rate of turn and
rudder angles are positive to starboard (the NMEA 0183 ROT/RSA convention), so a positive rudder
angle has the sign of a positive drive angle: both turn the boat to starboard. Conversion to the ENU
world frame happens in :mod:`autopilot.nav.wgs84` (``compass_to_enu_yaw``), at this boundary only.

Invalid values. NMEA 2000 reserves the top codes of every field (canboat's convention, for an
``n``-bit field whose largest code is ``max``: ``2**n - 1`` unsigned, ``2**(n-1) - 1`` signed):
``max`` means *not available*, ``max - 1`` *error* (fields of 2 bits or more) and ``max - 2`` is
*reserved* (fields of 4 bits or more). A lookup code outside its table is reserved too, and a value
outside the field's physical range (latitude beyond ±90°, an angle beyond ±π) is *out of range*.
Every such field decodes to ``None`` -- never to a number -- and its :class:`FieldStatus` says why.
(``None`` rather than NaN: arithmetic on it fails loudly, where a NaN would silently turn every
comparison false.)

Rejection. :class:`N2kDecoder` rejects, and counts per PGN, frames of the wrong length and frames from
a source address its :class:`N2kSourceFilter` does not allow; identifiers that are not 29-bit and PGNs
it does not know are counted too. It never raises on any frame content.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import NamedTuple

CAN_ID_MASK = 0x1FFFFFFF
"""The 29 bits of an extended CAN identifier."""
GLOBAL_ADDRESS = 255
"""Destination address of a broadcast (all PDU2 PGNs, and PDU1 sent to everyone)."""
MAX_SOURCE_ADDRESS = 253
"""Highest source address a device may hold (254 is 'null', 255 'global')."""
PDU2_MIN_PF = 240
"""PDU format byte from which a PGN is broadcast (PDU2) and its low byte is a group extension."""
FRAME_LENGTH = 8
"""Payload length in bytes of every single-frame PGN."""


class Frame(NamedTuple):
    """One CAN frame: 29-bit identifier and payload (what python-can calls arbitration_id, data)."""

    arbitration_id: int
    data: bytes

    def to_can_message(self):
        """This frame as an extended-identifier ``can.Message``."""
        import can

        return can.Message(arbitration_id=self.arbitration_id, data=self.data, is_extended_id=True)


class CanId(NamedTuple):
    """The fields of a 29-bit NMEA 2000 (ISO 11783 / J1939) identifier."""

    priority: int
    pgn: int
    source: int
    destination: int


def decode_can_id(can_id: int) -> CanId:
    """Split a 29-bit identifier into priority, PGN, source and destination.

    PDU1 (PF < 240) carries a destination address in the PS byte, which is then not part of the PGN;
    PDU2 (PF >= 240) is broadcast and PS is the PGN's group extension.

    Raises:
        ValueError: if ``can_id`` does not fit in 29 bits.
    """
    if not 0 <= can_id <= CAN_ID_MASK:
        raise ValueError(f"CAN identifier {can_id:#x} is not a 29-bit extended identifier")
    priority = (can_id >> 26) & 0x7
    data_pages = (can_id >> 24) & 0x3  # extended data page and data page
    pf = (can_id >> 16) & 0xFF
    ps = (can_id >> 8) & 0xFF
    source = can_id & 0xFF
    if pf < PDU2_MIN_PF:
        return CanId(priority, (data_pages << 16) | (pf << 8), source, ps)
    return CanId(priority, (data_pages << 16) | (pf << 8) | ps, source, GLOBAL_ADDRESS)


def encode_can_id(priority: int, pgn: int, source: int, destination: int = GLOBAL_ADDRESS) -> int:
    """Compose a 29-bit identifier; the inverse of :func:`decode_can_id`.

    Raises:
        ValueError: naming the argument that is out of range, or a PDU1 PGN whose low byte is not 0,
            or a destination given for a broadcast (PDU2) PGN.
    """
    if not 0 <= priority <= 7:
        raise ValueError(f"priority {priority} outside 0..7")
    if not 0 <= pgn < 1 << 18:
        raise ValueError(f"PGN {pgn} does not fit in 18 bits")
    if not 0 <= source <= 255:
        raise ValueError(f"source address {source} outside 0..255")
    if not 0 <= destination <= 255:
        raise ValueError(f"destination address {destination} outside 0..255")
    pf = (pgn >> 8) & 0xFF
    if pf < PDU2_MIN_PF:
        if pgn & 0xFF:
            raise ValueError(f"PGN {pgn} is PDU1 (addressed) but its low byte is not 0")
        pgn |= destination
    elif destination != GLOBAL_ADDRESS:
        raise ValueError(f"PGN {pgn} is PDU2 (broadcast) and takes no destination {destination}")
    return (priority << 26) | (pgn << 8) | source


class FieldStatus(enum.Enum):
    """Why a decoded field holds ``None`` (or OK when it holds a value)."""

    OK = "ok"
    NOT_AVAILABLE = "not available"
    ERROR = "error"
    RESERVED = "reserved"
    OUT_OF_RANGE = "out of range"


class DirectionReference(enum.IntEnum):
    """canboat lookup DIRECTION_REFERENCE (2 bits; 2 is 'error', 3 'not available')."""

    TRUE = 0
    MAGNETIC = 1


class RudderDirectionOrder(enum.IntEnum):
    """canboat lookup DIRECTION_RUDDER (3 bits)."""

    NO_ORDER = 0
    MOVE_TO_STARBOARD = 1
    MOVE_TO_PORT = 2


@dataclass(frozen=True)
class FieldSpec:
    """One field of a PGN: where its bits are and how a raw count maps to a value."""

    name: str
    bit_offset: int  # bits from the start of the payload, little-endian (NMEA 2000 byte order)
    bit_length: int  # bits
    scale: float = 1.0  # value per raw count, in ``unit``
    unit: str = ""  # unit of the decoded value
    signed: bool = False  # two's complement
    limits: tuple[float, float] | None = None  # physical range in ``unit``; outside: OUT_OF_RANGE
    lookup: type[enum.IntEnum] | None = None  # enumerated codes; decoded as members
    integer: bool = False  # a count (SID, instance): decoded as int

    @property
    def raw_min(self) -> int:
        """Smallest raw code of the field."""
        return -(1 << (self.bit_length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        """Largest raw code of the field (the 'not available' code)."""
        return (1 << (self.bit_length - 1)) - 1 if self.signed else (1 << self.bit_length) - 1

    def special(self, raw: int) -> FieldStatus:
        """The status of raw code ``raw`` by canboat's reserved-code convention (range aside)."""
        top = self.raw_max
        if raw == top:
            return FieldStatus.NOT_AVAILABLE
        if raw == top - 1 and self.bit_length >= 2:
            return FieldStatus.ERROR
        if raw == top - 2 and self.bit_length >= 4:
            return FieldStatus.RESERVED
        if self.lookup is not None and raw not in self.lookup._value2member_map_:
            return FieldStatus.RESERVED
        return FieldStatus.OK

    def in_limits(self, value: float) -> bool:
        """Whether ``value`` lies within the physical limits, give or take half a count."""
        if self.limits is None:
            return True
        lo, hi = self.limits
        half = 0.5 * self.scale
        return lo - half <= value <= hi + half


@dataclass(frozen=True)
class PgnSpec:
    """A single-frame PGN: number, short name, default priority and fields."""

    pgn: int
    name: str
    priority: int  # default transmit priority (0 highest .. 7)
    fields: tuple[FieldSpec, ...]

    def field(self, name: str) -> FieldSpec:
        """The field called ``name``; KeyError listing the valid names otherwise."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(
            f"PGN {self.pgn} ({self.name}) has no field {name!r}; "
            f"fields: {', '.join(f.name for f in self.fields)}"
        )


_ANGLE = 1e-4  # rad per count, canboat's resolution for headings and angles
_SID = FieldSpec("sid", 0, 8, integer=True)

PGNS: dict[int, PgnSpec] = {
    spec.pgn: spec
    for spec in (
        PgnSpec(
            129025,
            "position_rapid",
            2,
            (
                FieldSpec("latitude", 0, 32, 1e-7, "deg", signed=True, limits=(-90.0, 90.0)),
                FieldSpec("longitude", 32, 32, 1e-7, "deg", signed=True, limits=(-180.0, 180.0)),
            ),
        ),
        PgnSpec(
            129026,
            "cog_sog_rapid",
            2,
            (
                _SID,
                FieldSpec("cog_reference", 8, 2, lookup=DirectionReference),
                FieldSpec("cog", 16, 16, _ANGLE, "rad", limits=(0.0, 2.0 * math.pi)),
                FieldSpec("sog", 32, 16, 0.01, "m/s"),
            ),
        ),
        PgnSpec(
            127250,
            "vessel_heading",
            2,
            (
                _SID,
                FieldSpec("heading", 8, 16, _ANGLE, "rad", limits=(0.0, 2.0 * math.pi)),
                FieldSpec(
                    "deviation", 24, 16, _ANGLE, "rad", signed=True, limits=(-math.pi, math.pi)
                ),
                FieldSpec(
                    "variation", 40, 16, _ANGLE, "rad", signed=True, limits=(-math.pi, math.pi)
                ),
                FieldSpec("reference", 56, 2, lookup=DirectionReference),
            ),
        ),
        PgnSpec(
            127251,
            "rate_of_turn",
            2,
            (
                _SID,
                FieldSpec("rate", 8, 32, 1e-6 / 32.0, "rad/s", signed=True),
            ),
        ),
        PgnSpec(
            127488,
            "engine_rapid",
            2,
            (
                FieldSpec("instance", 0, 8, integer=True),
                FieldSpec("speed", 8, 16, 0.25, "rpm"),
                FieldSpec("boost_pressure", 24, 16, 100.0, "Pa"),
                FieldSpec("tilt_trim", 40, 8, 0.01, "ratio", signed=True),
            ),
        ),
        PgnSpec(
            127245,
            "rudder",
            2,
            (
                FieldSpec("instance", 0, 8, integer=True),
                FieldSpec("direction_order", 8, 3, lookup=RudderDirectionOrder),
                FieldSpec(
                    "angle_order", 16, 16, _ANGLE, "rad", signed=True, limits=(-math.pi, math.pi)
                ),
                FieldSpec(
                    "position", 32, 16, _ANGLE, "rad", signed=True, limits=(-math.pi, math.pi)
                ),
            ),
        ),
    )
}
"""The PGNs this codec knows, by number."""

PGN_BY_NAME: dict[str, int] = {spec.name: pgn for pgn, spec in PGNS.items()}
"""PGN number by short name (``position_rapid`` -> 129025, ...)."""

Value = float | int | enum.IntEnum | None


def _spec(pgn: int) -> PgnSpec:
    try:
        return PGNS[pgn]
    except KeyError:
        raise ValueError(
            f"PGN {pgn} is not one this codec knows; known: "
            f"{', '.join(f'{p} ({s.name})' for p, s in PGNS.items())}"
        ) from None


def _decode_field(spec: FieldSpec, word: int) -> tuple[Value, FieldStatus]:
    raw = (word >> spec.bit_offset) & ((1 << spec.bit_length) - 1)
    if spec.signed and raw > spec.raw_max:
        raw -= 1 << spec.bit_length
    status = spec.special(raw)
    if status is not FieldStatus.OK:
        return None, status
    if spec.lookup is not None:
        return spec.lookup(raw), status
    if spec.integer:
        return raw, status
    value = raw * spec.scale
    if not spec.in_limits(value):
        return None, FieldStatus.OUT_OF_RANGE
    return value, status


def decode_payload(pgn: int, data: bytes) -> tuple[dict[str, Value], dict[str, FieldStatus]]:
    """Decode the 8-byte payload of a known PGN into values and per-field statuses.

    Raises:
        ValueError: for an unknown PGN or a payload that is not 8 bytes long (the stateful
            :class:`N2kDecoder` turns both into counted rejections instead).
    """
    spec = _spec(pgn)
    if len(data) != FRAME_LENGTH:
        raise ValueError(
            f"PGN {pgn} ({spec.name}): payload of {len(data)} bytes, expected {FRAME_LENGTH}"
        )
    word = int.from_bytes(data, "little")
    values: dict[str, Value] = {}
    status: dict[str, FieldStatus] = {}
    for f in spec.fields:
        values[f.name], status[f.name] = _decode_field(f, word)
    return values, status


def _raw_for(spec: PgnSpec, f: FieldSpec, value: Value | FieldStatus) -> int:
    where = f"PGN {spec.pgn} ({spec.name}) field {f.name}"
    if value is None or value is FieldStatus.NOT_AVAILABLE:
        return f.raw_max
    if value is FieldStatus.ERROR:
        return f.raw_max - 1
    if isinstance(value, FieldStatus):
        raise ValueError(f"{where}: only NOT_AVAILABLE or ERROR can be sent, not {value.name}")
    if f.lookup is not None or f.integer:
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not float(value).is_integer()
        ):
            raise ValueError(f"{where}: expected an integer code, got {value!r}")
        raw = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(
                f"{where}: value {value} is not finite (send None for 'not available')"
            )
        if not f.in_limits(value):
            raise ValueError(f"{where}: {value} {f.unit} outside the physical range {f.limits}")
        raw = round(value / f.scale)
    if not f.raw_min <= raw <= f.raw_max:
        raise ValueError(
            f"{where}: {value!r} encodes to raw code {raw}, outside {f.raw_min}..{f.raw_max}"
        )
    if f.special(raw) is not FieldStatus.OK:
        raise ValueError(
            f"{where}: {value!r} encodes to raw code {raw}, which is reserved "
            f"({f.special(raw).value})"
        )
    return raw


def encode_payload(pgn: int, values: Mapping[str, Value | FieldStatus]) -> bytes:
    """Encode field values (units as decoded) into an 8-byte payload.

    A field that is missing or ``None`` is sent as 'not available'; ``FieldStatus.ERROR`` sends the
    error code (for fault injection). Reserved bits are ones, as NMEA 2000 requires.

    Raises:
        ValueError: naming the field for an unknown field, a non-finite or out-of-range value, or a
            value that would land on a reserved code.
    """
    spec = _spec(pgn)
    names = {f.name for f in spec.fields}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(
            f"PGN {pgn} ({spec.name}): unknown field(s) {', '.join(unknown)}; "
            f"fields: {', '.join(f.name for f in spec.fields)}"
        )
    word = (1 << (8 * FRAME_LENGTH)) - 1
    for f in spec.fields:
        mask = ((1 << f.bit_length) - 1) << f.bit_offset
        raw = _raw_for(spec, f, values.get(f.name))
        word = (word & ~mask) | ((raw << f.bit_offset) & mask)
    return word.to_bytes(FRAME_LENGTH, "little")


def encode_frame(
    pgn: int, values: Mapping[str, Value | FieldStatus], source: int, priority: int | None = None
) -> Frame:
    """Encode one broadcast frame of a known PGN from ``source`` (default priority if None)."""
    spec = _spec(pgn)
    prio = spec.priority if priority is None else priority
    return Frame(encode_can_id(prio, pgn, source), encode_payload(pgn, values))


def number(values: Mapping[str, Value], name: str) -> float:
    """Field ``name`` of decoded ``values`` as a float.

    Raises:
        ValueError: where the field is not available (decoded as None): callers ask only for fields
            their stream requires to be valid.
    """
    value = values[name]
    if value is None:
        raise ValueError(f"field {name!r} is not available")
    return float(value)


@dataclass(frozen=True)
class N2kMessage:
    """A decoded, accepted frame. Invalid fields hold ``None``; ``status`` says why."""

    pgn: int
    name: str
    priority: int
    source: int
    destination: int
    values: Mapping[str, Value]
    status: Mapping[str, FieldStatus]

    def __getitem__(self, name: str) -> Value:
        try:
            return self.values[name]
        except KeyError:
            raise KeyError(
                f"PGN {self.pgn} ({self.name}) has no field {name!r}; "
                f"fields: {', '.join(self.values)}"
            ) from None

    @property
    def invalid_fields(self) -> tuple[str, ...]:
        """Names of the fields that decoded to ``None``."""
        return tuple(n for n, s in self.status.items() if s is not FieldStatus.OK)


class RejectReason(enum.Enum):
    """Why :class:`N2kDecoder` refused a frame."""

    BAD_ID = "not a 29-bit extended identifier"
    UNKNOWN_PGN = "PGN not handled"
    LENGTH = "wrong payload length"
    SOURCE = "source address not allowed"


@dataclass(frozen=True)
class Rejected:
    """A frame :class:`N2kDecoder` refused, with the reason and what it could tell."""

    reason: RejectReason
    can_id: int
    pgn: int | None
    source: int | None
    detail: str


@dataclass
class PgnCounters:
    """Per-PGN tallies of :class:`N2kDecoder` (frames, except ``invalid_field``: field values)."""

    accepted: int = 0
    rejected_length: int = 0
    rejected_source: int = 0
    invalid_field: int = 0  # fields decoded as None in accepted frames


@dataclass
class DecoderCounters:
    """All tallies of an :class:`N2kDecoder`."""

    per_pgn: dict[int, PgnCounters] = field(
        default_factory=lambda: {pgn: PgnCounters() for pgn in PGNS}
    )
    bad_id: int = 0  # frames with a standard (11-bit) or over-long identifier
    unknown_pgn: int = 0  # frames of PGNs this codec does not handle

    def frames(self) -> int:
        """Frames seen in all (each frame lands in exactly one tally)."""
        return (
            self.bad_id
            + self.unknown_pgn
            + sum(c.accepted + c.rejected_length + c.rejected_source for c in self.per_pgn.values())
        )


def _addresses(name: str, value: tuple[int, ...]) -> frozenset[int]:
    bad = [a for a in value if not 0 <= a <= MAX_SOURCE_ADDRESS]
    if bad:
        raise ValueError(f"{name}: source address(es) {bad} outside 0..{MAX_SOURCE_ADDRESS}")
    return frozenset(value)


@dataclass(frozen=True)
class N2kSourceFilter:
    """Source addresses accepted per input PGN (TOML table; an empty list accepts any source).

    Pin each input to the device that should send it, so a second GPS or a misconfigured display
    cannot inject positions: ``position_rapid = [3]``.
    """

    position_rapid: tuple[int, ...] = ()  # source addresses 0..253 for PGN 129025
    cog_sog_rapid: tuple[int, ...] = ()  # source addresses for PGN 129026
    vessel_heading: tuple[int, ...] = ()  # source addresses for PGN 127250
    rate_of_turn: tuple[int, ...] = ()  # source addresses for PGN 127251
    engine_rapid: tuple[int, ...] = ()  # source addresses for PGN 127488
    rudder: tuple[int, ...] = ()  # source addresses for PGN 127245

    def __post_init__(self) -> None:
        for f in fields(self):
            _addresses(f.name, getattr(self, f.name))

    def allowed(self) -> dict[int, frozenset[int]]:
        """Allowed sources by PGN number; an empty set means any."""
        return {PGN_BY_NAME[f.name]: frozenset(getattr(self, f.name)) for f in fields(self)}


class N2kDecoder:
    """Decodes input frames, applying the source filter and counting every outcome."""

    def __init__(self, sources: N2kSourceFilter | None = None) -> None:
        self._allowed = (sources or N2kSourceFilter()).allowed()
        self.counters = DecoderCounters()

    def decode(
        self, can_id: int, data: bytes, is_extended_id: bool = True
    ) -> N2kMessage | Rejected:
        """Decode one received frame; never raises on any identifier or payload content."""
        if not is_extended_id or not 0 <= can_id <= CAN_ID_MASK:
            self.counters.bad_id += 1
            return Rejected(
                RejectReason.BAD_ID,
                can_id,
                None,
                None,
                f"identifier {can_id:#x} (extended={is_extended_id})",
            )
        prio, pgn, source, dest = decode_can_id(can_id)
        spec = PGNS.get(pgn)
        if spec is None:
            self.counters.unknown_pgn += 1
            return Rejected(RejectReason.UNKNOWN_PGN, can_id, pgn, source, f"PGN {pgn}")
        tally = self.counters.per_pgn[pgn]
        if len(data) != FRAME_LENGTH:
            tally.rejected_length += 1
            return Rejected(
                RejectReason.LENGTH,
                can_id,
                pgn,
                source,
                f"{spec.name}: {len(data)} bytes, expected {FRAME_LENGTH}",
            )
        allowed = self._allowed[pgn]
        if allowed and source not in allowed:
            tally.rejected_source += 1
            return Rejected(
                RejectReason.SOURCE,
                can_id,
                pgn,
                source,
                f"{spec.name} from source {source}, allowed {sorted(allowed)}",
            )
        values, status = decode_payload(pgn, bytes(data))
        tally.accepted += 1
        tally.invalid_field += sum(s is not FieldStatus.OK for s in status.values())
        return N2kMessage(pgn, spec.name, prio, source, dest, values, status)
