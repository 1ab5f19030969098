"""What every process of a distributed run shares (architecture §1, §3, §9).

A node is startup → run → shutdown: :func:`serve` builds one from a
:class:`NodeConfig`, opens its Zenoh session, installs SIGINT/SIGTERM handlers
that set a stop event, runs it and always publishes a final stats report and
closes the session.  :class:`Runtime` holds what the roles have in common: the
scenario and keys, decoding with per-sender counting (a bad message is counted,
logged once per sender and dropped, never raised), sequence-numbered outputs and
the liveliness view of the run.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable, Iterable, Protocol

import msgpack
import numpy as np

from supcov import wire
from supcov.keys import DEFAULT_ROOT, Keys
from supcov.plausible import Clockwatch, tick_rate
from supcov.messages import NodeStats
from supcov.security.certs import identity_of_node
from supcov.scenario import PLANNERS, STRATEGIES, Scenario, load_scenario, make_grid, make_importance
from supcov.wire import WireContext, WireError
from supcov.zenoh_io import (Inbox, LivelinessInbox, RouterUnreachable, ZenohArgs, ZenohConfigError, ZenohNode,
                             add_zenoh_arguments,
                             install_stop_signals, make_config, zenoh_args_from_namespace)

MODES = ("lockstep", "realtime")
# Exit status of a role that found no router within --startup-timeout (3: the router was there but
# the other processes of the run were not; 2: bad input; 1: any other failure).
EXIT_NO_ROUTER = 5
# Longer than Zenoh-IO's 1 s default: on a saturated 2-core machine a live process can miss
# keep-alives for a second (seen with 66 processes), and a loss is permanent for the run.
NODE_LEASE_MS = 3000
log = logging.getLogger("supcov")


@dataclass(frozen=True)
class NodeConfig:
    """Everything a role needs to join a run; the launcher passes the same values to every process."""

    scenario: str                      # shipped name or path; every process must load the same file
    run_id: str = "run"
    root: str = DEFAULT_ROOT
    seed: int | None = None
    strategy: str = "supervised"
    planner: str | None = None
    mode: str = "lockstep"             # lockstep | realtime
    speed: float = 1.0                 # realtime: simulated seconds per wall second
    zenoh: ZenohArgs = field(default_factory=lambda: ZenohArgs(mode="client"))
    startup_timeout: float = 60.0      # s of wall time to wait for the other processes
    stall_warning: float = 5.0         # s of wall time before a stalled lockstep tick is logged
    lost_timeout: float = 30.0         # s of wall time before a silent agent is declared lost (lockstep)
    expect_recorder: bool = False      # wait for the recorder before the first tick
    stats_period: float = 1.0          # s of wall time between stats reports
    parent_pid: int | None = None      # stop when this process (the launcher) is gone


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """The options every role takes (plus --mode/--connect/--listen/--config for Zenoh)."""
    p.add_argument("scenario", help="scenario name or .toml path (every process of a run must use the same one)")
    p.add_argument("--run-id", default="run", help="run id: the key prefix <root>/<run-id>/ (default: run)")
    p.add_argument("--root", default=DEFAULT_ROOT, help=f"key expression root (default: {DEFAULT_ROOT})")
    p.add_argument("--seed", type=int, default=None, help="seed for drawn initial poses (default: the scenario's)")
    p.add_argument("--strategy", choices=STRATEGIES, default="supervised",
                   help=f"control strategy, one of {', '.join(STRATEGIES)} (default: supervised)")
    p.add_argument("--planner", choices=PLANNERS, default=None,
                   help=f"override the scenario's policy.planner, one of {', '.join(PLANNERS)}")
    p.add_argument("--time-mode", dest="time_mode", choices=MODES, default="lockstep",
                   help="lockstep (deterministic barriers) or realtime (wall clock × --speed); default lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="realtime: simulated seconds per wall second (default 1)")
    p.add_argument("--startup-timeout", type=float, default=60.0,
                   help="s to wait for the router (retrying; exit status 5 when none answers), then again for "
                   "the other processes of the run (exit status 3) (default 60)")
    p.add_argument("--lost-timeout", type=float, default=30.0,
                   help="lockstep: s of silence after which a process whose token expired (starved or stopped, its "
                   "connection not closed) is declared lost; a closed connection is a loss at once (default 30)")
    p.add_argument("--expect-recorder", action="store_true", help="wait for the recorder before the first tick")
    p.add_argument("--parent-pid", type=int, default=None, help="stop when this process is gone (set by the launcher)")
    p.add_argument("--lease-ms", type=int, default=NODE_LEASE_MS,
                   help=f"liveliness lease: a frozen process counts as gone after this long (default {NODE_LEASE_MS} "
                   "ms; a killed one is noticed at once through its closed connection)")
    add_zenoh_arguments(p, default_mode="client")


def node_config_from_namespace(ns: argparse.Namespace) -> NodeConfig:
    if not (ns.speed > 0 and math.isfinite(ns.speed)):
        raise SystemExit(f"supcov: --speed must be a positive number, got {ns.speed}")
    for name in ("startup_timeout", "lost_timeout"):
        if not getattr(ns, name) > 0:
            raise SystemExit(f"supcov: --{name.replace('_', '-')} must be > 0")
    if not ns.lease_ms > 0:
        raise SystemExit("supcov: --lease-ms must be > 0")
    Keys(run=ns.run_id, root=ns.root)  # validates both, with a message naming the bad one
    certs = getattr(ns, "certs", None)
    if certs is not None and not os.path.isfile(os.path.join(certs, "ca.pem")):
        raise SystemExit(f"supcov: --certs {certs!r}: no ca.pem there (make it with `supcov certs DIR SCENARIO`)")
    return NodeConfig(scenario=ns.scenario, run_id=ns.run_id, root=ns.root, seed=ns.seed, strategy=ns.strategy,
                      planner=ns.planner, mode=ns.time_mode, speed=ns.speed,
                      zenoh=zenoh_args_from_namespace(ns, lease_ms=ns.lease_ms),
                      startup_timeout=ns.startup_timeout, lost_timeout=ns.lost_timeout,
                      expect_recorder=ns.expect_recorder, parent_pid=ns.parent_pid)


def load_run_scenario(cfg: NodeConfig) -> Scenario:
    sc = load_scenario(cfg.scenario)
    return sc.with_planner(cfg.planner)


class Out:
    """A publisher that encodes messages and numbers them."""

    def __init__(self, z: ZenohNode, key: str):
        self.pub = z.publisher(key)
        self.seq = 0

    def send(self, msg: Any) -> None:
        self.pub.put(wire.encode(msg, self.seq))
        self.seq += 1


# A process publishes its stats every second (NodeConfig.stats_period), so a live one is never
# silent for much longer.  A liveliness DELETE that follows a silence shorter than this came
# from a closed connection (a crash, a kill, an exit: Zenoh sees the TCP close at once); after
# a longer silence it is the holder's lease running out: the process may only be starved.
CLOSED_SILENCE = 2.0       # s; between the stats period (1 s) and the node lease (3 s)
# How long a DELETE waits before it counts: when this node's own router link drops, Zenoh
# reports every remote token gone, and the session is replaced (see ZenohNode) within this.
GONE_GRACE = 0.3           # s


def payload_kind(payload: bytes) -> str | None:
    """The ``type`` a msgpack payload claims, or None (for diagnostics only: nothing is trusted)."""
    try:
        m = msgpack.unpackb(payload, raw=False)
    except Exception:  # noqa: BLE001 - any junk
        return None
    kind = m.get("type") if isinstance(m, dict) else None
    return kind if isinstance(kind, str) and kind in wire.KINDS else None


def stats_key_of(keys: Keys, name: str) -> str:
    """The stats key of the process with liveliness name ``name`` (``agent/t0/1`` → ``…/stats/agent/t0/1``)."""
    role, _, rest = name.partition("/")
    return keys.stats(role, rest)


class Alive:
    """Which processes of the run are alive, fed from Zenoh's thread through bridges.

    Liveliness alone cannot tell a dead process from a starved one: both lose their token.
    So every watched process's stats reports serve as a heartbeat, and a token's DELETE is
    judged by the silence before it (see ``CLOSED_SILENCE``): a short one means a closed
    session, and the process is :meth:`update`'s "gone" at once; a long one means a late
    process, which is only *absent* and becomes gone after ``lost_timeout`` s of silence
    (``lost_timeout=0``: at once, as realtime runs need).  A token that reappears — an
    absent process that caught up, or a gone one that came back (SIGSTOP/SIGCONT) — is
    listed by :meth:`take_returned` so the role can re-admit it and send it what it missed.
    """

    def __init__(self, z: ZenohNode, keys: Keys, heartbeats: Iterable[str] = (), *, lost_timeout: float = 0.0,
                 clock: Callable[[], float] = time.monotonic):
        self.prefix = keys.alive("")  # ".../alive/"
        self.clock = clock
        self.inbox = LivelinessInbox(clock=clock)
        self.beats = Inbox(clock=clock)
        self.lost_timeout = lost_timeout
        self.present: set[str] = set()
        self.absent: dict[str, float] = {}        # late process → wall time of the last sign of life
        self.gone: list[tuple[str, float]] = []   # (name, wall time) in the order declared gone
        self.gone_names: set[str] = set()
        self.last_heard: dict[str, float] = {}
        self._pending: dict[str, tuple[float, int]] = {}  # DELETE seen (time, session generation)
        self._returned: list[str] = []
        self._z = z
        self._stats_names: dict[str, str] = {}
        for name in heartbeats:
            key = stats_key_of(keys, name)
            self._stats_names[key] = name
            z.subscribe(key, self.beats.on_sample)
        z.watch_liveliness(self.prefix + "**", self.inbox.on_appeared, self.inbox.on_gone, history=True)

    def name(self, key: str) -> str:
        return key[len(self.prefix):] if key.startswith(self.prefix) else key

    def update(self) -> list[str]:
        """Apply pending events; returns the names newly declared gone."""
        for m in self.beats.drain():
            n = self._stats_names.get(m.key)
            if n is not None:
                self.last_heard[n] = m.t
        for ev in self.inbox.drain():
            n = self.name(ev.key)
            if ev.alive:
                self._pending.pop(n, None)
                was_away = n in self.absent or n in self.gone_names
                self.absent.pop(n, None)
                self.gone_names.discard(n)
                self.last_heard[n] = ev.t
                self.present.add(n)
                if was_away:
                    self._returned.append(n)
            elif n in self.present:
                self.present.discard(n)
                self._pending[n] = (ev.t, self._z.generation)
        now = self.clock()
        lost = []
        for n, (t_del, gen) in list(self._pending.items()):
            if now - t_del < GONE_GRACE:
                continue
            del self._pending[n]
            if self._z.stale or self._z.generation != gen:
                continue  # our own link dropped meanwhile: the replacement session reports afresh
            heard = self.last_heard.get(n, -math.inf)
            if t_del - heard < CLOSED_SILENCE or self.lost_timeout <= 0:
                lost.append(n)
            else:
                self.absent[n] = heard
        for n, heard in list(self.absent.items()):
            if now - heard >= self.lost_timeout:
                del self.absent[n]
                lost.append(n)
        for n in lost:
            self.gone.append((n, now))
            self.gone_names.add(n)
        return lost

    def take_returned(self) -> list[str]:
        """Names whose token reappeared after they were absent or gone (since the last call)."""
        out, self._returned = self._returned, []
        return out

    async def wait_for(self, names: set[str], timeout: float, stop: asyncio.Event) -> bool:
        """Wait until every name is present; False on timeout or stop."""
        deadline = time.monotonic() + timeout
        while True:
            self.update()
            if names <= self.present:
                return True
            left = deadline - time.monotonic()
            if left <= 0 or stop.is_set():
                missing = ", ".join(sorted(names - self.present))
                log.error("gave up waiting for: %s", missing)
                return False
            await self.inbox.wait(timeout=min(left, 0.5))


def agent_name(team: str, agent: int) -> str:
    return f"agent/{team}/{agent}"


def supervisor_name(team: str) -> str:
    return f"supervisor/{team}"


class Runtime:
    """Scenario, keys, codec context and health counters of one process."""

    def __init__(self, cfg: NodeConfig, role: str, name: str = ""):
        self.cfg, self.role, self.name = cfg, role, name
        self.sc = load_run_scenario(cfg)
        self.seed = self.sc.run.seed if cfg.seed is None else cfg.seed
        self.keys = Keys(run=cfg.run_id, root=cfg.root)
        self.grid = make_grid(self.sc)
        self.phi = make_importance(self.sc, self.grid)
        self.ctx = WireContext.from_scenario(self.sc)
        self.invalid = 0
        self.dropped = 0
        self.misses = 0
        self.implausible = 0   # well-formed messages refused for their tick/time or an impossible motion
        self._bad_senders: set[str] = set()
        self._implausible_keys: set[str] = set()
        # What this process knows of the run's clock: the yardstick of every incoming tick.
        self.watch = Clockwatch(dt=self.sc.run.dt, rate=tick_rate(cfg.mode, self.sc.run.dt, cfg.speed))
        self.misdelivered = 0
        self.duplicates = 0
        self._last_seq: dict[str, int] = {}
        self.log = logging.getLogger(f"supcov.{role}" + (f".{name}" if name else ""))
        self.t, self.k = 0.0, 0  # latest simulation time this process knows

    def decode(self, key: str, payload: bytes) -> tuple[str, Any] | None:
        """Decode a sample; a bad one is counted, logged once per key, and gives None.

        A well-formed message of another kind than its key's (a ``state`` on a guidance
        key) is a transport fault, not noise: it is counted in :attr:`misdelivered` (and in
        ``invalid``) and logged as an error every time.  An exact repeat of the previous
        message on a key (same sequence number: a sender republishing after a reconnection)
        is dropped and counted in :attr:`duplicates`.
        """
        try:
            kind, obj, seq = wire.decode_sample(self.keys, key, payload, self.ctx)
        except WireError as exc:
            self.invalid += 1
            other = payload_kind(payload)
            info = wire.kind_of_key(self.keys, key)
            if other is not None and info is not None and other != info.kind:
                self.misdelivered += 1
                self.log.error("cross-key delivery #%d: a %r message arrived on the %r key %s (transport fault)",
                               self.misdelivered, other, info.kind, key)
            elif key not in self._bad_senders:
                self._bad_senders.add(key)
                self.log.warning("dropping invalid message on %s: %s (further ones on this key are only counted)",
                                 key, exc)
            return None
        if self._last_seq.get(key) == seq:
            self.duplicates += 1
            return None
        self._last_seq[key] = seq
        return kind, obj

    def refuse(self, key: str, reason: str) -> None:
        """Count a well-formed but implausible message; logged once per key."""
        self.implausible += 1
        if key not in self._implausible_keys:
            self._implausible_keys.add(key)
            self.log.warning("refusing implausible message on %s: %s (further ones on this key are only counted)",
                             key, reason)

    def plausible(self, key: str, kind: str, obj: Any, now: float | None = None) -> bool:
        """Judge a decoded message's tick and time against :attr:`watch`; refused ones are counted, False.

        A clock (and an agent's own state, which the world sends with the clock) that passes
        advances the watch.  Stats are judged only for their time and for being too far
        ahead: a frozen process's report is old but still true.
        """
        now = time.monotonic() if now is None else now
        if kind == "clock" and obj.dt != self.watch.dt:
            self.refuse(key, f"clock dt {obj.dt!r} s is not the scenario's {self.watch.dt!r} s")
            return False
        reason = self.watch.judge(obj.k, obj.t, now, behind=kind != "stats")
        if reason is not None:
            self.refuse(key, reason)
            return False
        if kind == "clock":
            self.watch.saw_clock(obj.k, now)
        return True

    def stats(self, final: bool) -> NodeStats:
        return NodeStats(t=self.t, k=self.k, role=self.role, name=self.name, invalid=self.invalid,
                         dropped=self.dropped, deadline_misses=self.misses, final=final,
                         implausible=self.implausible)

    def alive_names(self) -> dict[str, str]:
        """Liveliness name of every process the run expects: world, supervisors, agents."""
        out = {"world": "world"}
        for t in self.sc.teams:
            out[supervisor_name(t.name)] = supervisor_name(t.name)
            for i in range(t.size):
                out[agent_name(t.name, i)] = agent_name(t.name, i)
        return out


class Role(Protocol):
    async def run(self, stop: asyncio.Event) -> int: ...


def configure_logging(role: str, name: str) -> None:
    label = role + (f" {name}" if name else "")
    logging.basicConfig(level=logging.INFO, stream=sys.stderr,
                        format=f"%(asctime)s {label}: %(levelname)s %(message)s")


async def serve(cfg: NodeConfig, role: str, name: str, build: Callable[[Runtime, ZenohNode], Role]) -> int:
    """Startup → run → shutdown for one role; returns the exit status."""
    rt = Runtime(cfg, role, name)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = install_stop_signals(loop, stop)
    try:
        zargs = cfg.zenoh
        if zargs.certs and zargs.identity is None:
            # The certificate this process presents follows from its role, team and index.
            zargs = dataclasses.replace(zargs, identity=identity_of_node(role, name))
        z = ZenohNode(make_config(zargs))
        try:
            if not await z.start_waiting(cfg.startup_timeout, stop=stop, on_wait=rt.log.warning):
                return 0  # stopped while waiting for the router
        except RouterUnreachable as exc:
            rt.log.error("%s (--startup-timeout); is `supcov router` running there?", exc)
            return EXIT_NO_ROUTER
        async with z:
            stats_out = Out(z, rt.keys.stats(role, name))
            node = build(rt, z)
            reporter = asyncio.create_task(_report(rt, stats_out, stop, z))
            try:
                return await node.run(stop)
            finally:
                reporter.cancel()
                stats_out.send(rt.stats(final=True))
                if z.reopened or z.stale_samples or rt.misdelivered or rt.duplicates:
                    rt.log.warning("link health: session replaced %d times, %d samples of stale sessions dropped, "
                                   "%d cross-key deliveries, %d repeated messages dropped", z.reopened,
                                   z.stale_samples, rt.misdelivered, rt.duplicates)
    finally:
        signals.remove()


async def _report(rt: Runtime, out: Out, stop: asyncio.Event, z: ZenohNode | None = None) -> None:
    """Periodic stats; also stops the node if the launcher that started it has died (no orphans).

    When a whole period passes without progress (the same tick), every output is put again:
    a message lost while a peer or this node was away (a session being replaced, a subscription
    the router had not yet matched) is made good, and receivers drop the exact repeats.
    """
    last_k = None
    while not stop.is_set():
        try:
            await asyncio.wait_for(stop.wait(), timeout=rt.cfg.stats_period)
        except asyncio.TimeoutError:
            if z is not None and rt.k == last_k:
                z.republish()
            last_k = rt.k
            out.send(rt.stats(final=False))
            if rt.cfg.parent_pid is not None and os.getppid() != rt.cfg.parent_pid:
                rt.log.error("the launcher (pid %d) is gone: stopping", rt.cfg.parent_pid)
                stop.set()


def run_role(cfg: NodeConfig, role: str, name: str, build: Callable[[Runtime, ZenohNode], Role]) -> int:
    """Entry point for ``__main__``: configure logging and run the role's event loop."""
    configure_logging(role, name)
    try:
        return asyncio.run(serve(cfg, role, name, build))
    except KeyboardInterrupt:
        return 130
    except ZenohConfigError as exc:  # e.g. --certs without this role's certificate
        print(f"supcov {role}: {exc}", file=sys.stderr)
        return 2


def entry_point(run: Callable[[argparse.Namespace], int], ns: argparse.Namespace) -> int:
    """Run a role from parsed arguments; a bad scenario is one line on stderr and status 2."""
    from supcov.scenario import ScenarioError

    try:
        return run(ns)
    except ScenarioError as exc:
        print(f"supcov: bad scenario: {exc}", file=sys.stderr)
        return 2


async def drain_until(inbox: Inbox, handle: Callable[[Any], None], done: Callable[[], bool],
                      stop: asyncio.Event, timeout: float, on_idle: Callable[[], Awaitable[None] | None] | None = None
                      ) -> bool:
    """Feed messages to ``handle`` until ``done()``; False on stop or after ``timeout`` s without success."""
    deadline = time.monotonic() + timeout
    while not done():
        if stop.is_set():
            return False
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        if await inbox.wait(timeout=min(left, 0.25)):
            for m in inbox.drain():
                handle(m)
        if on_idle is not None:
            r = on_idle()
            if r is not None:
                await r
    return True


def as_array(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=float)
