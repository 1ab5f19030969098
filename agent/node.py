"""The agent process: one robot's controller as a thin asyncio shell over :class:`AgentCore`.

It listens to its own state, its supervisor's guidance (which carries the
supervisor's pose and, on the ticks that have one, the agent's patch), and the
clock; for every state it publishes its pose with its command attached (one message
that the world and the supervisor both read).  Lockstep: state(k) is answered once
the guidance of tick k−1 has arrived.  Realtime: the newest state is
answered at once with whatever guidance is at hand; older pending states are
dropped (and counted).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import time
from collections import deque

import numpy as np

from agent.core import AgentCore
from supcov.messages import AgentState, SupervisorPose
from supcov.node import (NodeConfig, Out, Runtime, Stall, add_node_arguments, agent_name, node_config_from_namespace,
                         load_checkpoint, pump, run_role)
from supcov.zenoh_io import Inbox, Message, ZenohNode

# s between two turns of the loop (each waits at most node.POLL = 0.25 s) beyond which the agent itself
# was not running: stopped or starved, not waiting.
SELF_PAUSE = 2.0


# Realtime: an agent whose newest guidance is older than this (s of simulated time) brakes until
# its supervisor speaks again (it is away: killed and being restarted, or cut off).  Until then it
# holds the last guidance; its avoidance and proximity laws act either way.
GUIDANCE_TIMEOUT = 1.0


def node_inputs(core: AgentCore, keys) -> dict:
    """Key → handler of what an agent process subscribes to besides its state and the clock.

    The core's inputs less the supervisor's pose, which comes inside every guidance (see
    supervisor.node) rather than on its own key: one message a tick fewer to receive and decode.
    """
    return {key: h for key, h in core.inputs(keys).items() if key != keys.supervisor_pose(core.team)}


class AgentNode:
    def __init__(self, rt: Runtime, z: ZenohNode, team: str, agent: int, guidance_timeout: float = GUIDANCE_TIMEOUT):
        self.rt, keys = rt, rt.keys
        if team not in {t.name for t in rt.sc.teams} or not 0 <= agent < rt.sc.team(team).size:
            raise SystemExit(f"supcov agent: no agent {team}/{agent} in scenario {rt.sc.name!r}")
        self.core = AgentCore(rt.sc, team, agent, rt.cfg.strategy, rt.grid, rt.phi)
        self.inbox = Inbox()
        self.handlers = node_inputs(self.core, keys)
        for key in (*self.handlers, keys.state(team, agent), keys.clock()):
            z.subscribe(key, self.inbox.on_sample)
        # Wake-ups (see Bridge): only a state makes the agent step, so the clock (it comes just before the
        # state) never wakes it, and the supervisor's messages wake it only while a state waits for them.
        # The final clock and a lost agent's clocks are still taken within a poll (node.POLL).
        self._quiet_waiting = frozenset({keys.clock()})
        self._quiet_idle = frozenset({keys.clock(), *self.handlers})
        # The command rides on the pose (wire schema 3): one put a tick, and one delivery fewer for the router
        # and the recorder.
        self.pose_out = Out(z, keys.pose(team, agent))
        self.pending: AgentState | None = None
        self._partial_since: float | None = None
        self._resumed_at: int | None = None  # tick it resumed at after missing ticks (lockstep)
        self.last_k = -1
        self.last_clock: tuple[float, int] | None = None   # (t, k) of the world's last clock, once it came
        self.heard_world: float | None = None  # monotonic time of the world's last clock or state
        self.guidance_timeout = guidance_timeout
        self.braking = False
        self.last_patch = None                 # the newest patch adopted (a checkpoint restores the field from it)
        self.z = z
        self.store = rt.state_dir()
        if self.store is not None:
            self._restore()
        z.declare_token(keys.alive(*agent_name(team, agent).split("/")))

    def handle(self, m: Message) -> None:
        got = self.rt.take(m.key, m.payload, m.t)
        if got is None:
            return
        kind, obj = got
        if kind in ("state", "clock"):
            self.heard_world = time.monotonic()
        if kind == "state":
            self.rt.watch.saw_clock(obj.k, time.monotonic())  # the world sends state(k) with clock(k)
            if obj.k <= self.last_k or (self.pending is not None and obj.k <= self.pending.k):
                self.rt.dropped += 1
                return
            if self.pending is not None:
                self.rt.dropped += 1  # realtime: a newer state supersedes an unanswered one
            self.pending = obj
        elif kind == "clock":
            self.rt.t, self.rt.k = obj.t, obj.k
            if obj.done and self.last_clock is None:
                self.last_clock = (obj.t, obj.k)
        elif kind == "guidance":
            # What rides on it first, in the order the engine hands them over: pose, patch, guidance.
            if obj.sup_p is not None:
                self.core.on_supervisor_pose(SupervisorPose(t=obj.t, k=obj.k, team=obj.team, p=np.array(obj.sup_p),
                                                            v=np.array(obj.sup_v)))
            patch, obj.patch = obj.patch, None   # the core keeps the guidance: not its 10 kB patch too
            if patch is not None and patch.k > self.core.patch_k:
                # A patch it has already (an older guidance put again to a returning agent) is left alone:
                # each patch is taken once, as in the engine.
                self._take_patch(patch)
            self.handlers[m.key](obj)
        else:
            self._take_patch(obj)

    def _take_patch(self, p) -> None:
        self.core.on_patch(p)
        if self.core.patch_k == p.k:
            self.last_patch = p

    # --- checkpoint -------------------------------------------------------------
    def _save(self) -> None:
        """After each step: what the next step depends on (the field only as the newest patch plus own history).

        The coverage law reads A only within R of the control point, always inside the newest patch's
        window (radius R + top speed × patch period + margin): the field rebuilt from that patch and
        the own segments after its epoch equals the original there, bit for bit.
        """
        c = self.core
        self.store.save(self.rt.checkpoint(
            {"pose": self.pose_out}, last_k=self.last_k, guidance=c.guidance,
            supervisor=c.supervisor, patch=self.last_patch, patch_k=c.patch_k, last=c._last,
            history=list(c._history), t=self.rt.t, k=self.rt.k))

    def _restore(self) -> None:
        st = load_checkpoint(self.store, "agent")
        if st is None:
            return
        c = self.core
        c.guidance, c.supervisor, c._last = st["guidance"], st["supervisor"], st["last"]
        c._history = deque(st["history"])
        if st["patch"] is not None:
            c.patch_k = -1
            c.on_patch(st["patch"])   # the patch, then own sensing after its epoch, in the original order
            self.last_patch = st["patch"]
        c.patch_k = st["patch_k"]
        self.last_k, self.rt.t, self.rt.k = st["last_k"], st["t"], st["k"]
        self.rt.restore_checkpoint(st, {"pose": self.pose_out}.__getitem__)
        self.rt.resume_watch(max(self.last_k, st["k"]), st["wall"])
        self.rt.log.warning("resumed from the checkpoint after tick %d", self.last_k)

    def ready(self) -> bool:
        """Lockstep: guidance of tick k−1 plus the patch and supervisor pose it goes with.

        They travel on different keys, which Zenoh does not order among themselves.
        """
        if self.pending is None:
            return False
        if self.rt.cfg.mode == "realtime":
            return True
        g, core = self.core.guidance, self.core
        if 0 <= self.last_k < self.pending.k - 1:
            # Ticks went by without this agent (it was declared lost while stopped or starved,
            # and re-admitted): the supervisor made no guidance for it over those ticks, nor
            # for the ticks before it re-admitted the agent. Step with what it has until a
            # guidance of the resumed ticks arrives, rather than wait for one that never comes.
            self.rt.log.warning("resuming at tick %d after missing ticks %d..%d", self.pending.k, self.last_k + 1,
                                self.pending.k - 1)
            self._resumed_at = self.pending.k
        if self._resumed_at is not None:
            if g.k < self._resumed_at - 1:
                self._partial_since = None
                return True
            self._resumed_at = None  # the supervisor guides it again: back to the lockstep rule
        if g.k < self.pending.k - 1:
            self._partial_since = None
            return False
        if core.patch_k >= g.patch_k and core.supervisor is not None and core.supervisor.k >= g.k:
            self._partial_since = None
            return True
        # The guidance is here but its patch or the supervisor's pose is not. Zenoh orders each key
        # on its own, so this is usually a matter of microseconds; should one ever be lost, step
        # without it after the stall warning rather than hold the whole run.
        now = time.monotonic()
        self._partial_since = self._partial_since or now
        if now - self._partial_since < self.rt.cfg.stall_warning:
            return False
        self.rt.misses += 1
        self.rt.log.warning("tick %d: guidance of tick %d arrived without its patch %d or supervisor pose; "
                            "stepping without them", self.pending.k, g.k, g.patch_k)
        self._partial_since = None
        return True

    def _brake_if_stale(self, st: AgentState, cmd):
        """Realtime: hold the last guidance, but stop once it is older than the guidance timeout."""
        age = st.t - self.core.guidance.t
        stale = not age <= self.guidance_timeout  # also before the first guidance (t = −inf)
        if stale != self.braking:
            self.braking = stale
            if stale and math.isfinite(age):
                self.rt.log.warning("t=%.2f s: no guidance for %.2f s: braking until the supervisor is back",
                                    st.t, age)
            elif not stale:
                self.rt.log.info("t=%.2f s: guidance again: moving", st.t)
        return dataclasses.replace(cmd, v=0.0, omega=0.0) if stale else cmd

    def world_silent(self, since: float) -> str | None:
        """Why to give up on a world that says nothing, or None.

        An agent on another host whose link failed may miss the world's last clock, and the
        world may be gone: without a bound it would wait forever.  Before the first word the
        world may be waiting for the others up to --startup-timeout from its own start, which
        can come later than this agent's; afterwards a tick can take up to --lost-timeout while
        the world waits for a silent agent.  Twice either is a bound no live run reaches.
        """
        cfg = self.rt.cfg
        if self.heard_world is None:
            limit, what = 2 * cfg.startup_timeout, "2 × --startup-timeout"
            quiet = time.monotonic() - since
        else:
            limit, what = 2 * cfg.lost_timeout, "2 × --lost-timeout"
            quiet = time.monotonic() - self.heard_world
        if quiet <= limit:
            return None
        return f"no clock or state from the world for {quiet:.0f} s ({what}); giving up"

    async def run(self, stop: asyncio.Event) -> int:
        cfg = self.rt.cfg
        stall = Stall(cfg.stall_warning)
        started = time.monotonic()
        if self.store is not None and self.last_k >= 0:
            self.z.republish()  # the outputs of the restored tick, in case the originals never left
            self.rt.resumed_at(self.last_k + 1)
        last_turn = started
        while not stop.is_set() and self.last_clock is None:
            self.inbox.set_quiet(self._quiet_idle if self.pending is None else self._quiet_waiting)
            await pump(self.inbox, self.handle)
            now = time.monotonic()
            if now - last_turn > SELF_PAUSE:
                # This process itself did not run meanwhile (SIGSTOP, starved): that silence is not the
                # world's. Give the world a fresh window to reach it (its link may be coming back).
                started += now - last_turn
                if self.heard_world is not None:
                    self.heard_world = now
                self.rt.log.warning("this process did not run for %.1f s; waiting for the world again", now - last_turn)
            last_turn = now
            if (why := self.world_silent(started)) is not None:
                self.rt.log.error(why)
                return 3
            if self.ready():
                st, self.pending = self.pending, None
                pose, cmd = self.core.step(st)
                if cfg.mode == "realtime":
                    cmd = self._brake_if_stale(st, cmd)
                self.last_k = st.k
                pose.cmd = cmd
                if self.store is None:
                    self.pose_out.send(pose)
                else:
                    # Checkpoint first, then put: a restored agent puts it again (same sequence number).
                    self.pose_out.replay(pose)
                    self.rt.t, self.rt.k = st.t, st.k
                    self._save()
                    self.pose_out.pub.put(self.pose_out.pub.last)
                self.rt.t, self.rt.k = st.t, st.k
                stall.progress()
            elif self.pending is None:
                stall.progress()  # not waiting for anything: the count starts with a state
            elif stall.due():
                self.rt.misses += 1
                self.rt.log.warning("tick %d: still no guidance for tick %d from the supervisor",
                                    self.pending.k, self.pending.k - 1)
        if self.last_clock is not None:
            # The final report names the world's last clock (not the tick of a state stepped after it):
            # the supervisor takes this agent's departure for the end of the run once it has handled
            # that clock too, however far behind it is (supcov.node.Alive).
            self.rt.t, self.rt.k = self.last_clock
        if self.store is not None:
            self.rt.log.info("checkpoints: %s", self.store.cost(self.last_k + 1))
        return 0


def main(cfg: NodeConfig, team: str, agent: int, guidance_timeout: float = GUIDANCE_TIMEOUT) -> int:
    return run_role(cfg, "agent", f"{team}/{agent}", lambda rt, z: AgentNode(rt, z, team, agent, guidance_timeout))


def add_arguments(p) -> None:
    add_node_arguments(p)
    p.add_argument("--team", required=True, help="the agent's team name")
    p.add_argument("--agent", type=int, required=True, help="the agent's index within its team (0-based)")
    p.add_argument("--guidance-timeout", type=float, default=GUIDANCE_TIMEOUT,
                   help="realtime: brake (v = ω = 0) while the newest guidance is older than this many s of "
                   f"simulated time, e.g. while the supervisor restarts (default {GUIDANCE_TIMEOUT:g})")


def run_from_args(ns) -> int:
    if not (ns.guidance_timeout > 0 and math.isfinite(ns.guidance_timeout)):
        raise SystemExit(f"supcov agent: --guidance-timeout must be a positive number, got {ns.guidance_timeout}")
    return main(node_config_from_namespace(ns), ns.team, ns.agent, ns.guidance_timeout)
