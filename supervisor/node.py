"""The supervisor process of one team: a thin asyncio shell over :class:`SupervisorCore`.

Startup: wait until its agents and the other supervisors are up, then publish
the initial guidance (tick −1).  Lockstep tick k: once poses(k) of every live
agent and the other supervisors' increments and claims of tick k−1 are in, step
and publish.  Realtime: step every dt/speed wall seconds with whatever arrived.
An agent whose liveliness token disappears is marked lost: its target is freed
and the planner works with the others.
"""

from __future__ import annotations

import asyncio

from supcov.node import (Alive, NodeConfig, Out, Runtime, Stall, Ticker, add_node_arguments, agent_name,
                         node_config_from_namespace, pump, run_role, supervisor_name)
from supcov.plausible import MotionGate, max_control_point_speed
from supcov.scenario import Scenario, initial_poses
from supcov.unicycle import control_point
from supcov.zenoh_io import Inbox, Message, ZenohNode
from supervisor.core import SupervisorCore


def motion_gate(sc: Scenario, seed: int, team: str) -> MotionGate:
    """The pose-speed gate of ``team``'s agents, starting from their initial control points."""
    cps = control_point(initial_poses(sc, seed), sc.robot.look_ahead)
    start = {i: tuple(cps[n]) for n, (tm, i) in enumerate(sc.agent_ids()) if tm == team}
    rb = sc.robot
    return MotionGate(start, max_control_point_speed(rb.v_max, rb.omega_max, rb.look_ahead), sc.run.dt)


