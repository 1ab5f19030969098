"""The in-process reference engine (architecture §5).

The same pure cores as the distributed run, passing the same messages over an
in-memory bus with the same keys, in lockstep order (architecture §3):

1. the world publishes the clock and every agent's state for tick k;
2. each agent, holding the guidance of tick k−1, publishes pose(k) and cmd(k);
3. each supervisor integrates poses(k) (and the other teams' increments of
   tick k−1), decides, and publishes guidance(k), patches, its pose and status;
4. the world applies cmd(k) and integrates to tick k+1.

It is the oracle the distributed lockstep run is compared against.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agent.core import AgentCore
from agent.vector_core import VectorAgentCore
from supcov.analysis.log import RunLog
from supcov.bus import Bus
from supcov.keys import Keys
from supcov.messages import Status
from supcov.scenario import Scenario, initial_poses, make_grid, make_importance, run_seed
from supervisor.core import SupervisorCore
from supcov.unicycle import control_point
from world.core import WorldCore
from world.donegate import DoneGate


class _KeyCache:
    """The run's :class:`Keys`, each key string built once: a tick publishes about 6 per agent."""

    def __init__(self, keys: Keys):
        self._keys = keys

    def __getattr__(self, name: str):
        make = getattr(self._keys, name)
        if not callable(make):
            return make
        memo: dict[tuple, str] = {}

        def cached(*args):
            key = memo.get(args)
            if key is None:
                key = memo[args] = make(*args)
            return key

        setattr(self, name, cached)  # later look-ups skip __getattr__
        return cached


@dataclass
class EngineResult:
    log: RunLog
    supervisors: list[SupervisorCore]
    wall_time: float
    ticks: int
    events: list[str] = field(default_factory=list)

    @property
    def final_field(self) -> np.ndarray:
        """The first team's A at the end (every team's A is the merged team field)."""
        return self.supervisors[0].field.a


class Engine:
    def __init__(self, sc: Scenario, *, seed: int | None = None, strategy: str = "supervised", run_id: str = "sim",
                 reference: bool = False):
        """``reference``: step the agents with the (2,)-array form of their step (agent/vector_core.py),
        the path the float step is tested against and the bench's yardstick; the same run to the bit."""
        self.sc, self.strategy = sc, strategy
        self.seed = run_seed(sc, seed)
        self.keys = _KeyCache(Keys(run=run_id))
        grid = make_grid(sc)
        phi = make_importance(sc, grid)
        self.bus = Bus()
        self.log = RunLog(sc)
        self.bus.tap(self.log.add)  # the log ignores what it does not need (states, patches)
        self.world = WorldCore(sc, initial_poses(sc, self.seed))
        teams = [t.name for t in sc.teams]
        agent_core = VectorAgentCore if reference else AgentCore
        self.agents = [agent_core(sc, team, i, strategy, grid, phi) for team, i in sc.agent_ids()]
        self.supervisors = [SupervisorCore(sc, name, strategy, grid, phi, peers=teams) for name in teams]
        for a in self.agents:
            self.bus.wire(a.inputs(self.keys))
        for s in self.supervisors:
            self.bus.wire(s.inputs(self.keys))
        self.bus.wire(self.world.inputs(self.keys))
        # Per agent, in the world's order (the agents are built in it): its state, pose and command keys.
        self._agent_keys = [(self.keys.state(a.team, a.agent), self.keys.pose(a.team, a.agent),
                             self.keys.cmd(a.team, a.agent)) for a in self.agents]
        self.events: list[str] = []
        # The world process's gate on a team's done (world/donegate.py); a genuine done always passes.
        self.gate = DoneGate(sc, grid, phi, slack=0.0)   # lockstep
        self.done_refused = 0
        self._status: dict[str, Status] = {}
        for s in self.supervisors:
            self.bus.subscribe(self.keys.status(s.team), self._on_status)

    def _on_status(self, msg: Status) -> None:
        if msg.done:
            why = self.gate.judge(msg.team)
            if why is not None:
                self.done_refused += 1
                if self.done_refused == 1:
                    self.events.append(f"t={msg.t:.2f} s: team {msg.team}'s done refused: {why}")
                msg = dataclasses.replace(msg, done=False)
        self._status[msg.team] = msg

    @property
    def done(self) -> bool:
        return len(self._status) == len(self.supervisors) and all(s.done for s in self._status.values())

    def run(self, progress: Callable[[float, dict[str, Status]], None] | None = None,
            max_ticks: int | None = None) -> EngineResult:
        sc, keys, bus = self.sc, self.keys, self.bus
        start = time.perf_counter()
        for s in self.supervisors:
            s.initial().publish(bus.publish, keys)
        # Ticks 0 … round(t_max/dt), as the world node runs them; or exactly max_ticks.
        limit = int(round(sc.run.t_max / sc.run.dt)) + 1 if max_ticks is None else max_ticks
        ticks = 0
        while ticks < limit and not self.done:
            self.tick()
            ticks += 1
            if progress is not None:
                progress(self.world.t, self._status)
        wall = time.perf_counter() - start
        return EngineResult(log=self.log, supervisors=self.supervisors, wall_time=wall, ticks=ticks,
                            events=self.events)

    def tick(self) -> None:
        keys, bus, world = self.keys, self.bus, self.world
        bus.publish(keys.clock(), world.clock())
        self.gate.observe(world.k, control_point(world.state, self.sc.robot.look_ahead))
        for st, agent, (state_key, pose_key, cmd_key) in zip(world.sense(), self.agents, self._agent_keys):
            bus.publish(state_key, st)
            pose, cmd = agent.step(st)
            bus.publish(pose_key, pose)
            bus.publish(cmd_key, cmd)
        t, k = world.t, world.k
        for s in self.supervisors:
            out = s.step(t, k)
            self.events.extend(out.events)
            self.log.events.extend(out.events)
            out.publish(bus.publish, keys)
        world.advance()
