"""The world process: the clock master in lockstep, the wall-clock simulator in realtime.

Lockstep tick k (architecture §3): publish clock(k) and every agent's state(k); wait
for the command of tick k from every live agent (it rides on the agent's pose(k)) and
status(k) — the acknowledgement — from every supervisor; integrate to k+1.  Realtime: every dt/speed wall seconds, publish and
integrate with the latest command of each agent (zero-order hold).  Either way
the run ends when every supervisor reports done or t_max is reached, with a last
clock message carrying ``done``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import pickle
import time

from supcov import wire
from supcov.messages import AgentCmd, Clock, Status
from supcov.node import (Alive, NodeConfig, Out, Runtime, Stall, Ticker, add_node_arguments, agent_name,
                         node_config_from_namespace, load_checkpoint, pump, run_role, supervisor_name)
from supcov.scenario import initial_poses
from supcov.plausible import time_matches_tick
from supcov.unicycle import control_point
from supcov.zenoh_io import Inbox, Message, ZenohNode
from world.core import WorldCore
from world.donegate import DoneGate


class WorldNode:
    def __init__(self, rt: Runtime, z: ZenohNode):
        self.rt, sc, keys = rt, rt.sc, rt.keys
        self.core = WorldCore(sc, initial_poses(sc, rt.seed))
        self.inbox = Inbox()
        # Exact keys, never wildcards: a per-key ACL (supcov.security.acl) can only grant these.
        # Each agent's pose carries its command (wire schema 3): the world reads the pose key.
        for aid in self.core.ids:
            z.subscribe(keys.pose(*aid), self.inbox.on_sample)
        for t in sc.teams:
            z.subscribe(keys.status(t.name), self.inbox.on_sample)
        z.subscribe(keys.clock(), self.inbox.on_sample)   # its own key: to notice clocks it did not send
        # Its own clock comes back every tick and needs no wake-up (see Bridge): a foreign one is judged
        # with the next messages.
        self.inbox.set_quiet(frozenset({keys.clock()}))
        self.clock_out = Out(z, keys.clock())
        self.state_out = {aid: Out(z, keys.state(*aid)) for aid in self.core.ids}
        self.z = z
        lockstep = rt.cfg.mode == "lockstep"
        self.alive = Alive(z, keys, set(rt.alive_names()) - {"world"},
                           lost_timeout=rt.cfg.lost_timeout if lockstep else 0.0,
                           closed_grace=rt.cfg.rejoin_grace, judge=rt.heartbeat)
        self.store = rt.state_dir()
        # The world is the clock: a status may acknowledge only a tick it has published.
        rt.watch.ahead, rt.watch.rate = 0, 0.0
        self.status: dict[str, Status] = {}
        self.sent_clocks: set[tuple[int, bool]] = set()   # (tick, done) of every clock this world published
        self.foreign_clocks = 0
        self.teams = [t.name for t in sc.teams]
        self.limit = int(round(sc.run.t_max / sc.run.dt))
        self._silent_since: dict[tuple[str, int], float] = {}
        self.misses_by = {aid: 0 for aid in self.core.ids}    # realtime: periods without this agent's command
        # A team's done against its robots' real paths; lockstep supervisors integrate exactly its segments.
        self.gate = DoneGate(sc, rt.grid, rt.phi, **({"slack": 0.0} if rt.cfg.mode == "lockstep" else {}))
        self.done_refused: dict[str, int] = {}
        self._gate_blob: tuple[int, int] = (0, 0)   # (number, CRC-32) of the gate's histogram copy on disk
        z.declare_token(keys.alive("world"))

    # --- inputs ---------------------------------------------------------------
    def handle(self, m: Message) -> None:
        got = self.rt.decode(m.key, m.payload)
        if got is None:
            return
        kind, obj = got
        if kind == "clock":
            self._on_clock(m.key, obj)
        elif kind == "pose":
            if obj.cmd is None:
                # Only from the agent's own key (the codec checks the ids), but without the command the
                # world needs: the agent never sends one, so it is refused, not waited on.
                self.rt.refuse(m.key, f"a pose of tick {obj.k} without its command")
                return
            self._on_cmd(m.key, obj.cmd)
        elif kind == "status":
            # Only from the team's own key (the codec checks the payload's team against it) and only
            # for a tick this world has published: a forged k = 2^53 cannot release the barrier.
            if not self.rt.plausible(m.key, kind, obj):
                return
            if obj.done:
                obj = self._gate_done(m.key, obj)
            if obj.team not in self.status or obj.k >= self.status[obj.team].k:
                self.status[obj.team] = obj

    def _gate_done(self, key: str, st: Status) -> Status:
        """``st``, or ``st`` without its done if the robots' own paths rule it out (world/donegate.py)."""
        why = self.gate.judge(st.team)
        if why is None:
            return st
        n = self.done_refused[st.team] = self.done_refused.get(st.team, 0) + 1
        self.rt.refuse(key, f"team {st.team}'s done at tick {st.k}: {why}")
        if n == 1:
            self.rt.log.error("refusing team %s's done at t=%.2f s: %s; the run goes on", st.team, st.t, why)
        return dataclasses.replace(st, done=False)   # still the tick's acknowledgement

    def _on_cmd(self, key: str, cmd: AgentCmd) -> None:
        if not time_matches_tick(cmd.t, cmd.k, self.core.dt):
            self.rt.refuse(key, f"t={cmd.t!r} s is not the time of tick {cmd.k}")
            return
        why = self.core.take(cmd, late=self.rt.cfg.mode == "realtime")
        if why == "for a tick not yet published":
            self.rt.refuse(key, f"command for tick {cmd.k}, but the world is at tick {self.core.k}")
        elif why is not None:
            self.rt.dropped += 1  # stale, duplicate, or from a lost agent

    def _on_clock(self, key: str, clock: Clock) -> None:
        """A clock this world did not send is a forgery: counted and logged (the others cannot tell)."""
        if (clock.k, clock.done) in self.sent_clocks and clock.t == clock.k * self.core.dt \
                and clock.dt == self.core.dt:
            return  # its own (or an exact copy of it, which says nothing new)
        self.foreign_clocks += 1
        self.rt.refuse(key, f"a clock this world did not send (tick {clock.k}, done={clock.done}): someone "
                       "else publishes on the clock key")
        if self.foreign_clocks == 1:
            self.rt.log.error("foreign clock on %s (tick %d, done=%s): on an insecure bus the other processes "
                              "cannot tell it from this world's; see docs/hostile-bus.md", key, clock.k, clock.done)

    def _cmd_k(self, aid) -> int:
        return self.core.cmd_k[self.core.index[aid]]

    # --- checkpoint -------------------------------------------------------------
    def _save(self) -> None:
        """The whole world state at the start of tick k, before anything of tick k is published."""
        c = self.core
        gen, snap = self.gate.snapshot()
        if gen != self._gate_blob[0]:
            # The gate's histogram copy changes every 200 ticks (up to MBs): a side file of its own, not in
            # every tick's checkpoint.  The two checkpoint slots name this copy or the one before: older go.
            data = pickle.dumps(snap, protocol=pickle.HIGHEST_PROTOCOL)
            self._gate_blob = (gen, self.store.put_blob(f"gate.{gen}", data))
            self.store.drop_blob(f"gate.{gen - 2}")
        self.store.save(self.rt.checkpoint(
            self._outs(), k=c.k, state=c.state.copy(), cmd=c.cmd.copy(), cmd_k=list(c.cmd_k), lost=c.lost.copy(),
            braked=c.braked, status=dict(self.status), misses_by=dict(self.misses_by),
            gate={**self.gate.state(), "snap_crc": self._gate_blob[1]}, done_refused=dict(self.done_refused)))

    def _outs(self) -> dict:
        return {"clock": self.clock_out, **self.state_out}

    def _restore(self) -> bool:
        st = load_checkpoint(self.store, "world")
        if st is None:
            return False
        c = self.core
        c.k, c.state, c.cmd, c.cmd_k = st["k"], st["state"], st["cmd"], st["cmd_k"]
        c.lost, c.braked = st["lost"], st["braked"]
        self.status, self.misses_by = st["status"], st["misses_by"]
        self.rt.restore_checkpoint(st, self._outs().__getitem__)
        self.sent_clocks = {(j, False) for j in range(c.k)}
        self.rt.resume_watch(c.k, st["wall"])
        # The gate's bound of ticks 0 … k−1 (world/donegate.py): without it (a checkpoint of an older world) the
        # gate cannot refute a done, and says so.
        gst = st.get("gate")
        snap = None
        if isinstance(gst, dict) and gst.get("snap_gen"):
            data = self.store.get_blob(f"gate.{gst['snap_gen']}", gst.get("snap_crc", -1))
            snap = None if data is None else pickle.loads(data)   # its own 0700 state directory, as the checkpoint
        why = self.gate.restore(gst, snap)
        if why is None:
            self._gate_blob = (gst["snap_gen"], gst.get("snap_crc", 0))
        self.done_refused = dict(st.get("done_refused", {}))
        if why is not None and c.k:
            self.rt.log.warning("%s: the done gate never saw ticks 0 … %d and takes every done from now on",
                                why, c.k - 1)
        self.rt.t, self.rt.k = c.t, c.k
        return True

    def _check_liveliness(self) -> None:
        names = {agent_name(*aid): aid for aid in self.core.ids}
        for name in self.alive.update():
            aid = names.get(name)
            if aid is not None and not self.core.lost[self.core.index[aid]]:
                self.core.mark_lost(*aid)
                self.rt.log.warning("agent %s/%d is gone at t=%.2f s; its robot stops", *aid, self.core.t)
            if name.startswith("supervisor/"):
                self.rt.log.error("%s is gone at t=%.2f s", name, self.core.t)
        for name in self.alive.take_returned():
            aid = names.get(name)
            if aid is None:
                # A supervisor (or the recorder) caught up: repeat the clock it may have missed.
                self.z.republish([self.rt.keys.clock()])
                continue
            n = self.core.index[aid]
            if self.core.lost[n]:
                # Re-admitted: its robot takes commands again from this tick on.
                self.core.lost[n] = False
                self.rt.log.warning("agent %s/%d is back at t=%.2f s: re-admitted", *aid, self.core.t)
            else:
                self.rt.log.info("agent %s/%d caught up at t=%.2f s", *aid, self.core.t)
            # Whatever it missed while away: this tick's clock and its state.
            self.clock_out.send(self.core.clock())
            st = next(s for s in self.core.sense() if (s.team, s.agent) == aid)
            self.state_out[aid].send(st)

    # --- run ----------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return len(self.status) == len(self.teams) and all(s.done for s in self.status.values())

    async def run(self, stop: asyncio.Event) -> int:
        cfg = self.rt.cfg
        expected = set(self.rt.alive_names()) - {"world"} | ({"recorder"} if cfg.expect_recorder else set())
        if self.store is not None and self._restore():
            # A restart: the others are mid-run and wait for this tick; they re-send what this world lost
            # (a node that makes no progress for a second puts its outputs again).
            self.rt.log.warning("resumed from the checkpoint at tick %d (t=%.2f s)", self.core.k, self.core.t)
            self.rt.resumed_at(self.core.k)
        else:
            if not await self.alive.wait_for(expected, cfg.startup_timeout, stop):
                return 0 if stop.is_set() else 3
            self.rt.log.info("all %d processes are up; starting %s run", len(expected), cfg.mode)
        runner = self._lockstep if cfg.mode == "lockstep" else self._realtime
        ended = await runner(stop)
        if ended:
            self.sent_clocks.add((self.core.k, True))
            self.clock_out.send(Clock(t=self.core.t, k=self.core.k, dt=self.core.dt, done=True))
            self.rt.log.info("run over at t=%.2f s (%s)", self.core.t,
                             "every supervisor done" if self.finished else "t_max reached")
            if self.store is not None:
                self.rt.log.info("checkpoints: %s", self.store.cost(self.core.k + 1))
            if self.done_refused:
                self.rt.log.error("refused done statuses (the robots' paths rule them out): %s",
                                  " ".join(f"{t}={n}" for t, n in self.done_refused.items()))
            if cfg.mode == "realtime":
                self.rt.log.info("deadline misses per agent: %s",
                                 " ".join(f"{t}/{a}={n}" for (t, a), n in self.misses_by.items()))
        return 0

    def _publish_tick(self) -> None:
        core = self.core
        if self.store is not None:
            self._save()
        self.rt.t, self.rt.k = core.t, core.k
        self.rt.watch.saw_clock(core.k, time.monotonic())
        self.sent_clocks.add((core.k, False))
        self.clock_out.send(core.clock())
        self.gate.observe(core.k, control_point(core.state, self.rt.sc.robot.look_ahead))
        live = [st for st in core.sense() if not core.lost[core.index[(st.team, st.agent)]]]
        outs = [self.state_out[(st.team, st.agent)] for st in live]
        # The tick's states encoded together (shared envelope bytes), put one by one in the same order.
        for out, payload in zip(outs, wire.encode_each(live, [o.seq for o in outs])):
            out.put(payload)

    def _tick_complete(self) -> bool:
        k, core = self.core.k, self.core
        agents_ok = all(self._cmd_k(aid) == k or core.lost[core.index[aid]] for aid in core.ids)
        sups_ok = all(t in self.status and self.status[t].k >= k for t in self.teams)
        return agents_ok and sups_ok

    def _missing_count(self) -> int:
        """How many messages tick k still waits for, at least: a command per live agent, a status per team."""
        k, core = self.core.k, self.core
        agents = sum(1 for aid in core.ids if self._cmd_k(aid) != k and not core.lost[core.index[aid]])
        return agents + sum(1 for t in self.teams if t not in self.status or self.status[t].k < k)

    def _missing(self) -> list[str]:
        k, core = self.core.k, self.core
        out = [f"cmd from {agent_name(*aid)}" for aid in core.ids
               if self._cmd_k(aid) != k and not core.lost[core.index[aid]]]
        out += [f"status from {supervisor_name(t)}" for t in self.teams if t not in self.status or self.status[t].k < k]
        return out

    async def _lockstep(self, stop: asyncio.Event) -> bool:
        cfg = self.rt.cfg
        while not stop.is_set():
            self._publish_tick()
            stall = Stall(cfg.stall_warning, once=True)
            while not self._tick_complete():
                if stop.is_set():
                    return False
                # Woken once the messages still missing have arrived, not once per message (see Bridge):
                # each missing command or status is one message at least.
                self.inbox.wake_at = max(1, self._missing_count())
                await pump(self.inbox, self.handle)
                self._check_liveliness()
                if stall.due():
                    self.rt.misses += 1
                    self.rt.log.warning("tick %d stalled for %.0f s, waiting for: %s", self.core.k, stall.waited,
                                        ", ".join(self._missing()))
                # Not right after this world was itself away (stopped, starved): the commands it waits for
                # may be in its socket still, and its stall counted its own time away (Alive.holding).
                if stall.waited > cfg.lost_timeout and not self.alive.holding:
                    self._declare_silent_lost()
            if self.finished or self.core.k >= self.limit:
                return True
            self.core.advance()
        return False

    def _declare_silent_lost(self) -> None:
        """Past the lost timeout a live but silent agent is declared lost rather than hanging the run."""
        for aid in self.core.ids:
            n = self.core.index[aid]
            if self._cmd_k(aid) != self.core.k and not self.core.lost[n]:
                self.core.mark_lost(*aid)
                self.alive.declare_gone(agent_name(*aid))  # a stats report from it from now on is a return
                self.rt.log.error("agent %s/%d silent for %.0f s at tick %d: declared lost", aid[0], aid[1],
                                  self.rt.cfg.lost_timeout, self.core.k)

    async def _realtime(self, stop: asyncio.Event) -> bool:
        ticker = Ticker(self.core.dt / self.rt.cfg.speed)
        # Commands are integrated at the end of the period, whenever they came: one wake-up per period.
        self.inbox.wake_at = math.inf
        while not stop.is_set():
            self._publish_tick()
            await ticker.wait_period(self.inbox, self.handle)
            self._check_liveliness()
            core = self.core
            late = [aid for aid in core.ids if self._cmd_k(aid) < core.k and not core.lost[core.index[aid]]]
            for aid in late:
                self.misses_by[aid] += 1
            self.rt.misses += len(late)  # agents whose command for this tick did not arrive in its period
            self.rt.misses += ticker.overran()  # periods the world itself overran: resynchronise
            if self.finished or core.k >= self.limit:
                return True
            core.advance()
        return False


def main(cfg: NodeConfig) -> int:
    return run_role(cfg, "world", "", WorldNode)


def add_arguments(p) -> None:
    add_node_arguments(p)


def run_from_args(ns) -> int:
    return main(node_config_from_namespace(ns))
