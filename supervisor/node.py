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
import dataclasses
import math
import time
from collections import deque

from supcov import wire
from supcov.messages import Guidance, Patch, SupervisorPose
from supcov.node import (Alive, NodeConfig, Out, Runtime, Stall, Ticker, add_node_arguments, agent_name,
                         node_config_from_namespace, load_checkpoint, pump, run_role, supervisor_name)
from supcov.plausible import BEHIND_TICKS, IncrementGate, MotionGate, max_control_point_speed
from supcov.scenario import Scenario, initial_poses
from supcov.unicycle import control_point
from supcov.zenoh_io import Inbox, Message, ZenohIOError, ZenohNode
from supervisor.core import SupervisorCore


def motion_gate(sc: Scenario, seed: int, team: str) -> MotionGate:
    """The pose-speed gate of ``team``'s agents, starting from their initial control points."""
    cps = control_point(initial_poses(sc, seed), sc.robot.look_ahead)
    start = {i: tuple(cps[n]) for n, (tm, i) in enumerate(sc.agent_ids()) if tm == team}
    rb = sc.robot
    return MotionGate(start, max_control_point_speed(rb.v_max, rb.omega_max, rb.look_ahead), sc.run.dt)


def increment_gate(sc: Scenario, grid) -> IncrementGate:
    """The gate on the peers' coverage increments: no more sensing than their agents can have done."""
    return IncrementGate({t.name: t.size for t in sc.teams}, sc.sensor.M, sc.sensor.R, grid.h, grid.shape, sc.run.dt)


