"""A one-line progress display on stderr: sim time, covered fraction, agents per mode."""

from __future__ import annotations

import sys
import time

from supcov.messages import Status
from supcov.transition import Mode

_SHORT = {Mode.COVERAGE: "cov", Mode.TO_TRACKING: "→trk", Mode.TRACKING: "trk", Mode.TO_COVERAGE: "→cov",
          Mode.DONE: "done"}


def status_line(t: float, t_max: float, statuses: dict[str, Status]) -> str:
    """``t=  123.4 s  covered 0.8123  cov 2 trk 1 →cov 1`` (all teams together)."""
    counts: dict[int, int] = {}
    covered = min((s.covered_fraction for s in statuses.values()), default=0.0)
    for s in statuses.values():
        for m, n in s.modes.items():
            counts[m] = counts.get(m, 0) + n
    modes = " ".join(f"{_SHORT[Mode(m)]} {n}" for m, n in sorted(counts.items()) if m in _SHORT)
    return f"t={t:7.1f} s / {t_max:.0f} s  covered {covered:.4f}  {modes}"


class Progress:
    """Redraws at most ``rate`` times per second on a terminal; on a pipe, one line every ``every`` s."""

    def __init__(self, t_max: float, enabled: bool = True, rate: float = 5.0, every: float = 10.0):
        self.t_max, self.enabled = t_max, enabled
        self.tty = sys.stderr.isatty()
        self.period = 1.0 / rate if self.tty else every
        self._next = 0.0
        self._width = 0

    def __call__(self, t: float, statuses: dict[str, Status]) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period
        line = status_line(t, self.t_max, statuses)
        if self.tty:
            sys.stderr.write("\r" + line.ljust(self._width))
            self._width = len(line)
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self._width:
            sys.stderr.write("\n")
            sys.stderr.flush()
