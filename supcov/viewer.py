"""``supcov view``: a live run (or a replay) served to Foxglove over its WebSocket protocol.

The view joins the run as one more Zenoh client that only subscribes (agents' poses,
guidance, supervisors' poses and status, the clock) and publishes nothing — no token,
no stats — so no process of the run waits for it or knows it is there.  It serves the
run with Foxglove's own SDK (``foxglove-sdk``, ``foxglove.start_server``) on
``--host``:``--port`` (127.0.0.1:8765 by default), with the channels and JSON schemas of
``supcov export`` built by the same code (:class:`supcov.analysis.foxglove.Frames`),
in the same time base (each tick stamped with the wall-clock time, ns since 1970, at
which the view had the tick's last message).

Keeping the run fast: Zenoh callbacks only append to an :class:`~supcov.zenoh_io.Inbox`;
decoding, integrating the coverage and encoding happen on the view's asyncio loop, in
its own process.  Statuses go out every tick; scenes at ``--rate`` and grids at
``--grid-rate`` per *wall* second, each for the newest complete tick only (a
superseded frame is dropped, never queued), and only while a client subscribes.  The view
starts at the first tick it receives whole (every status and live agent's pose).  The
coverage grid is what the view saw sensed since then (a view started mid-run
misses the sensing before), integrated from the poses as a supervisor does.

It runs at a lower CPU priority (``--nice``, 10 by default): on a machine the run
saturates, the run's processes go first and the view catches up when they wait.

``--linger S``: after the world's last clock, keep serving S s and exit (``supcov run
--view`` passes it); without it the view serves until Ctrl-C.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from supcov.analysis.foxglove import MESSAGE_ENCODING, SCHEMA_ENCODING, SCHEMAS, Frames, view_of_pose
from supcov.analysis.rebuild import SensingTotal
from supcov.messages import AgentPose, Clock, Guidance, Status, SupervisorPose
from supcov.node import (EXIT_NO_ROUTER, NodeConfig, Runtime, add_node_arguments, configure_logging,
                         node_config_from_namespace)
from supcov.zenoh_io import Inbox, RouterUnreachable, ZenohConfigError, ZenohNode, install_stop_signals, make_config

log = logging.getLogger("supcov.view")

DEFAULT_PORT = 8765
RESEND_S = 2.0      # wall s between repeats of the domain and supervisors (for clients that join later)
# Wall s without news after which, once the world has said the run is done, the newest partial tick counts
# as complete (its missing messages will not come).  Before the end a lull is only a slow process (a lockstep
# run waits for it): a partial tick integrated then would lose the pose still to come.
IDLE_FLUSH_S = 0.3
INBOX_MAX = 200_000  # samples: far above a tick's worth; beyond it the oldest are dropped (and counted)


def channel_topics(sc) -> dict[str, str]:
    """Every topic the view (and the export) serves for scenario ``sc``, with its schema name."""
    out = {"/scene/domain": "foxglove.SceneUpdate", "/scene/agents": "foxglove.SceneUpdate",
           "/scene/supervisors": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
           "/coverage": "foxglove.Grid"}
    for tm in sc.teams:
        out[f"/poses/{tm.name}"] = "foxglove.PosesInFrame"
        out[f"/status/{tm.name}"] = "supcov.TeamStatus"
    for team, i in sc.agent_ids():
        out[f"/agent/{team}/{i}"] = "supcov.AgentStatus"
    return out


# Ticks after which an incomplete tick is integrated without its missing poses.  Zenoh keeps order per
# key only (each agent's pose comes over its own link to the router), so under load a pose of
# tick k can come after other messages of k + 2; a second of ticks is far beyond that, and a pose that
# never comes (a lost agent) only delays the picture by that much.
GIVE_UP_TICKS = 20


@dataclass
class _Tick:
    """What the view has of one tick so far."""

    k: int
    poses: dict[tuple[str, int], AgentPose] = field(default_factory=dict)
    statuses: dict[str, Status] = field(default_factory=dict)
    sups: dict[str, SupervisorPose] = field(default_factory=dict)
    ns: int = 0          # latest receive time among its messages, ns since 1970
    t: float = 0.0


class ViewNode:
    def __init__(self, rt: Runtime, z: ZenohNode, server, channels: dict[str, Any], *, scene_rate_hz: float,
                 grid_rate_hz: float, linger: float | None, disks: bool = True):
        self.rt, self.sc, self.server, self.channels = rt, rt.sc, server, channels
        self.scene_period = 1.0 / scene_rate_hz if scene_rate_hz > 0 else 0.0
        self.grid_period = 1.0 / grid_rate_hz if grid_rate_hz > 0 else 0.0
        self.linger = linger
        self.dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode
        self.frames = Frames(self.sc, self._emit, disks=disks)
        self.sensing = SensingTotal(self.sc)
        self.team_index = {tm.name: i for i, tm in enumerate(self.sc.teams)}
        self.agent_ids = list(self.sc.agent_ids())
        self.targets: dict[tuple[str, int], tuple[float, float] | None] = {}
        self.ticks: dict[int, _Tick] = {}
        self.done_k = -1                 # newest tick integrated
        self.newest: _Tick | None = None  # newest complete tick not yet drawn
        self.last_scene = self.last_grid = self.last_resend = -math.inf
        self.world_done = False
        self.sent = 0
        # Receive times in the time base (wall clock, ns), stamped on the Zenoh thread.
        self.inbox = Inbox(maxlen=INBOX_MAX, clock=time.time_ns)
        keys = rt.keys
        z.subscribe(keys.clock(), self.inbox.on_sample)
        for tm in self.sc.teams:
            z.subscribe(keys.status(tm.name), self.inbox.on_sample)
            z.subscribe(keys.supervisor_pose(tm.name), self.inbox.on_sample)
        self.guidance_keys = {keys.guidance(team, i) for team, i in self.agent_ids}
        self.raw_guidance: dict[str, bytes] = {}
        for team, i in self.agent_ids:
            z.subscribe(keys.pose(team, i), self.inbox.on_sample)
            z.subscribe(keys.guidance(team, i), self.inbox.on_sample)

    # -- output ------------------------------------------------------------------------------
    def _emit(self, topic: str, schema: str, msg: dict[str, Any], ns: int) -> None:
        ch = self.channels.get(topic)
        if ch is None:
            return
        ch.log(self.dumps(msg).encode(), log_time=ns)
        self.sent += 1

    def _watched(self, *topics: str) -> bool:
        return any(self.channels[t].has_sinks() for t in topics if t in self.channels)

    # -- input -------------------------------------------------------------------------------
    def _handle(self, key: str, payload: bytes, ns: int) -> None:
        if key in self.guidance_keys:
            # Only the newest guidance of each agent is drawn (its target): decode it when a scene is drawn,
            # not every tick (decoding is most of the view's work).
            self.raw_guidance[key] = payload
            return
        got = self.rt.decode(key, payload)
        if got is None:
            return
        kind, obj = got
        if isinstance(obj, Clock) and self.rt.watch.since is None and key == self.rt.keys.clock():
            # The view joins a run at whatever tick it is at (`supcov view` mid-run; `run --view` starts it
            # beside the others, and nobody waits for it): its first clock is its yardstick, or else a view
            # that joined after tick AHEAD_TICKS would refuse everything for ever (seen: 17,840 samples,
            # nothing drawn). It controls nothing, so a forged first clock can only spoil its picture.
            self.rt.watch.saw_clock(obj.k, time.monotonic())
        if not self.rt.plausible(key, kind, obj):
            return
        if isinstance(obj, Clock):
            self.rt.t, self.rt.k = obj.t, obj.k
            self.world_done = self.world_done or obj.done
            return
        if obj.k <= self.done_k:
            return  # a tick already drawn (a late or repeated message): its frame is gone
        tick = self.ticks.get(obj.k)
        if tick is None:
            tick = self.ticks[obj.k] = _Tick(obj.k, t=float(obj.t))
        tick.ns = max(tick.ns, ns)
        if isinstance(obj, AgentPose):
            tick.poses[(obj.team, obj.agent)] = obj
        elif isinstance(obj, Status):
            tick.statuses[obj.team] = obj
        elif isinstance(obj, SupervisorPose):
            tick.sups[obj.team] = obj

    def _read_guidance(self) -> None:
        raw, self.raw_guidance = self.raw_guidance, {}
        for key, payload in raw.items():
            got = self.rt.decode(key, payload)
            if got is None or not self.rt.plausible(key, *got):
                continue
            g = got[1]
            if isinstance(g, Guidance) and g.reference is not None:
                self.targets[(g.team, g.agent)] = tuple(float(x) for x in g.reference.target)

    def _complete(self, tick: _Tick) -> bool:
        return len(tick.statuses) == len(self.sc.teams) and all(
            aid in tick.poses for aid in self.agent_ids if aid[1] not in self._lost(aid[0]))

    def _lost(self, team: str) -> set[int]:
        st = self.newest.statuses.get(team) if self.newest else None
        return set(st.lost) if st else set()

    def _advance(self, flush: bool) -> None:
        """Integrate, in tick order, every tick that is complete (all teams' statuses and every live agent's
        pose), or followed by a tick GIVE_UP_TICKS on, or every one when ``flush`` (the run is over and nothing came
        for a while)."""
        if not self.ticks:
            return
        newest_k = max(self.ticks)
        for k in sorted(self.ticks):
            tick = self.ticks[k]
            if not (self._complete(tick) or k + GIVE_UP_TICKS <= newest_k or flush):
                break
            del self.ticks[k]
            if self.newest is None and not self._complete(tick):
                continue  # joined mid-tick: start at the first tick seen whole, so every agent starts there
            self._integrate(tick)

    def _integrate(self, tick: _Tick) -> None:
        for aid in self.agent_ids:   # in agent order, as Rebuild sums them
            p = tick.poses.get(aid)
            if p is not None:
                self.sensing.add(aid, float(p.t), p.p, float(p.sense))
        for team in self.team_index:
            st = tick.statuses.get(team)
            if st is not None:
                self.frames.status(st, tick.ns)   # every tick: the plots want them all (small)
        self.done_k = tick.k
        self.newest = tick

    def _draw(self, now: float, final: bool = False) -> None:
        """Scene and grid of the newest complete tick, at their wall-clock rates (older frames are dropped)."""
        tick = self.newest
        if tick is None:
            return
        if final or now - self.last_resend >= RESEND_S:
            self.last_resend = now
            self.frames.domain(tick.ns)
            self.frames.supervisors.clear()   # drawn again with the next scene
        if (final or now - self.last_scene >= self.scene_period) and tick.poses:
            self.last_scene = now
            self._read_guidance()
            if final or self._watched("/scene/agents", "/tf", *[c for c in self.channels if c.startswith(
                    ("/poses/", "/agent/", "/scene/supervisors"))]):
                views = [view_of_pose(self.team_index[team], tick.poses[(team, i)], self.targets.get((team, i)))
                         for team, i in self.agent_ids if (team, i) in tick.poses]
                self.frames.scene(views, tick.sups, tick.ns)
        if (final or now - self.last_grid >= self.grid_period) and self._watched("/coverage"):
            self.last_grid = now
            self.frames.grid(self.sensing.total, tick.ns)

    async def run(self, stop: asyncio.Event) -> int:
        last_news = time.monotonic()
        done_at = None
        while not stop.is_set():
            got = await self.inbox.wait(timeout=0.1)
            now = time.monotonic()
            if got:
                for m in self.inbox.drain():
                    self._handle(m.key, m.payload, m.t)
                last_news = now
            idle = now - last_news > IDLE_FLUSH_S
            self._advance(idle and self.world_done)
            if self.world_done and done_at is None and idle and not self.ticks:
                done_at = now
                self._draw(now, final=True)
                log.info("the run is over at tick %d (t=%.2f s); %s", self.done_k, self.rt.t,
                         "serving until Ctrl-C" if self.linger is None else f"serving {self.linger:g} s more")
            else:
                self._draw(now)
            if done_at is not None and self.linger is not None and now - done_at >= self.linger:
                break
            if self.rt.cfg.parent_pid is not None and os.getppid() != self.rt.cfg.parent_pid:
                log.error("the launcher (pid %d) is gone: stopping", self.rt.cfg.parent_pid)
                break
        if self.inbox.dropped:
            log.warning("%d samples dropped (the view fell behind)", self.inbox.dropped)
        log.info("sent %d messages; %d invalid and %d implausible samples ignored", self.sent, self.rt.invalid,
                 self.rt.implausible)
        return 0


def make_channels(sc) -> dict[str, Any]:
    """One SDK channel per topic, JSON messages with the export's JSON schemas (advertised at once)."""
    import foxglove

    schemas = {name: foxglove.Schema(name=name, encoding=SCHEMA_ENCODING,
                                     data=json.dumps(SCHEMAS[name], ensure_ascii=False).encode())
               for name in set(channel_topics(sc).values())}
    return {topic: foxglove.Channel(topic, schema=schemas[name], message_encoding=MESSAGE_ENCODING)
            for topic, name in channel_topics(sc).items()}


