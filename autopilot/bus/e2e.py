"""The receiver's end-to-end checks of the command frames (in the spirit of AUTOSAR E2E profile 1).

Every frame carries ``MsgCounter`` (+1 mod 16 per frame sent) and ``MsgCrc`` (:mod:`autopilot.bus.crc`),
so corrupted, misrouted, replayed (a stalled sender repeating its last frame, as python-can's
``send_periodic`` does) and lost frames are all detected by :class:`LinkMonitor`, which also times
each link out after the DBC's ``AP_TimeoutMs``. Senders therefore encode a fresh frame every cycle
(:class:`autopilot.bus.commands.CommandSender`), so a stalled control loop shows up at the drives.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from autopilot.bus.dbc import COUNTER_SIGNAL, CommandDatabase, DecodedFrame, FrameError


class LinkStatus(enum.Enum):
    """Outcome of :meth:`LinkMonitor.check` for one received frame."""

    OK = "ok"
    OK_LOST = "ok, frames lost before it"
    INITIAL = "first frame: counter synchronised, data not used"
    REPEATED = "counter did not advance: sender stalled or frame replayed"
    WRONG_SEQUENCE = "counter jumped too far"
    BAD_CRC = "CRC mismatch"
    OUT_OF_RANGE = "value outside the DBC range or value table"
    BAD_LENGTH = "wrong payload length"
    UNKNOWN_ID = "identifier not in the DBC"

    @property
    def usable(self) -> bool:
        """Whether the frame's values may be acted on."""
        return self in (LinkStatus.OK, LinkStatus.OK_LOST)


@dataclass(frozen=True)
class CheckResult:
    """What :meth:`LinkMonitor.check` made of a frame."""

    status: LinkStatus
    frame: DecodedFrame | None  # None when the frame could not be decoded at all
    lost: int = 0  # frames missing between the previous accepted frame and this one


@dataclass
class LinkCounters:
    """Per-message tallies of a :class:`LinkMonitor` (frames)."""

    accepted: int = 0
    lost: int = 0
    initial: int = 0
    repeated: int = 0
    wrong_sequence: int = 0
    bad_crc: int = 0
    out_of_range: int = 0
    bad_length: int = 0


@dataclass
class _Link:
    counter: int | None = (
        None  # counter of the last frame that passed the CRC; None: unsynchronised
    )
    last_seen: float | None = None  # s, when that frame came
    last_ok_time: float | None = None  # s, when the last usable frame came


class LinkMonitor:
    """The receiving end's E2E checks: CRC, rolling counter, ranges and timeouts, per message.

    Times are in seconds on any monotonic clock (wall or simulation) passed in by the caller.
    """

    def __init__(self, database: CommandDatabase | None = None) -> None:
        self.database = database or CommandDatabase.load()
        self._links = {name: _Link() for name in self.database.messages}
        self.counters = {name: LinkCounters() for name in self.database.messages}
        self.unknown_id = 0

    def check(self, arbitration_id: int, data: bytes, now: float) -> CheckResult:
        """Check one received frame at time ``now`` (s); never raises on frame content."""
        try:
            frame = self.database.decode(arbitration_id, data)
        except FrameError:
            msg = self.database.message_by_id(arbitration_id)
            if msg is None:
                self.unknown_id += 1
                return CheckResult(LinkStatus.UNKNOWN_ID, None)
            self.counters[msg.name].bad_length += 1
            return CheckResult(LinkStatus.BAD_LENGTH, None)
        name = frame.message.name
        tally, link = self.counters[name], self._links[name]
        if not frame.crc_ok:
            tally.bad_crc += 1
            return CheckResult(LinkStatus.BAD_CRC, frame)
        if link.last_seen is None or now - link.last_seen > frame.message.timeout_s:
            link.counter = None  # a stale link re-synchronises before its data is trusted
        previous, link.counter, link.last_seen = link.counter, frame.counter, now
        if previous is None:
            tally.initial += 1
            return CheckResult(LinkStatus.INITIAL, frame)
        step = (frame.counter - previous) % (1 << frame.message.signals[COUNTER_SIGNAL].length)
        if step == 0:
            tally.repeated += 1
            return CheckResult(LinkStatus.REPEATED, frame)
        if step > frame.message.max_counter_jump:
            tally.wrong_sequence += 1
            return CheckResult(LinkStatus.WRONG_SEQUENCE, frame)
        if frame.out_of_range:
            tally.out_of_range += 1
            return CheckResult(LinkStatus.OUT_OF_RANGE, frame)
        link.last_ok_time = now
        tally.accepted += 1
        tally.lost += step - 1
        return CheckResult(LinkStatus.OK if step == 1 else LinkStatus.OK_LOST, frame, step - 1)

    def timed_out(self, name: str, now: float) -> bool:
        """Whether message ``name`` has had no usable frame for longer than its DBC timeout."""
        last = self._links[name].last_ok_time
        return last is None or now - last > self.database.message(name).timeout_s
