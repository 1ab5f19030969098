"""Plausibility of a message's tick and time, and of an agent's motion: the rules every node applies.

Pure (no Zenoh, asyncio or clock reads: the caller passes the wall time).  On an
insecure bus anyone can publish on any key; the codec (:mod:`supcov.wire`) already
refuses malformed payloads and payloads whose ids disagree with their key.  What
is left are well-formed messages with a forged tick: one guidance with
k = 2^53 would look newer than every real guidance for the rest of the run and
capture the agent.  These rules refuse such messages before any handler sees
them; see docs/hostile-bus.md for exactly what they do and do not stop.

The rule (:class:`Clockwatch`): the world computes every message's time as
t = k·dt, so a message must carry t = k·dt (to rounding), and its tick must lie
within a window around the newest clock the receiver has accepted:

* not more than ``ahead`` ticks beyond it, plus what the world can have ticked
  since that clock arrived (``rate`` ticks per wall second) — so a receiver that
  was frozen or starved catches up with a real clock that moved on, but a
  forged k = 2^53 is refused for the rest of the run;
* not more than ``behind`` ticks before it (real messages that old are stale in
  every mode; refusing them keeps a replay of an old recording out).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Window of a genuine message around the receiver's newest clock, in ticks.  A real message
# is at most a couple of ticks ahead of the receiver's clock (the clock and a message of the
# same tick travel on different keys, which Zenoh does not order among themselves).
AHEAD_TICKS = 20
BEHIND_TICKS = 2000
# Ticks per wall second a world can run at, beyond which a clock jump is not believed.
# Realtime: speed/dt times this factor of slack; lockstep: LOCKSTEP_RATE (the in-process
# engine, far faster than any distributed run, does about 2,000 ticks/s on these machines).
REALTIME_RATE_SLACK = 2.0
LOCKSTEP_RATE = 20_000.0
# |t − k·dt| accepted, relative to max(1 s, |k·dt|): the world's own t = k·dt is exact.
TIME_REL_TOL = 1e-9


def tick_rate(mode: str, dt: float, speed: float) -> float:
    """Most ticks per wall second a real world of this run can advance (see the constants above)."""
    if mode == "realtime":
        return REALTIME_RATE_SLACK * speed / dt
    return LOCKSTEP_RATE


def time_matches_tick(t: float, k: int, dt: float) -> bool:
    """True if ``t`` (s) is the time of tick ``k`` (the world's t = k·dt), to rounding."""
    want = k * dt
    return math.isfinite(t) and abs(t - want) <= TIME_REL_TOL * max(1.0, abs(want))


@dataclass
class Clockwatch:
    """What one receiver knows of the run's clock, and the judgement of incoming ticks against it.

    ``dt`` s per tick; ``rate`` ticks per wall second (:func:`tick_rate`); ``newest`` the newest
    accepted clock tick (−1 before the first: the world starts at 0); ``since`` the wall time (s,
    any monotonic origin) at which it was accepted.
    """

    dt: float
    rate: float
    ahead: int = AHEAD_TICKS
    behind: int = BEHIND_TICKS
    newest: int = -1
    since: float | None = None

    def horizon(self, now: float) -> int:
        """The largest tick believable at wall time ``now`` (s)."""
        grown = 0 if self.since is None else max(0.0, now - self.since) * self.rate
        return self.newest + self.ahead + int(min(grown, 2.0 ** 62))

    def judge(self, k: int, t: float, now: float, behind: bool = True) -> str | None:
        """None if tick ``k`` at time ``t`` is plausible at wall time ``now``; else the reason, for the log.

        ``behind=False`` skips the too-old rule (for reports that may truthfully be old).
        """
        if not time_matches_tick(t, k, self.dt):
            return f"t={t!r} s is not the time of tick {k} (k·dt = {k * self.dt!r} s)"
        if k > self.horizon(now):
            return f"tick {k} is far ahead of the newest clock (tick {self.newest})"
        if behind and k < self.newest - self.behind:
            return f"tick {k} is far behind the newest clock (tick {self.newest})"
        return None

    def saw_clock(self, k: int, now: float) -> None:
        """Record an accepted clock (or own-state) tick ``k`` received at wall time ``now`` (s)."""
        if k > self.newest:
            self.newest, self.since = k, now
        elif self.since is None:
            self.since = now


def max_control_point_speed(v_max: float, omega_max: float, look_ahead: float) -> float:
    """Fastest a unicycle's control point (look-ahead L m) can move, m/s: √(v_max² + (L·ω_max)²).

    Its velocity is (v cos θ − L ω sin θ, v sin θ + L ω cos θ), of norm √(v² + L²ω²).
    """
    return math.hypot(v_max, look_ahead * omega_max)


# Slack on the distance a pose may move: rounding of the arc integration and of the control
# point, relative to the allowed distance, plus an absolute floor in m.
MOTION_REL_TOL = 1e-9
MOTION_ABS_TOL = 1e-9


class MotionGate:
    """Refuses agent poses whose control point moved faster than the robot can.

    Knows each agent's last accepted control point and tick; the first pose is checked
    against the initial control point (from the scenario and seed) at tick 0.
    """

    def __init__(self, initial: dict[int, tuple[float, float]], max_speed: float, dt: float):
        self.last = {i: (0, float(x), float(y)) for i, (x, y) in initial.items()}
        self.max_speed, self.dt = max_speed, dt

    def judge(self, agent: int, k: int, p: tuple[float, float]) -> str | None:
        """None if agent ``agent`` can be at control point ``p`` (m) at tick ``k``; else the reason."""
        prev = self.last.get(agent)
        if prev is None:
            return f"no agent {agent}"
        k0, x0, y0 = prev
        if k < k0:
            return None  # older than what was accepted: the caller's staleness rule handles it
        reach = self.max_speed * (k - k0) * self.dt
        d = math.hypot(float(p[0]) - x0, float(p[1]) - y0)
        if d > reach * (1.0 + MOTION_REL_TOL) + MOTION_ABS_TOL:
            return (f"moved {d:.3f} m in {k - k0} ticks since tick {k0}; the robot can move at most "
                    f"{reach:.3f} m ({self.max_speed:.3g} m/s)")
        return None

    def accept(self, agent: int, k: int, p: tuple[float, float]) -> None:
        k0 = self.last[agent][0]
        if k >= k0:
            self.last[agent] = (k, float(p[0]), float(p[1]))


# --- other teams' coverage increments ------------------------------------------------------
#
# A supervisor merges its peers' increments of A into its own field, so a rogue peer (with
# ``--secure``: the holder of that team's supervisor certificate; on a plain bus, anyone)
# could otherwise add any amount anywhere and end this team's task at once.  A genuine
# increment holds, per agent that moved since its last pose, one window: the sensing of one
# segment of Δ s, whose every cell is at most M·Δ (the kernel (1 − d²/R²)² peaks at 1 and the
# intensity at 1) and whose sum is at most M·Δ·V, V the largest lattice sum of that kernel.
# An agent's segments are consecutive pieces of its run, so by time t a team of n agents has
# at most n·t agent-seconds to spend.  Each window is charged the least time it could have
# taken, and a peer that spends more than it has is refused: what it can still add is what n
# perfect sensors could have sensed by then (docs/hostile-bus.md).

# Slack on the agent-seconds budget: relative (the sampled lattice maximum of the kernel sum),
# and in ticks of the peer's clock (a realtime pose may be stamped a tick or two ahead of the
# supervisor's step).
BUDGET_REL_SLACK = 0.01
BUDGET_TICK_SLACK = 20


def kernel_lattice_sum(r: float, h: float, samples: int = 16) -> float:
    """Largest Σ over cell centres of (1 − d²/r²)²₊ for a disc centre anywhere in a cell (r, h in m).

    Sampled on ``samples``² centre offsets within one cell (the sum is periodic in them).
    """
    n = int(math.ceil(r / h)) + 2
    c = (np.arange(-n, n + 1) * h)[None, :]
    best = 0.0
    for ox in (np.arange(samples) + 0.5) / samples * h:
        dx2 = (c - ox) ** 2
        for oy in (np.arange(samples) + 0.5) / samples * h:
            g = 1.0 - (dx2 + ((c - oy) ** 2).T) / (r * r)
            np.maximum(g, 0.0, out=g)
            best = max(best, float(np.sum(g * g)))
    return best


class IncrementGate:
    """Judges the peers' coverage increments against what their agents can have sensed.

    ``sizes``: team → number of agents; ``m`` the sensor's peak M (one agent adds at most M·Δ to a
    cell's A in Δ s), ``r`` its radius R (m), ``h`` the grid's cell (m), ``shape`` the grid's
    (rows, cols), ``dt`` s per tick.
    """

    def __init__(self, sizes: dict[str, int], m: float, r: float, h: float, shape: tuple[int, int], dt: float):
        self.sizes, self.m, self.dt = dict(sizes), float(m), float(dt)
        self.rows, self.cols = int(shape[0]), int(shape[1])
        self.volume = kernel_lattice_sum(r, h)       # cells, of one agent-second at M = 1
        self.spent = {team: 0.0 for team in sizes}   # agent-seconds charged to each team so far

    def cost(self, windows) -> float:
        """Least agent-seconds of sensing the windows need (s); math.inf if no genuine increment has them."""
        total = 0.0
        for i0, j0, inc in windows:
            a = np.asarray(inc, dtype=float)
            rows, cols = a.shape
            if i0 < 0 or j0 < 0 or i0 + rows > self.rows or j0 + cols > self.cols:
                return math.inf
            if a.size == 0:
                continue
            if not np.all(a >= 0.0):
                return -math.inf
            total += max(float(a.max()), float(a.sum()) / self.volume) / self.m
        return total

    def judge(self, team: str, k: int, t: float, windows) -> str | None:
        """None if ``team``'s increment of tick ``k`` (time ``t`` s) is possible; else the reason."""
        n = self.sizes.get(team)
        if n is None:
            return f"no team {team!r}"
        if len(windows) > n:
            return f"{len(windows)} windows, but team {team} has {n} agents (one window per agent and tick)"
        c = self.cost(windows)
        if c == math.inf:
            return "a window reaches outside the grid"
        if c == -math.inf:
            return "negative sensing"
        have = n * (max(t, 0.0) * (1.0 + BUDGET_REL_SLACK) + BUDGET_TICK_SLACK * self.dt)
        if self.spent[team] + c > have:
            return (f"claims {self.spent[team] + c:.2f} agent-seconds of sensing by t={t:.2f} s; "
                    f"{n} agents have at most {have:.2f}")
        return None

    def accept(self, team: str, windows) -> None:
        self.spent[team] += self.cost(windows)