async def serve_view(cfg: NodeConfig, host: str, port: int, *, scene_rate_hz: float, grid_rate_hz: float,
                     linger: float | None, disks: bool) -> int:
    import foxglove

    rt = Runtime(cfg, "view")
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = install_stop_signals(loop, stop)
    try:
        try:
            server = foxglove.start_server(name=f"supcov {cfg.run_id}", host=host, port=port)
        except Exception as exc:  # noqa: BLE001 - the SDK's error type is not public; one line for the user
            print(f"supcov view: cannot serve on {host}:{port}: {exc}", file=sys.stderr)
            return 2
        try:
            channels = make_channels(rt.sc)
            log.info("serving run %r on ws://%s:%d (Foxglove: Open connection → Foxglove WebSocket)", cfg.run_id,
                     host, server.port)
            z = ZenohNode(make_config(cfg.zenoh))
            try:
                if not await z.start_waiting(cfg.startup_timeout, stop=stop, on_wait=log.warning):
                    return 0
            except RouterUnreachable as exc:
                log.error("%s (--startup-timeout); is `supcov router` running there?", exc)
                return EXIT_NO_ROUTER
            async with z:
                node = ViewNode(rt, z, server, channels, scene_rate_hz=scene_rate_hz, grid_rate_hz=grid_rate_hz,
                                linger=linger, disks=disks)
                return await node.run(stop)
        finally:
            server.stop()
    finally:
        signals.remove()


