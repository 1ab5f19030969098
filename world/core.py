"""Pure core of the world: unicycle kinematics of all robots and their sensors.

Robots are stacked in the scenario's global agent order (``Scenario.agent_ids``).
Commands are held until replaced (zero-order hold); a robot whose agent is lost
keeps still and stays an obstacle for the others.

The world trusts no command (docs/hostile-bus.md): a command is taken only for the
current tick (or, in realtime, a late one still within ``robot.cmd_timeout``), once
per agent and tick, and clamped to ``robot.v_max`` / ``robot.omega_max``; a robot whose
last taken command is older than ``robot.cmd_timeout`` is braked to v = ω = 0 (the
watchdog).  In lockstep every live agent's command of tick k is taken before the
step, so neither the clamp nor the watchdog ever changes a genuine run.
"""

from __future__ import annotations

import math

import numpy as np

from supcov.keys import Keys
from supcov.messages import AgentCmd, AgentState, Clock
from supcov.scenario import Scenario
from supcov.unicycle import control_point, integrate_arc


_NO_NEIGHBOURS = np.zeros((0, 2))
_NO_NEIGHBOURS.flags.writeable = False


class WorldCore:
    def __init__(self, sc: Scenario, poses: np.ndarray):
        self.sc = sc
        self.ids = sc.agent_ids()
        self.index = {aid: n for n, aid in enumerate(self.ids)}
        if poses.shape != (len(self.ids), 3):
            raise ValueError(f"need ({len(self.ids)}, 3) initial poses, got {poses.shape}")
        self.state = np.array(poses, dtype=float)
        self.cmd = np.zeros((len(self.ids), 2))
        self.cmd_k = [-1] * len(self.ids)   # tick of the last command taken per robot
        self.lost = np.zeros(len(self.ids), dtype=bool)
        self.k = 0
        self.dt = sc.run.dt
        # Ticks a command is held (and may arrive late, in realtime) before the watchdog brakes; ≥ 1.
        self.hold_ticks = max(1, int(math.floor(sc.robot.cmd_timeout / self.dt * (1 + 1e-9))))
        self.braked = 0   # robot-ticks the watchdog has stopped so far

    @property
    def t(self) -> float:
        return self.k * self.dt

    def clock(self) -> Clock:
        return Clock(t=self.t, k=self.k, dt=self.dt)

    def sense(self) -> list[AgentState]:
        """Every robot's own state and the control points of all others within R_a."""
        cps = control_point(self.state, self.sc.robot.look_ahead)
        dx = cps[:, 0, None] - cps[None, :, 0]
        dy = cps[:, 1, None] - cps[None, :, 1]
        near = dx * dx + dy * dy < self.sc.avoidance.R_a ** 2
        np.fill_diagonal(near, False)
        t, k = self.t, self.k
        rows = self.state.tolist()
        any_near = near.any(axis=1).tolist()
        out = []
        for n, (team, agent) in enumerate(self.ids):
            x, y, th = rows[n]
            out.append(AgentState(t=t, k=k, team=team, agent=agent, x=x, y=y, theta=th,
                                  neighbours=cps[near[n]] if any_near[n] else _NO_NEIGHBOURS))
        return out

    def inputs(self, keys: Keys) -> dict:
        """Key → handler for every agent's command."""
        return {keys.cmd(team, agent): self.apply for team, agent in self.ids}

    def take(self, cmd: AgentCmd, late: bool = False) -> str | None:
        """Take an agent's command for the current tick; None if taken, else why not (for the counters).

        ``late``: also take a command of an earlier tick still within the watchdog's hold time
        (realtime, where an agent's answer to state(k) may land after the world moved on).  The
        command is clamped to |v| ≤ v_max, |ω| ≤ ω_max.
        """
        n = self.index.get((cmd.team, cmd.agent))
        if n is None:
            return "unknown agent"
        if self.lost[n]:
            return "agent lost"
        if cmd.k > self.k:
            return "for a tick not yet published"
        if cmd.k <= self.k - (self.hold_ticks if late else 1):
            return "stale"
        if cmd.k <= self.cmd_k[n]:
            return "duplicate"
        rb = self.sc.robot
        v = min(max(cmd.v, -rb.v_max), rb.v_max)
        omega = min(max(cmd.omega, -rb.omega_max), rb.omega_max)
        self.cmd[n] = (v, omega)
        self.cmd_k[n] = cmd.k
        return None

    def apply(self, cmd: AgentCmd) -> bool:
        """Take an agent's command for the current tick (lockstep); False if it was not taken."""
        return self.take(cmd) is None

    def mark_lost(self, team: str, agent: int) -> None:
        n = self.index[(team, agent)]
        self.lost[n] = True
        self.cmd[n] = 0.0

    def watchdog(self) -> None:
        """Brake every robot whose last taken command is ``robot.cmd_timeout`` old or older.

        A command of tick j drives the robot over ticks j … j + hold_ticks − 1, i.e. for at most
        cmd_timeout s of simulated time.
        """
        for n, ck in enumerate(self.cmd_k):
            if self.k - ck >= self.hold_ticks and (self.cmd[n, 0] or self.cmd[n, 1]):
                self.cmd[n] = 0.0
                self.braked += 1

    def advance(self) -> None:
        """Integrate every robot exactly along its arc for one step (after the watchdog)."""
        self.watchdog()
        self.state = integrate_arc(self.state, self.cmd, self.dt)
        self.k += 1
