"""The MCAP log of one drive, written through :mod:`autopilot.logs.mcap_log`.

Channels (times are Unix seconds; every message carries its own timestamp):

=========================  ==================================================================
topic                      content
=========================  ==================================================================
``/run/drive/info``        target speed, route waypoints (ENU m), route file, allocator
``/run/drive/scene``       the route as a line with waypoint spheres (Foxglove 3D panel)
``/run/drive/state``       per cycle: true CTE (m, + port), SOG, waypoints passed, PID output
                           u, mode, measured and commanded drives (what ``ap review`` plots)
``/run/drive/pose``        boat pose in the route's ENU plane (dead-reckoned to the cycle)
``/run/drive/fix``         every accepted GNSS fix as foxglove.LocationFix
``/run/drive/log``         events and alarms (foxglove.Log)
``/run/drive/end``         end condition, waypoints passed, counters
``/drive/input/<stream>``  every accepted input message as decoded (SI, compass angles)
``/drive/command``         per cycle: the commands sent (rpm, rad), engage state, neutral flag
``/drive/alarm``           each alarm: kind, source, action, fault code, message
``/drive/timing``          per cycle: period, lateness against the deadline, compute time
``/can/rx``, ``/can/tx``   raw frames: identifier, payload (hex), flags; tx with send success
=========================  ==================================================================

Metadata: ``ap.config`` (the drive config), ``ap.route`` (file, sha256, waypoints in degrees),
``ap.allocator`` (name and sha256 of the policy file, or of the name and allocator config),
``ap.bus`` (interface, channel, dry run), plus the logger's versions and command line.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from autopilot.bus.nmea2000 import N2kMessage
from autopilot.drive.failsafe import Alarm
from autopilot.logs.mcap_log import LogConfig, McapLogger
from autopilot.nav.route import Route

RUN_ID = "drive"
"""The run id of a drive in the log (one run per file)."""

_LEVELS = {1: "WARNING", 2: "ERROR", 3: "FATAL"}  # alarm action -> foxglove.Log level


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 16), b""):
            digest.update(block)
    return digest.hexdigest()


def allocator_hash(name_or_path: str, config_files: Sequence[Path] = ()) -> str:
    """sha256 identifying an allocator: of the policy file, or of its name and config files."""
    path = Path(name_or_path)
    if path.is_file():
        return file_sha256(path)
    digest = hashlib.sha256(name_or_path.encode())
    for config in config_files:
        digest.update(Path(config).read_bytes())
    return digest.hexdigest()


def _frame(msg: Any) -> dict[str, Any]:
    return {
        "id": int(msg.arbitration_id),
        "data": bytes(msg.data).hex(),
        "extended": bool(msg.is_extended_id),
        "error": bool(msg.is_error_frame),
    }


class DriveLog:
    """The channels of one drive in an MCAP file.

    Args:
        path: the .mcap file.
        config: the drive configuration (a dataclass or mapping), recorded as ``ap.config``.
        route: the route driven.
        allocator: ``{"name": ..., "sha256": ...}``.
        bus: ``{"interface": ..., "channel": ..., "dry_run": ...}``.
        log_config: flush interval etc.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        config: Any,
        route: Route,
        allocator: Mapping[str, str],
        bus: Mapping[str, Any],
        log_config: LogConfig | None = None,
    ) -> None:
        route_record = {
            "file": route.source,
            "sha256": file_sha256(route.source),
            "latlon_deg": json.dumps(route.latlon.tolist()),
        }
        self.logger = McapLogger(
            path,
            config=config,
            log_config=log_config,
            metadata={
                "ap.route": route_record,
                "ap.allocator": dict(allocator),
                "ap.bus": {k: str(v) for k, v in bus.items()},
            },
        )
        self.run = self.logger.run(RUN_ID)
        self.path = Path(path)
        self.allocator = str(allocator.get("name", ""))

    def start(self, t: float, target_speed_ms: float, route: Route) -> None:
        """Run info and the route scene."""
        self.run.info(
            t,
            target_speed_ms=target_speed_ms,
            waypoints_xy=route.enu,
            route_file=route.source,
            allocator=self.allocator,
        )
        self.run.track(t, route.enu)

    def rx(self, t: float, msg: Any) -> None:
        """A raw received frame."""
        self.logger.log_json("/can/rx", t, _frame(msg))

    def tx(self, t: float, msg: Any, ok: bool) -> None:
        """A raw frame handed to the bus (``ok``: the send did not raise)."""
        self.logger.log_json("/can/tx", t, {**_frame(msg), "ok": bool(ok)})

    def input(self, t: float, stream: str, msg: N2kMessage) -> None:
        """An accepted input message as decoded; invalid fields are listed, not logged."""
        values = {k: v for k, v in msg.values.items() if v is not None}
        self.logger.log_json(
            f"/drive/input/{stream}",
            t,
            {
                "pgn": msg.pgn,
                "source": msg.source,
                **values,
                "invalid_fields": list(msg.invalid_fields),
            },
        )

    def state(self, t: float, **values: Any) -> None:
        """The per-cycle plot channel (``cte_m``, ``speed_ms``, ``waypoints_passed``, extras)."""
        self.run.state(t, **values)

    def pose(self, t: float, x: float, y: float, yaw: float) -> None:
        """Boat pose from position (ENU m) and yaw (rad from east)."""
        self.run.pose(t, (x, y, 0.0), (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)))

    def fix(self, t: float, lat_deg: float, lon_deg: float) -> None:
        """A GNSS fix."""
        self.run.fix(t, lat_deg, lon_deg)

    def command(self, t: float, **values: Any) -> None:
        """The commands of one cycle."""
        self.logger.log_json("/drive/command", t, values)

    def alarm(self, t: float, alarm: Alarm) -> None:
        """An alarm, on its channel and as an event."""
        self.logger.log_json(
            "/drive/alarm",
            t,
            {
                "kind": alarm.kind.name,
                "source": alarm.source,
                "action": alarm.action.name,
                "fault_code": alarm.fault_code.name,
                "message": alarm.message,
            },
        )
        self.run.event(
            t,
            f"ALARM {alarm.kind.name} ({alarm.action.name}): {alarm.message}",
            _LEVELS[int(alarm.action)],
        )

    def event(self, t: float, message: str, level: str = "INFO") -> None:
        """An operator or loop event."""
        self.run.event(t, message, level)

    def timing(self, t: float, **values: float) -> None:
        """Loop timing of one cycle, s."""
        self.logger.log_json("/drive/timing", t, values)

    def end(self, t: float, end_condition: str, waypoints_passed: int, **extra: Any) -> None:
        """End of the drive."""
        self.run.end(t, end_condition, waypoints_passed, **extra)

    def close(self) -> None:
        """Finish the file."""
        self.logger.close()