def add_arguments(p) -> None:
    add_node_arguments(p)
    g = p.add_argument_group("Foxglove WebSocket server")
    g.add_argument("--host", default="127.0.0.1", help="address to serve on (default: 127.0.0.1, this machine only)")
    g.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"port to serve on; open ws://HOST:PORT in Foxglove (default {DEFAULT_PORT}; 0: any free)")
    g.add_argument("--rate", type=float, default=10.0,
                   help="scene updates (agents, supervisors, poses, transforms) per wall second (default 10)")
    g.add_argument("--grid-rate", type=float, default=2.0, help="coverage grids per wall second (default 2)")
    g.add_argument("--no-disks", action="store_true", help="do not draw the sensing disks")
    g.add_argument("--nice", type=int, default=10, metavar="N",
                   help="lower this process's CPU priority by N (default 10: on a busy machine the run's "
                   "processes go first and the view catches up; 0 keeps it)")
    g.add_argument("--linger", type=float, default=None, metavar="S",
                   help="after the run's last clock, serve S s more and exit (default: serve until Ctrl-C)")


def run_from_args(ns) -> int:
    cfg = node_config_from_namespace(ns)
    if not 0 <= ns.port <= 65535:
        raise SystemExit(f"supcov view: --port must be 0…65535, got {ns.port}")
    for name in ("rate", "grid_rate"):
        v = getattr(ns, name)
        if not (math.isfinite(v) and v > 0):
            raise SystemExit(f"supcov view: --{name.replace('_', '-')} must be a number > 0, got {v}")
    if ns.linger is not None and not (math.isfinite(ns.linger) and ns.linger >= 0):
        raise SystemExit(f"supcov view: --linger must be ≥ 0 s, got {ns.linger}")
    if not 0 <= ns.nice <= 19:
        raise SystemExit(f"supcov view: --nice must be 0…19, got {ns.nice}")
    configure_logging("view", "")
    if ns.nice:
        os.nice(ns.nice)  # the view must never slow the run it watches: it yields the CPU first
    try:
        return asyncio.run(serve_view(cfg, ns.host, ns.port, scene_rate_hz=ns.rate, grid_rate_hz=ns.grid_rate,
                                      linger=ns.linger, disks=not ns.no_disks))
    except KeyboardInterrupt:
        return 130
    except ZenohConfigError as exc:
        print(f"supcov view: {exc}", file=sys.stderr)
        return 2