class SupervisorNode:
    def __init__(self, rt: Runtime, z: ZenohNode, team: str):
        self.rt, sc, keys = rt, rt.sc, rt.keys
        if team not in {t.name for t in sc.teams}:
            raise SystemExit(f"supcov supervisor: no team {team!r} in scenario {sc.name!r}")
        self.team = team
        self.peers = [t.name for t in sc.teams if t.name != team]
        self.core = SupervisorCore(sc, team, rt.cfg.strategy, rt.grid, rt.phi, peers=[t.name for t in sc.teams])
        self.handlers = self.core.inputs(keys)
        self.inbox = Inbox()
        for key in (*self.handlers, keys.clock()):
            z.subscribe(key, self.inbox.on_sample)
        self.out: dict[str, Out] = {}
        self.z = z
        lockstep = rt.cfg.mode == "lockstep"
        self.alive = Alive(z, keys, [agent_name(team, i) for i in range(self.core.n)]
                           + [supervisor_name(p) for p in self.peers],
                           lost_timeout=rt.cfg.lost_timeout if lockstep else 0.0)
        self.pose_k = {i: -1 for i in range(self.core.n)}    # newest pose tick per agent
        self.peer_k = {p: (-2, -2) for p in self.peers}        # newest (coverage, claims) tick per peer
        self.clock_t, self.clock_k, self.over = 0.0, 0, False
        self.motion = motion_gate(sc, rt.seed, team)
        z.declare_token(keys.alive(*supervisor_name(team).split("/")))

    def _send(self, key: str, msg) -> None:
        out = self.out.get(key)
        if out is None:
            out = self.out[key] = Out(self.z, key)
        out.send(msg)

    def handle(self, m: Message) -> None:
        got = self.rt.decode(m.key, m.payload)
        if got is None:
            return
        kind, obj = got
        if not self.rt.plausible(m.key, kind, obj):
            return
        if kind == "clock":
            self.clock_t, self.clock_k = max(self.clock_t, obj.t), max(self.clock_k, obj.k)
            self.over = self.over or obj.done
            return
        if kind == "pose":
            if obj.k <= self.pose_k[obj.agent]:
                self.rt.dropped += 1
                return
            # A pose further from the last one than the robot can drive is refused (a forged
            # pose jumping across the domain would otherwise "cover" everything it passes).
            why = self.motion.judge(obj.agent, obj.k, (obj.p[0], obj.p[1]))
            if why is not None:
                self.rt.refuse(m.key, why)
                return
            self.motion.accept(obj.agent, obj.k, (obj.p[0], obj.p[1]))
            self.pose_k[obj.agent] = obj.k
        elif kind in ("coverage", "claims"):
            cov, cl = self.peer_k[obj.team]
            self.peer_k[obj.team] = (max(cov, obj.k), cl) if kind == "coverage" else (cov, max(cl, obj.k))
        self.handlers[m.key](obj)

    def _check_liveliness(self, t: float) -> None:
        gone = self.alive.update()
        if self.over:
            return  # after the last clock, processes leave by design: that is not a loss
        for name in gone:
            for i in range(self.core.n):
                if name == agent_name(self.team, i):
                    self.core.mark_lost(i, t)
                    self.rt.log.warning("agent %s/%d is gone at t=%.2f s: target released, replanning",
                                        self.team, i, t)
        returned = self.alive.take_returned()
        for name in returned:
            for i in range(self.core.n):
                if name == agent_name(self.team, i) and self.core.tracks[i].lost:
                    self.core.readmit(i, t)
                    self.rt.log.warning("agent %s/%d is back at t=%.2f s: re-admitted in coverage mode",
                                        self.team, i, t)
        if returned:
            # What it (or a peer) missed while away: every latest output again (receivers drop exact repeats).
            self.z.republish()

    def _live_agents(self) -> list[int]:
        return [i for i, tr in enumerate(self.core.tracks) if not tr.lost]

    def _live_peers(self) -> list[str]:
        return [p for p in self.peers if supervisor_name(p) in self.alive.present]

    def _ready(self, k: int) -> bool:
        agents = all(self.pose_k[i] >= k for i in self._live_agents())
        peers = all(min(self.peer_k[p]) >= k - 1 for p in self._live_peers()) if k > 0 else True
        return agents and peers

    async def run(self, stop: asyncio.Event) -> int:
        cfg = self.rt.cfg
        names = {agent_name(self.team, i) for i in range(self.core.n)} | {supervisor_name(p) for p in self.peers}
        if cfg.expect_recorder:
            names.add("recorder")
        if not await self.alive.wait_for(names, cfg.startup_timeout, stop):
            return 0 if stop.is_set() else 3
        self.core.initial().publish(self._send, self.rt.keys)
        if cfg.mode == "lockstep":
            await self._lockstep(stop)
        else:
            await self._realtime(stop)
        return 0

    def _step(self, t: float, k: int) -> None:
        self.rt.t, self.rt.k = t, k
        out = self.core.step(t, k)
        for e in out.events:
            self.rt.log.info("%s", e)
        out.publish(self._send, self.rt.keys)

    async def _lockstep(self, stop: asyncio.Event) -> None:
        dt, k = self.rt.sc.run.dt, 0
        stall = Stall(self.rt.cfg.stall_warning)
        while not stop.is_set() and not self.over:
            await pump(self.inbox, self.handle)
            self._check_liveliness(k * dt)
            if self._ready(k):
                self._step(k * dt, k)
                k += 1
                stall.progress()
            elif stall.due():
                self.rt.misses += 1
                late = [agent_name(self.team, i) for i in self._live_agents() if self.pose_k[i] < k]
                late += [supervisor_name(p) for p in self._live_peers() if min(self.peer_k[p]) < k - 1]
                self.rt.log.warning("tick %d stalled, waiting for: %s", k, ", ".join(late) or "nothing?")

    async def _realtime(self, stop: asyncio.Event) -> None:
        ticker = Ticker(self.rt.sc.run.dt / self.rt.cfg.speed)
        last_k = -1
        while not stop.is_set() and not self.over:
            await ticker.wait_period(self.inbox, self.handle)
            self._check_liveliness(self.clock_t)
            if self.clock_k > last_k:
                self._step(self.clock_t, self.clock_k)
                last_k = self.clock_k
            self.rt.misses += ticker.overran()  # every period it overran


def main(cfg: NodeConfig, team: str) -> int:
    return run_role(cfg, "supervisor", team, lambda rt, z: SupervisorNode(rt, z, team))


def add_arguments(p) -> None:
    add_node_arguments(p)
    p.add_argument("--team", required=True, help="the team this supervisor leads")


def run_from_args(ns) -> int:
    return main(node_config_from_namespace(ns), ns.team)
