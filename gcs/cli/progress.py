"""Progress lines for long commands: on stderr, so stdout stays for results."""

from __future__ import annotations

import sys
import time


class ProgressLog:
    """Prints timestamped progress; on a terminal, counters overwrite their own line."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self._last_count = 0.0
        self._open_line = False

    def message(self, text: str) -> None:
        if self.quiet:
            return
        self._close()
        print(f"[{time.perf_counter() - self.start:6.1f} s] {text}", file=sys.stderr, flush=True)

    def count(self, what: str, done: int, total: int) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if done < total and now - self._last_count < (0.2 if self.tty else 5.0):
            return
        self._last_count = now
        line = f"[{now - self.start:6.1f} s] {what}: {done}/{total}"
        if self.tty:
            print("\r" + line, end="" if done < total else "\n", file=sys.stderr, flush=True)
            self._open_line = done < total
        else:
            print(line, file=sys.stderr, flush=True)

    def _close(self) -> None:
        if self._open_line:
            print(file=sys.stderr)
            self._open_line = False
