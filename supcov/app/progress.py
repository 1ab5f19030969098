"""A one-line progress display on stderr: sim time, covered fraction against the goal, wall time,
an estimate of the end, and how many agents are in each mode."""

from __future__ import annotations

import collections
import sys
import time

from supcov.messages import Status
from supcov.transition import Mode

# Words for people; the legend printed once at the start says what each mode means.
MODE_WORDS = {Mode.COVERAGE: "covering", Mode.TO_TRACKING: "to-tracking", Mode.TRACKING: "tracking",
              Mode.TO_COVERAGE: "to-covering", Mode.DONE: "done"}
LEGEND = ("modes: covering = sensing and following the coverage law (γ = 1); to-tracking / to-covering = "
          "the γ ramp between the two; tracking = travelling to a deployment target, sensor off (γ = 0)")
# The estimate uses the covered fraction's rate over this much recent wall time, s.
RATE_WINDOW = 10.0


def _duration(s: float) -> str:
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def status_line(t: float, goal: float, statuses: dict[str, Status], wall: float,
                eta: str | None = None) -> str:
    """``t= 123.4 s  covered 0.8123 of 0.999  wall 12 s  end in ~30 s  covering 3, tracking 1``."""
    counts: dict[int, int] = {}
    covered = min((s.covered_fraction for s in statuses.values()), default=0.0)
    for s in statuses.values():
        for m, n in s.modes.items():
            counts[m] = counts.get(m, 0) + n
    modes = ", ".join(f"{MODE_WORDS[Mode(m)]} {n}" for m, n in sorted(counts.items()) if n and m in MODE_WORDS)
    parts = [f"t={t:7.1f} s", f"covered {covered:.4f} of {goal:g}", f"wall {_duration(wall)}"]
    if eta:
        parts.append(eta)
    if modes:
        parts.append(modes)
    return "  ".join(parts)


class EndEstimate:
    """When will the run end? At the goal, from the covered fraction's recent rate per wall second,
    or at t_max, from the simulated seconds per wall second so far — whichever comes first.

    Coverage slows down near the goal (the last scattered cells), so the goal estimate is a lower
    bound more often than not; the t_max estimate is an upper bound.
    """

    def __init__(self, t_max: float, goal: float):
        self.t_max, self.goal = t_max, goal
        self._hist: collections.deque[tuple[float, float]] = collections.deque()

    def __call__(self, wall: float, t: float, covered: float) -> str | None:
        self._hist.append((wall, covered))
        while len(self._hist) > 2 and wall - self._hist[1][0] >= RATE_WINDOW:
            self._hist.popleft()
        if wall <= 0 or t <= 0:
            return None
        to_t_max = (self.t_max - t) * wall / t
        w0, c0 = self._hist[0]
        rate = (covered - c0) / (wall - w0) if wall - w0 >= 1.0 else 0.0
        if rate > 0 and (to_goal := (self.goal - covered) / rate) < to_t_max:
            return f"end in ~{_duration(max(0.0, to_goal))}"
        return f"end in ≤ {_duration(to_t_max)} (t_max)"


class Progress:
    """Redraws at most ``rate`` times per second on a terminal; on a pipe, one line every ``every`` s."""

    def __init__(self, t_max: float, goal: float, enabled: bool = True, rate: float = 5.0, every: float = 10.0):
        self.t_max, self.goal, self.enabled = t_max, goal, enabled
        self.tty = sys.stderr.isatty()
        self.period = 1.0 / rate if self.tty else every
        self._next = 0.0
        self._width = 0
        self._start = time.monotonic()
        self._eta = EndEstimate(t_max, goal)
        self._legend = False

    def __call__(self, t: float, statuses: dict[str, Status]) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.period
        if not self._legend:
            self._legend = True
            sys.stderr.write(LEGEND + "\n")
        wall = now - self._start
        covered = min((s.covered_fraction for s in statuses.values()), default=0.0)
        line = status_line(t, self.goal, statuses, wall, self._eta(wall, t, covered))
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