class PeerTicks:
    """Which ticks of one peer's increments (or claims) arrived; ``mark`` is the newest with none missing before it.

    A lockstep step k needs every increment up to k − 1, and after a restart they may come out of
    order (a peer republishes its last few): a tick seen twice is refused, so nothing is merged twice.
    """

    def __init__(self):
        self.mark = -1
        self.ahead: set[int] = set()

    def has(self, k: int) -> bool:
        return k <= self.mark or k in self.ahead

    def add(self, k: int) -> bool:
        if self.has(k):
            return False
        self.ahead.add(k)
        while self.mark + 1 in self.ahead:
            self.mark += 1
            self.ahead.discard(self.mark)
        return True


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
        if rt.cfg.mode == "lockstep":
            # A lockstep step waits for poses and peers' messages, not for the clock: the clock never wakes
            # it (see Bridge); the final one is taken within a poll (node.POLL).
            self.inbox.set_quiet(frozenset({keys.clock()}))
        self.out: dict[str, Out] = {}
        self.z = z
        lockstep = rt.cfg.mode == "lockstep"
        self.alive = Alive(z, keys, [agent_name(team, i) for i in range(self.core.n)]
                           + [supervisor_name(p) for p in self.peers],
                           lost_timeout=rt.cfg.lost_timeout if lockstep else 0.0, closed_grace=rt.cfg.rejoin_grace,
                           judge=rt.heartbeat)
        self.pose_k = {i: -1 for i in range(self.core.n)}    # newest pose tick per agent
        # Per peer: the ticks of its increments and claims that arrived (contiguous marks, see PeerTicks).
        self.peer_k = {p: {"coverage": PeerTicks(), "claims": PeerTicks()} for p in self.peers}
        self.recent: dict[str, deque[bytes]] = {}   # own coverage/claims payloads, republished to a returning peer
        self.clock_t, self.clock_k, self.over = 0.0, 0, False
        self._told_leaving = False
        self.motion = motion_gate(sc, rt.seed, team)
        self.increments = increment_gate(sc, rt.grid)
        self.k = 0                 # lockstep: the next tick to step
        self._exchange_keys = {keys.coverage(team), keys.claims(team)}
        self.store = rt.state_dir()
        self._replaying = False
        self._since_snapshot = 0
        self._pose: SupervisorPose | None = None   # the pose of the tick being published
        self._held: dict[int, Patch] = {}           # patches of the tick being published, until their guidance
        # Per agent, (tick, payload) of the newest guidance that carried a patch, and the patch tick its
        # newest guidance names (patch_k).
        self.patch_payloads: dict[int, tuple[int, bytes]] = {}
        self.named_patch: dict[int, int] = {}
        z.declare_token(keys.alive(*supervisor_name(team).split("/")))

    def _out(self, key: str) -> Out:
        out = self.out.get(key)
        if out is None:
            out = self.out[key] = Out(self.z, key)
        return out

    # --- one message per agent and tick: the pose and the patch ride on the guidance ------------------
    # The core hands its outputs over in one fixed order (pose, patches, guidance, ...): the pose and each
    # agent's patch are held and attached to that agent's guidance of the same tick, so an agent receives
    # one message from its supervisor a tick instead of three.  The pose still goes out on its own key
    # (the recorder and the view read it there); a patch that finds no guidance goes out on its own key.
    def _publish(self, out) -> None:
        self._held.clear()
        out.publish(self._send, self.rt.keys)
        for agent, p in sorted(self._held.items()):
            self._put(self.rt.keys.patch(self.team, agent), p)
        self._held.clear()

    def _send(self, key: str, msg) -> None:
        if isinstance(msg, SupervisorPose):
            self._pose = msg
        elif isinstance(msg, Patch):
            self._held[msg.agent] = msg
            return
        elif isinstance(msg, Guidance):
            pose, patch = self._pose, self._held.pop(msg.agent, None)
            if patch is not None and patch.k != msg.k:
                self._put(self.rt.keys.patch(self.team, patch.agent), patch)
                patch = None
            if pose is not None and pose.k == msg.k:
                msg = dataclasses.replace(msg, sup_p=(pose.p[0], pose.p[1]), sup_v=(pose.v[0], pose.v[1]), patch=patch)
            elif patch is not None:
                msg = dataclasses.replace(msg, patch=patch)
            self._put(key, msg)
            self.named_patch[msg.agent] = msg.patch_k
            if patch is not None:
                # Put again first when the agent comes back (see _republish): a later guidance without a
                # patch would not bring it this one.
                self.patch_payloads[msg.agent] = (msg.k, self.out[key].pub.last)
            return
        self._put(key, msg)

    def _republish(self) -> None:
        """Every latest output again, and first each agent's newest patch-carrying guidance if it is older,
        while the newest guidance still names its patch (an agent in lockstep waits for that patch).

        Not once it is too old to be believed (plausible.BEHIND_TICKS: receivers would refuse and count it);
        an agent that has the patch already takes the older guidance as stale and leaves its patch alone."""
        keys = self.rt.keys
        for agent, (k, payload) in sorted(self.patch_payloads.items()):
            out = self.out.get(keys.guidance(self.team, agent))
            if self.named_patch.get(agent) != k or self.k - k > BEHIND_TICKS // 2:
                continue
            if out is not None and out.pub.last != payload:
                newest = out.pub.last
                try:
                    out.pub.put(payload)
                except ZenohIOError as e:
                    self.rt.log.warning("republishing a patch on %s failed: %s", out.pub.key, e)
                out.pub.last = newest   # the newest guidance stays the one to republish
        self.z.republish()

    def _put(self, key: str, msg) -> None:
        out = self._out(key)
        if self._replaying:
            out.replay(msg)  # re-deriving the outputs of a journalled step: nothing is put
        else:
            out.send(msg)
        if key in self._exchange_keys:
            self.recent.setdefault(key, deque(maxlen=self.RECENT)).append(out.pub.last)

    RECENT = 4  # own increments and claims kept for a peer that comes back (it needs those after its checkpoint)

    def _republish_exchange(self) -> None:
        """Put the last few increments and claims again, oldest first: a restarted peer may have lost some
        that were in flight when it died (its journal has only those it had handled)."""
        for key, payloads in self.recent.items():
            for payload in payloads:
                self.out[key].pub.put(payload)  # ends with the newest, which stays the one to republish

    def handle(self, m: Message) -> None:
        got = self.rt.take(m.key, m.payload, m.t)
        if got is None:
            return
        kind, obj = got
        if self._accept(m.key, kind, obj):
            self._journal("in", m.key, m.payload)

    # --- durable state: checkpoint + journal --------------------------------------
    # The supervisor's state is a function of the inputs it accepted and the ticks it stepped at:
    # the core integrates poses in agent order and merges increments sorted by (t, team), so
    # replaying the journalled inputs and steps after a checkpoint rebuilds it bit for bit.
    SNAPSHOT_TICKS = 200       # ticks between full checkpoints (the journal covers those in between)
    SNAPSHOT_BYTES = 8 << 20   # or sooner, once the journal holds this many bytes

    def _snapshot(self) -> None:
        self._since_snapshot = 0
        self.store.save_with_journal(self.rt.checkpoint(
            self.out, core=self.core, pose_k=self.pose_k, peer_k=self.peer_k, clock=(self.clock_t, self.clock_k),
            over=self.over, motion=self.motion, increments=self.increments, k=self.k, t=self.rt.t,
            recent={key: list(d) for key, d in self.recent.items()}, patch_payloads=dict(self.patch_payloads),
            named_patch=dict(self.named_patch)))

    def _restore(self) -> bool:
        st = load_checkpoint(self.store, "supervisor")
        if st is None:
            return False
        t0 = time.perf_counter()
        self.core, self.pose_k, self.peer_k = st["core"], st["pose_k"], st["peer_k"]
        self.handlers = self.core.inputs(self.rt.keys)
        (self.clock_t, self.clock_k), self.over, self.motion = st["clock"], st["over"], st["motion"]
        self.increments = st.get("increments") or increment_gate(self.rt.sc, self.rt.grid)
        self.k, self.rt.t = st["k"], st["t"]
        self._wall = st["wall"]
        self.recent = {key: deque(d, maxlen=self.RECENT) for key, d in st["recent"].items()}
        self.patch_payloads, self.named_patch = dict(st["patch_payloads"]), dict(st["named_patch"])
        self.rt.restore_checkpoint(st, self._out)
        n_in = n_steps = 0
        self._replaying = True
        try:
            for rec in self.store.records(st["journal_gen"]):
                if rec[0] == "in":
                    kind, obj, _ = wire.decode_sample(self.rt.keys, rec[1], rec[2], self.rt.ctx)
                    self._accept(rec[1], kind, obj)
                    n_in += 1
                elif rec[0] == "step":
                    self._wall = rec[3]
                    self._step(rec[1], rec[2])
                    self.k = rec[2] + 1
                    n_steps += 1
                elif rec[0] == "lost":
                    self.core.mark_lost(rec[1], rec[2])
                elif rec[0] == "readmit":
                    self.core.readmit(rec[1], rec[2])
        finally:
            self._replaying = False
        self.rt.k = self.k - 1
        self.rt.resume_watch(max(self.clock_k, self.k - 1), self._wall)
        self.store.journal_open(st["journal_gen"])
        self.rt.log.warning("resumed from the checkpoint of tick %d and %d journalled inputs and %d steps after it "
                            "(%.1f ms): next tick %d", st["k"], n_in, n_steps, 1e3 * (time.perf_counter() - t0),
                            self.k)
        return True

    def _journal(self, *record) -> None:
        if self.store is not None and not self._replaying:
            self.store.append(record)

    def _accept(self, key: str, kind: str, obj) -> bool:
        """Take a decoded, plausible message into the state; False if it changes nothing (dropped)."""
        if kind == "clock":
            self.clock_t, self.clock_k = max(self.clock_t, obj.t), max(self.clock_k, obj.k)
            self.over = self.over or obj.done
            return True
        if kind == "pose":
            if obj.k <= self.pose_k[obj.agent]:
                self.rt.dropped += 1
                return False
            # A pose further from the last one than the robot can drive is refused (a forged
            # pose jumping across the domain would otherwise "cover" everything it passes).
            why = self.motion.judge(obj.agent, obj.k, (obj.p[0], obj.p[1]))
            if why is not None:
                self.rt.refuse(key, why)
                return False
            self.motion.accept(obj.agent, obj.k, (obj.p[0], obj.p[1]))
            self.pose_k[obj.agent] = obj.k
            obj.cmd = None  # the world's part of the message: the core gets the pose as the engine hands it over
        elif kind in ("coverage", "claims"):
            ticks = self.peer_k[obj.team][kind]
            if ticks.has(obj.k):
                self.rt.dropped += 1  # one already merged (a peer's repeat): merging it twice would count it twice
                return False
            if kind == "coverage":
                # More sensing than the peer's agents can have done (a rogue peer, or a forgery on its
                # key) is refused before its tick counts as arrived, so the genuine one is still merged.
                why = self.increments.judge(obj.team, obj.k, obj.t, obj.windows)
                if why is not None:
                    self.rt.refuse(key, why)
                    return False
                self.increments.accept(obj.team, obj.windows)
            ticks.add(obj.k)
        self.handlers[key](obj)
        return True

    def _check_liveliness(self, t: float) -> None:
        gone = self.alive.update(self.clock_k)
        if self.over:
            if self.alive.leaving and not self._told_leaving:
                # Seen gone before this node had handled the last clock (it was behind): no loss (Alive).
                self._told_leaving = True
                self.rt.log.info("%d processes left on the last clock before this node had handled it: %s",
                                 len(self.alive.leaving), " ".join(sorted(self.alive.leaving)))
            return  # after the last clock, processes leave by design: that is not a loss
        for name in gone:
            for i in range(self.core.n):
                if name == agent_name(self.team, i):
                    self._journal("lost", i, t)
                    self.core.mark_lost(i, t)
                    self.rt.log.warning("agent %s/%d is gone at t=%.2f s: target released, replanning",
                                        self.team, i, t)
        returned = self.alive.take_returned()
        for name in returned:
            for i in range(self.core.n):
                if name == agent_name(self.team, i) and self.core.tracks[i].lost:
                    self._journal("readmit", i, t)
                    self.core.readmit(i, t)
                    self.rt.log.warning("agent %s/%d is back at t=%.2f s: re-admitted in coverage mode",
                                        self.team, i, t)
        if returned:
            # What it (or a peer) missed while away: every latest output again (receivers drop exact repeats).
            self._republish()
            if any(n.startswith("supervisor/") for n in returned):
                self._republish_exchange()

    def _live_agents(self) -> list[int]:
        return [i for i, tr in enumerate(self.core.tracks) if not tr.lost]

    def _peer_mark(self, p: str) -> int:
        return min(t.mark for t in self.peer_k[p].values())

    def _live_peers(self) -> list[str]:
        # A peer killed and being restarted (absent, within --rejoin-grace) is still waited for.
        return [p for p in self.peers if self.alive.waited_for(supervisor_name(p))]

    def _ready(self, k: int) -> bool:
        agents = all(self.pose_k[i] >= k for i in self._live_agents())
        peers = all(self._peer_mark(p) >= k - 1 for p in self._live_peers()) if k > 0 else True
        return agents and peers

    async def run(self, stop: asyncio.Event) -> int:
        cfg = self.rt.cfg
        names = {agent_name(self.team, i) for i in range(self.core.n)} | {supervisor_name(p) for p in self.peers}
        if cfg.expect_recorder:
            names.add("recorder")
        if self.store is not None and self._restore():
            # Whoever is not back within a few seconds is judged as silent from now on.
            await self.alive.wait_for(names - {"recorder"}, min(5.0, cfg.startup_timeout), stop)
            self.alive.expect(names - {"recorder"})
            for i, tr in enumerate(self.core.tracks):
                if tr.lost and agent_name(self.team, i) in self.alive.present:
                    self._journal("readmit", i, self.clock_t)
                    self.core.readmit(i, self.clock_t)
            self._republish()  # the restored tick's outputs (receivers drop those they already have)
            self.rt.resumed_at(self.k)
        else:
            if not await self.alive.wait_for(names, cfg.startup_timeout, stop):
                return 0 if stop.is_set() else 3
            self._publish(self.core.initial())
            if self.store is not None:
                self._snapshot()
        if cfg.mode == "lockstep":
            await self._lockstep(stop)
        else:
            await self._realtime(stop)
        if self.over:
            # The final report names the world's last clock: a peer judging this process's departure
            # waits until it has handled that clock too (Alive).
            self.rt.t, self.rt.k = self.clock_t, self.clock_k
        if self.store is not None:
            self.rt.log.info("checkpoints: %s", self.store.cost(self.k))
        return 0

    def _step(self, t: float, k: int) -> None:
        self.rt.t, self.rt.k = t, k
        self._journal("step", t, k, time.time())  # before the outputs leave: a restore re-derives them
        out = self.core.step(t, k)
        if not self._replaying:
            for e in out.events:
                self.rt.log.info("%s", e)
        self._publish(out)
        if self.store is not None and not self._replaying:
            self._since_snapshot += 1
            if self._since_snapshot >= self.SNAPSHOT_TICKS or self.store.journal_bytes > self.SNAPSHOT_BYTES:
                self.k = k + 1
                self._snapshot()

    async def _lockstep(self, stop: asyncio.Event) -> None:
        dt = self.rt.sc.run.dt
        stall = Stall(self.rt.cfg.stall_warning)
        while not stop.is_set() and not self.over:
            k = self.k
            # Woken once what is still missing has arrived (at least a pose per late agent, a message per
            # late peer), not once per message (see Bridge).
            self.inbox.wake_at = max(1, self._missing_count(k))
            await pump(self.inbox, self.handle)
            self._check_liveliness(k * dt)
            if self._ready(k):
                self._step(k * dt, k)
                self.k = k = k + 1
                stall.progress()
            elif stall.due():
                self.rt.misses += 1
                late = [agent_name(self.team, i) for i in self._live_agents() if self.pose_k[i] < k]
                late += [supervisor_name(p) for p in self._live_peers() if self._peer_mark(p) < k - 1]
                self.rt.log.warning("tick %d stalled, waiting for: %s", k, ", ".join(late) or "nothing?")

    def _missing_count(self, k: int) -> int:
        agents = sum(1 for i in self._live_agents() if self.pose_k[i] < k)
        peers = sum(1 for p in self._live_peers() if self._peer_mark(p) < k - 1) if k > 0 else 0
        return agents + peers

    async def _realtime(self, stop: asyncio.Event) -> None:
        ticker = Ticker(self.rt.sc.run.dt / self.rt.cfg.speed)
        # It steps at the end of each period with whatever came: one wake-up per period.
        self.inbox.wake_at = math.inf
        last_k = self.k - 1
        while not stop.is_set() and not self.over:
            await ticker.wait_period(self.inbox, self.handle)
            self._check_liveliness(self.clock_t)
            if self.clock_k > last_k:
                self._step(self.clock_t, self.clock_k)
                last_k = self.clock_k
                self.k = last_k + 1
            self.rt.misses += ticker.overran()  # every period it overran


def main(cfg: NodeConfig, team: str) -> int:
    return run_role(cfg, "supervisor", team, lambda rt, z: SupervisorNode(rt, z, team))


def add_arguments(p) -> None:
    add_node_arguments(p)
    p.add_argument("--team", required=True, help="the team this supervisor leads")


def run_from_args(ns) -> int:
    return main(node_config_from_namespace(ns), ns.team)
