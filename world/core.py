"""Pure core of the world: unicycle kinematics of all robots and their sensors.

Robots are stacked in the scenario's global agent order (``Scenario.agent_ids``).
Commands are held until replaced (zero-order hold); a robot whose agent is lost
keeps still and stays an obstacle for the others.
"""

from __future__ import annotations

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
        self.lost = np.zeros(len(self.ids), dtype=bool)
        self.k = 0
        self.dt = sc.run.dt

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

    def apply(self, cmd: AgentCmd) -> bool:
        """Take an agent's command; False if the agent is unknown or lost."""
        n = self.index.get((cmd.team, cmd.agent))
        if n is None or self.lost[n]:
            return False
        self.cmd[n] = (cmd.v, cmd.omega)
        return True

    def mark_lost(self, team: str, agent: int) -> None:
        n = self.index[(team, agent)]
        self.lost[n] = True
        self.cmd[n] = 0.0

    def advance(self) -> None:
        """Integrate every robot exactly along its arc for one step."""
        self.state = integrate_arc(self.state, self.cmd, self.dt)
        self.k += 1
