"""Engage and disengage from the terminal: single key presses read by a background thread.

Keys: ``e`` engage, ``d`` or space disengage, ``q`` quit. Only when stdin is a terminal: the
terminal is put in cbreak mode (keys arrive unbuffered, Ctrl-C still raises SIGINT) and restored on
:meth:`KeyboardReader.stop`. ``select`` with a timeout lets the thread notice the stop request.
"""

from __future__ import annotations

import os
import select
import sys
import threading
from collections.abc import Callable
from typing import Any

KEYS = {"e": "engage", "d": "disengage", " ": "disengage", "q": "quit"}
"""Key -> request name."""

_POLL_S = 0.1  # s between checks of the stop flag


class KeyboardReader:
    """Reads keys from a TTY stdin and calls ``on_key(request_name)`` for the known ones."""

    def __init__(self, on_key: Callable[[str], None], stream=None) -> None:
        self.stream = stream or sys.stdin
        self.on_key = on_key
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: list[Any] | None = None  # the terminal's attributes while in cbreak mode

    @staticmethod
    def available(stream=None) -> bool:
        """Whether ``stream`` (default stdin) is a terminal."""
        stream = stream or sys.stdin
        try:
            return stream.isatty()
        except (AttributeError, ValueError):
            return False

    def start(self) -> None:
        """Switch the terminal to cbreak mode and start reading."""
        import termios
        import tty

        fd = self.stream.fileno()
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._thread = threading.Thread(target=self._run, name="keyboard", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        fd = self.stream.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], _POLL_S)
            if not ready:
                continue
            raw = os.read(fd, 1)  # unbuffered: a TextIOWrapper would hide bytes from select
            if not raw:
                return  # end of input
            key = raw.decode(errors="ignore").lower()
            if key in KEYS:
                self.on_key(KEYS[key])

    def stop(self) -> None:
        """Stop reading and restore the terminal."""
        import termios

        self._stop.set()
        if self._thread is not None:
            self._thread.join(2 * _POLL_S + 1.0)
        if self._saved is not None:
            termios.tcsetattr(self.stream.fileno(), termios.TCSADRAIN, self._saved)
            self._saved = None
