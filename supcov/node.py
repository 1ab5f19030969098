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
from typing import Any, Callable, Iterable, Protocol


from supcov import wire
from supcov.flags import TIME_MODES, add_time_mode, non_negative_int
from supcov.invalid import PEEK_ITEMS, counter_key, peek, reason_of
from supcov.keys import DEFAULT_ROOT, Keys, kind_of_key
from supcov.plausible import Clockwatch, tick_rate
from supcov.messages import NodeStats
from supcov.scenario import (PLANNERS, STRATEGIES, RunSpec, make_grid, make_importance,
                             resolve_run)
from supcov.wire import WireContext, WireError
from supcov.zenoh_io import (Inbox, LivelinessInbox, Message, RouterUnreachable, ZenohArgs, ZenohConfigError, ZenohNode,
                             add_zenoh_arguments,
                             install_stop_signals, make_config, zenoh_args_from_namespace)

MODES = TIME_MODES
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
    state_dir: str | None = None       # checkpoints to resume from after a restart (supcov.checkpoint)
    rejoin_grace: float = 0.0          # s a process whose session closed is waited for (being restarted)


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """The options every role takes (plus --mode/--connect/--listen/--config for Zenoh)."""
    p.add_argument("scenario", help="scenario name or .toml path (every process of a run must use the same one)")
    p.add_argument("--run-id", default="run", help="run id: the key prefix <root>/<run-id>/ (default: run)")
    p.add_argument("--root", default=DEFAULT_ROOT, help=f"key expression root (default: {DEFAULT_ROOT})")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="seed (≥ 0) for drawn initial poses (default: the scenario's run.seed)")
    p.add_argument("--strategy", choices=STRATEGIES, default="supervised",
                   help=f"control strategy, one of {', '.join(STRATEGIES)} (default: supervised)")
    p.add_argument("--planner", choices=PLANNERS, default=None,
                   help=f"override the scenario's policy.planner, one of {', '.join(PLANNERS)}")
    add_time_mode(p)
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
    p.add_argument("--state-dir", default=None,
                   help="directory (created 0700) for this process's checkpoints: started again with the same "
                   "arguments, it resumes from them where it was killed (default: none, no checkpoints)")
    p.add_argument("--rejoin-grace", type=float, default=0.0,
                   help="lockstep: s to wait for a process whose session closed (killed, being restarted) before "
                   "declaring it lost (default 0: at once; `supcov run --restart` sets it)")
    add_zenoh_arguments(p, default_mode="client")


def node_config_from_namespace(ns: argparse.Namespace) -> NodeConfig:
    if not (ns.speed > 0 and math.isfinite(ns.speed)):
        raise SystemExit(f"supcov: --speed must be a positive number, got {ns.speed}")
    for name in ("startup_timeout", "lost_timeout"):
        if not getattr(ns, name) > 0:
            raise SystemExit(f"supcov: --{name.replace('_', '-')} must be > 0")
    if not (ns.rejoin_grace >= 0 and math.isfinite(ns.rejoin_grace)):
        raise SystemExit(f"supcov: --rejoin-grace must be >= 0, got {ns.rejoin_grace}")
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
                      expect_recorder=ns.expect_recorder, parent_pid=ns.parent_pid, state_dir=ns.state_dir,
                      rejoin_grace=ns.rejoin_grace)


def load_checkpoint(store, role: str):
    """The newest checkpoint in ``store`` (None: none yet); one this process must not resume from (another
    run's, damaged) is one line on stderr and exit status 2."""
    from supcov.checkpoint import CheckpointError

    try:
        return store.load()
    except CheckpointError as exc:
        print(f"supcov {role}: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None


def resolve_node_run(cfg: NodeConfig) -> RunSpec:
    """The run this process joins: the scenario with the launcher's overrides, and its seed."""
    return resolve_run(cfg.scenario, seed=cfg.seed, strategy=cfg.strategy, planner=cfg.planner)



class Out:
    """A publisher that encodes messages and numbers them."""

    def __init__(self, z: ZenohNode, key: str, priority: str | None = None):
        self.pub = z.publisher(key) if priority is None else z.publisher(key, priority=priority)
        self.seq = 0

    def send(self, msg: Any) -> None:
        self.pub.put(wire.encode(msg, self.seq))
        self.seq += 1

    def put(self, payload: bytes) -> None:
        """What :meth:`send` does with a message already encoded with this publisher's next ``seq``."""
        self.pub.put(payload)
        self.seq += 1

    def replay(self, msg: Any) -> None:
        """What :meth:`send` would do, without putting it: a restored process re-deriving its outputs.

        The payload becomes the one :meth:`ZenohNode.republish` puts again, with the sequence number the
        original had, so receivers that got the original drop the repeat.
        """
        self.pub.last = wire.encode(msg, self.seq)
        self.seq += 1

    def snapshot(self) -> tuple[int, bytes | None]:
        return self.seq, self.pub.last

    def restore(self, snap: tuple[int, bytes | None]) -> None:
        self.seq, self.pub.last = snap


# A process publishes its stats every second (NodeConfig.stats_period), so a live one is never
# silent for much longer.  A liveliness DELETE that follows a silence shorter than this came
# from a closed connection (a crash, a kill, an exit: Zenoh sees the TCP close at once); after
# a longer silence it is the holder's lease running out: the process may only be starved.
CLOSED_SILENCE = 2.0       # s; between the stats period (1 s) and the node lease (3 s)
# How long a DELETE waits before it counts: when this node's own router link drops, Zenoh
# reports every remote token gone, and the session is replaced (see ZenohNode) within this.
# It is also how long a departing process's final report may trail its token's DELETE and still
# make the departure a leave rather than a loss.  Measured (docs/choices.md, Losing a process): the
# report is put before the session closes and is never lost with it, but the DELETE, a declaration,
# may overtake it on the router's link to the judge; it then arrives right behind, on the same link
# and receiving thread, within 0.5 ms in 240 departures (4.5 ms at the data priority behind a data
# backlog).  Only a receiving thread stalled this long between two batches while its event loop
# runs could make a departure a loss; Alive then says so (Alive.late_finals).
GONE_GRACE = 0.3           # s
# A judge that did not look for longer than this was stopped or starved (the roles look at least every
# POLL): what arrived meanwhile may still be on its way to its inboxes (its receiving thread was stopped
# too), so its next look gives no verdict by time (Alive._note_time_away).
JUDGE_AWAY = 1.0           # s; the stats period: a shorter gap cannot have hidden a whole report
# Zenoh priority of the stats reports (heartbeats); data travels at Zenoh's default, "data".
STATS_PRIORITY = "real_time"


def payload_kind(payload: bytes, max_items: int = PEEK_ITEMS) -> str | None:
    """The ``type`` a msgpack payload claims, or None (for diagnostics only: nothing is trusted).

    Looked at within the codec's limits (:func:`supcov.invalid.peek`): a refused payload is a stranger's.
    """
    m = peek(payload, max_items)
    kind = m.get("type") if m is not None else None
    return kind if isinstance(kind, str) and kind in wire.KINDS else None


def stats_key_of(keys: Keys, name: str) -> str:
    """The stats key of the process with liveliness name ``name`` (``agent/t0/1`` → ``…/stats/agent/t0/1``)."""
    role, _, rest = name.partition("/")
    return keys.stats(role, rest)


class Alive:
    """Which processes of the run are alive, fed from Zenoh's thread through bridges.

    Liveliness alone cannot tell a dead process from a starved one: both lose their token.
    So every watched process's stats reports serve as a heartbeat (each sample on its stats key
    goes through ``judge(key, payload, t_arrived)``, which returns the report or a falsy value: only a
    valid report of that process counts (a report without ``final`` means "still here"), and the
    role's judge counts a bad one like any bad input), and a token's DELETE is
    judged by the silence before it (see ``CLOSED_SILENCE``): a short one means a closed
    session, and the process is :meth:`update`'s "gone" at once; a long one means a late
    process, which is only *absent* and becomes gone after ``lost_timeout`` s of silence
    (``lost_timeout=0``: at once, as realtime runs need).  A token that reappears — an
    absent process that caught up, or a gone one that came back (SIGSTOP/SIGCONT) — is
    listed by :meth:`take_returned` so the role can re-admit it and send it what it missed.

    A process that leaves by itself sends a final report first, naming the newest tick it knows
    (for a run that is over, the world's last clock).  Its DELETE is then judged only once the
    role has handled a world clock past that tick (``update(k)``): a judge that is behind when the
    run ends — its last clock still queued — would otherwise take every agent leaving at the end
    for a loss, at its older time.  If the world goes on past that tick, the process left mid-run
    (SIGTERM) and is judged as any other.
    """

    def __init__(self, z: ZenohNode, keys: Keys, heartbeats: Iterable[str] = (), *, lost_timeout: float = 0.0,
                 clock: Callable[[], float] = time.monotonic, closed_grace: float = 0.0,
                 judge: Callable[[str, bytes, float], Any] | None = None):
        self.prefix = keys.alive("")  # ".../alive/"
        self.clock = clock
        self.inbox = LivelinessInbox(clock=clock)
        self.beats = Inbox(clock=clock)
        self.lost_timeout = lost_timeout
        # A closed session is a loss at once, unless the process may be restarted (lockstep with
        # --rejoin-grace): then it is absent for that long, and waited for, like a late one.
        self.closed_grace = closed_grace if lost_timeout > 0 else 0.0
        self.present: set[str] = set()
        self.absent: dict[str, float] = {}        # late process → wall time of the last sign of life
        self.gone: list[tuple[str, float]] = []   # (name, wall time) in the order declared gone
        self.gone_names: set[str] = set()
        self._gone_at: dict[str, float] = {}
        self.last_heard: dict[str, float] = {}
        self._pending: dict[str, tuple[float, int]] = {}  # DELETE seen (time, session generation)
        self._final_k: dict[str, tuple[int, float]] = {}  # process → (tick, arrival) of its final report, if newest
        self._newest_k: dict[str, int] = {}  # process → the newest tick any of its valid reports named
        self.leaving: dict[str, tuple[int, float, float]] = {}  # DELETE after a final report: (tick, t_del, heard)
        # Processes whose final report came only after their DELETE had been judged (a loss): (name, tick of
        # the report, s between the DELETE and the report).  Said, not undone: the role has acted on the loss.
        self.late_finals: list[tuple[str, int, float]] = []
        self._deleted_at: dict[str, float] = {}  # gone by a judged DELETE → when that DELETE arrived
        self._looked: float | None = None   # when update() last ran (s, this clock)
        self._awake = 0.0                   # s this judge has been looking regularly (gaps of at most JUDGE_AWAY)
        self._leaving_since: dict[str, float] = {}  # leaving process → self._awake when it became leaving
        self._hold_until = -math.inf        # after this judge's own time away: no verdict by time before this
        self._held = False                  # the last update gave no verdict for that reason
        self._returned: list[str] = []
        self._z = z
        self._stats_names: dict[str, str] = {}
        heartbeats = list(heartbeats)
        if heartbeats and judge is None:
            raise TypeError("Alive: heartbeats need a judge of the stats samples")
        self._judge = judge
        for name in heartbeats:
            key = stats_key_of(keys, name)
            self._stats_names[key] = name
            z.subscribe(key, self.beats.on_sample)
        z.watch_liveliness(self.prefix + "**", self.inbox.on_appeared, self.inbox.on_gone, history=True)

    def name(self, key: str) -> str:
        return key[len(self.prefix):] if key.startswith(self.prefix) else key

    def update(self, k: int | None = None) -> list[str]:
        """Apply pending events; returns the names newly declared gone.

        ``k``: the newest world clock tick the role has handled (None: the role is the world, or
        does not follow the clock; a departure after a final report is then judged at once).
        """
        self._note_time_away()
        for m in self.beats.drain():
            n = self._stats_names.get(m.key)
            got = self._judge(m.key, m.payload, m.t) if n is not None else None
            if got:
                self.last_heard[n] = m.t
                # A process's reports name ever newer ticks, its final one the newest it knows: a report
                # naming an older tick than one before it (a stranger's, on a plain bus) cannot lower it.
                k_said = self._newest_k[n] = max(got.k, self._newest_k.get(n, got.k))
                if getattr(got, "final", False):
                    self._final_k[n] = (k_said, m.t)
                    t_del = self._deleted_at.pop(n, None)
                    if t_del is not None and n in self.gone_names and m.t >= t_del:
                        self.late_finals.append((n, got.k, m.t - t_del))
                        log.warning("the final report of %s (tick %d) arrived %.3f s after its token's DELETE, "
                                    "later than the %.1f s the DELETE waits for it: its departure was taken for "
                                    "a loss", n, got.k, m.t - t_del, GONE_GRACE)
                    continue  # a process saying it leaves is not coming back
                self._final_k.pop(n, None)
                if n in self.gone_names and m.t > self._gone_at.get(n, math.inf):
                    # Declared lost by silence while its token lived on, and now it reports again: a
                    # return, as much as a token coming back (a killed process reports nothing more).
                    self.gone_names.discard(n)
                    self._returned.append(n)
        for ev in self.inbox.drain():
            n = self.name(ev.key)
            if ev.alive:
                self._pending.pop(n, None)
                self.leaving.pop(n, None)
                self._leaving_since.pop(n, None)
                if ev.t >= self._final_k.get(n, (0, -math.inf))[1]:
                    self._final_k.pop(n, None)   # a token declared after its final report: running again
                self._deleted_at.pop(n, None)
                was_away = n in self.absent or n in self.gone_names
                self.absent.pop(n, None)
                self.gone_names.discard(n)
                self.last_heard[n] = max(ev.t, self.last_heard.get(n, -math.inf))
                self.present.add(n)
                if was_away:
                    self._returned.append(n)
            elif n in self.present:
                self.present.discard(n)
                self._pending[n] = (ev.t, self._z.generation)
        now = self.clock()
        lost = []
        held = self._held = now < self._hold_until
        for n, (t_del, gen) in list(self._pending.items()):
            if now - t_del < GONE_GRACE or held:
                continue
            del self._pending[n]
            if self._z.stale or self._z.generation != gen:
                continue  # our own link dropped meanwhile: the replacement session reports afresh
            heard = self.last_heard.get(n, -math.inf)
            if n in self._final_k and k is not None:
                self.leaving[n] = (self._final_k[n][0], t_del, heard)
                self._leaving_since[n] = self._awake
            else:
                self._judge_delete(n, t_del, heard, now, lost)
                if n in lost and n not in self._final_k:
                    self._deleted_at[n] = t_del   # a final report that comes after this is said (late_finals)
        for n, (k_final, t_del, heard) in list(self.leaving.items()):
            # The world went on past the tick the process last knew: it left mid-run (SIGTERM, an
            # error), not because the run was over; that it said so first makes it no less gone.
            # In lockstep the clock may also never get there: the tick may be a stranger's (a final
            # report is as easy to forge as any), and the world waits at its barrier for this judge,
            # which would wait for the departed process.  So a departure the clock has not passed
            # while this judge looked on for lost_timeout is judged then, as a late process's silence
            # is.  Only time awake counts: a judge starved behind the run's last clock is not waiting
            # at a barrier, and must not take the agents that left at the end for losses.
            stood = self._awake - self._leaving_since.get(n, self._awake)
            if k is None or k > k_final or (self.lost_timeout > 0 and stood >= self.lost_timeout):
                del self.leaving[n]
                self._leaving_since.pop(n, None)
                self._judge_delete(n, t_del, heard, now, lost)
        for n, heard in list(self.absent.items()):
            if now - heard >= self.lost_timeout and not held:
                del self.absent[n]
                lost.append(n)
        for n in lost:
            self.declare_gone(n, now)
        return lost

    @property
    def holding(self) -> bool:
        """The last :meth:`update` gave no verdict by time: this judge was away (stopped, starved) just before.
        A role's own timeouts (the world's barrier) wait with it."""
        return self._held

    def _note_time_away(self) -> None:
        """If this judge has not looked for over JUDGE_AWAY s (stopped, starved), hold its verdicts by time.

        Its inboxes may not yet hold what arrived meanwhile: an absent process's return, a final report
        behind a DELETE.  So no DELETE or silence is judged for GONE_GRACE from now, and not before a later
        look, once the receiving thread has had the role's handling time to deliver the backlog.  A judge
        always that slow is not held twice in a row: it still judges, every other look.
        """
        now = self.clock()
        away = now - self._looked if self._looked is not None else 0.0
        self._looked = now
        if away <= JUDGE_AWAY:
            self._awake += away
        if away > JUDGE_AWAY and not self._held:
            self._hold_until = now + GONE_GRACE

    def _judge_delete(self, n: str, t_del: float, heard: float, now: float, lost: list[str]) -> None:
        """A DELETE after ``heard`` (the last sign of life): closed session (lost at once) or late process."""
        if t_del - heard < CLOSED_SILENCE and self.closed_grace > 0:
            self.absent[n] = now - self.lost_timeout + self.closed_grace
        elif t_del - heard < CLOSED_SILENCE or self.lost_timeout <= 0:
            lost.append(n)
        else:
            self.absent[n] = heard

    def declare_gone(self, name: str, now: float | None = None) -> None:
        """Record ``name`` as gone (also when the role judged it lost itself, e.g. silent at a barrier)."""
        now = self.clock() if now is None else now
        self.gone.append((name, now))
        self.gone_names.add(name)
        self._gone_at[name] = now

    def waited_for(self, name: str) -> bool:
        """Present, or missing but not (yet) declared gone: a lockstep barrier still waits for it."""
        return name in self.present or name in self.absent or name in self._pending or name in self.leaving

    def expect(self, names: Iterable[str]) -> None:
        """After a restart: each of ``names`` not present is judged as silent from now (lost after the timeout)."""
        now = self.clock()
        for n in names:
            if n not in self.present and n not in self.gone_names:
                self.absent.setdefault(n, now)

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
        spec = resolve_node_run(cfg)
        self.sc, self.seed = spec.scenario, spec.seed
        self.keys = Keys(run=cfg.run_id, root=cfg.root)
        self.grid = make_grid(self.sc)
        self.phi = make_importance(self.sc, self.grid)
        self.ctx = WireContext.from_scenario(self.sc)
        self.invalid = 0
        self.invalid_by: dict[str, int] = {}   # invalid by "kind/reason" (supcov.invalid)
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
        self.report_now: Callable[[], None] = lambda: None  # a stats report at once (set by serve)

    def resume_watch(self, k: int, saved_wall: float) -> None:
        """Judge ticks from the checkpoint's clock on: tick ``k`` as seen at wall time ``saved_wall`` (time.time()).

        A fresh watch would refuse the run's real clock as far ahead; one seeded with the checkpoint's
        tick as if seen now would refuse a realtime clock that moved on while this process was away.
        """
        away = max(0.0, time.time() - saved_wall)
        self.watch.saw_clock(k, time.monotonic() - away)

    def resumed_at(self, k: int) -> None:
        """A restored process says at once, in a stats report, the tick it resumes at (the launcher lists it)."""
        self.t, self.k = k * self.sc.run.dt, k
        self.report_now()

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
            other = payload_kind(payload, self.ctx.max_items)
            info = kind_of_key(self.keys, key)
            name = counter_key(info and info.kind,
                               reason_of(info.kind, payload, self.ctx.max_items) if info else "field")
            self.invalid_by[name] = self.invalid_by.get(name, 0) + 1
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

    def heartbeat(self, key: str, payload: bytes, now: float | None = None) -> NodeStats | None:
        """The report, if a sample on a watched process's stats key is a sign of life (an :class:`Alive` judge).

        Only a valid, plausible report of that process on its own key is (the codec refuses a
        report naming another process); anything else is counted like any bad input: by kind and
        reason in :attr:`invalid_by`, or in :attr:`implausible`.  ``now``: when it arrived (s, monotonic).
        """
        got = self.take(key, payload, now)
        return got[1] if got is not None and got[0] == "stats" else None

    def take(self, key: str, payload: bytes, now: float | None = None) -> tuple[str, Any] | None:
        """(kind, message) of a sample that decodes and is plausible (:meth:`decode`, :meth:`plausible`);
        None, counted, otherwise.  Every tick is judged against the newest clock before it is used: a
        forged message with k = 2^53 would otherwise look newer than every real one for the rest of the run.

        ``now`` is when the sample arrived (s, monotonic: the inbox's stamp), not when it is handled: a
        node behind its inbox judges each message, and each clock it accepts, at the time it came, so
        the clocks still queued do not make true reports from later look "far ahead" (default: now).
        """
        got = self.decode(key, payload)
        if got is None or not self.plausible(key, *got, now=now):
            return None
        return got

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
        ahead: a frozen process's report is old but still true, and one of tick 0 (made before
        the run's first tick) is true at any receiver.
        """
        now = time.monotonic() if now is None else now
        if kind == "stats" and obj.k == 0 and obj.t == 0.0:
            # A report made before the run's first tick (every process counts from tick 0) is true at any
            # receiver, also at the world before it has published tick 0 (its watch allows nothing ahead):
            # refusing it counted every process that came up a second before the world as implausible.
            return True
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

    def state_dir(self):
        """This process's :class:`~supcov.checkpoint.StateDir` under ``--state-dir``, or None without one."""
        if self.cfg.state_dir is None:
            return None
        from supcov.checkpoint import Identity, StateDir, scenario_sha

        return StateDir(self.cfg.state_dir, Identity(run_id=self.cfg.run_id, role=self.role, name=self.name,
                                                     scenario_sha=scenario_sha(self.sc.source), seed=self.seed,
                                                     strategy=self.cfg.strategy, mode=self.cfg.mode,
                                                     wire_schema=wire.SCHEMA_VERSION))

    def counters(self) -> dict:
        """What a checkpoint keeps of this process's counts, so a restarted process counts on."""
        out = {n: getattr(self, n) for n in ("invalid", "dropped", "misses", "implausible")}
        out["invalid_by"] = dict(self.invalid_by)
        return out

    def restore_counters(self, c: dict) -> None:
        for n, v in c.items():
            setattr(self, n, dict(v) if n == "invalid_by" else v)

    def checkpoint(self, outs: dict, **state: Any) -> dict:
        """A role's checkpoint: its own ``state`` plus what every role keeps: the counters, the wall
        time (``time.time()`` s, for :meth:`resume_watch`) and each publisher's sequence number and last
        payload (``outs``: name → :class:`Out`), so that a restarted process counts and numbers on."""
        return {**state, "counters": self.counters(), "wall": time.time(),
                "outs": {name: o.snapshot() for name, o in outs.items()}}

    def restore_checkpoint(self, st: dict, out: Callable[[Any], "Out"]) -> None:
        """The counters and publishers of :meth:`checkpoint`'s ``st``; ``out(name)`` is the Out saved as ``name``."""
        self.restore_counters(st["counters"])
        for name, snap in st["outs"].items():
            out(name).restore(snap)

    def stats(self, final: bool) -> NodeStats:
        return NodeStats(t=self.t, k=self.k, role=self.role, name=self.name, invalid=self.invalid,
                         dropped=self.dropped, deadline_misses=self.misses, final=final,
                         implausible=self.implausible, invalid_by=dict(self.invalid_by))

    def alive_names(self) -> set[str]:
        """Liveliness name of every process the run expects: world, supervisors, agents."""
        out = {"world"}
        for t in self.sc.teams:
            out.add(supervisor_name(t.name))
            out.update(agent_name(t.name, i) for i in range(t.size))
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
            # Imported here: the certificate module pulls in cryptography (~0.1 s and several MB per
            # process), which only a secure run needs.
            from supcov.security.certs import identity_of_node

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
            # Heartbeats go ahead of the data (Zenoh queues each priority apart): a receiver whose link is
            # backlogged with poses still hears who is alive, and hears a final report about when the
            # token's DELETE (which Zenoh sends ahead of all data) arrives rather than seconds after it.
            stats_out = Out(z, rt.keys.stats(role, name), priority=STATS_PRIORITY)
            rt.report_now = lambda: stats_out.send(rt.stats(final=False))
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


# ---------------------------------------------------------------------------
# The node loops' shared parts: hand what arrived to a handler, notice a stall, keep a period.

# How long a loop waits for a message before it looks at its clocks again (stall warnings,
# liveliness, a silent world): s of wall time.
POLL = 0.25


async def pump(inbox: Inbox, handle: Callable[[Message], None], timeout: float = POLL) -> bool:
    """Wait up to ``timeout`` s for messages and hand each, oldest first, to ``handle``.

    Returns whether any came.  Everything queued is taken at once: one wake-up of the loop
    serves a whole burst (a tick's state, guidance, patch and clock arrive together).
    """
    if not await inbox.wait(timeout=timeout):
        return False
    for m in inbox.drain():
        handle(m)
    return True


class Stall:
    """Time without progress, for "still waiting" warnings (s of monotonic wall time).

    :meth:`progress` restarts the count; :meth:`due` says whether ``after`` s have passed
    since then (or since the last warning it allowed) and, when so, restarts the count too,
    so a long stall is reported once per ``after`` s; ``once=True`` reports it only once
    until the next progress.
    """

    def __init__(self, after: float, *, once: bool = False, clock: Callable[[], float] = time.monotonic):
        self.after, self.once, self.clock = after, once, clock
        self.since = clock()
        self._warned = False

    def progress(self) -> None:
        self.since = self.clock()
        self._warned = False

    @property
    def waited(self) -> float:
        return self.clock() - self.since

    def due(self) -> bool:
        if self._warned or self.waited <= self.after:
            return False
        if self.once:
            self._warned = True
        else:
            self.since = self.clock()
        return True


class Ticker:
    """The realtime loop's period on the event loop's clock: wait out each period, catch up after overruns.

    Created at the start of the loop (the first period ends ``period`` s later).
    :meth:`wait_period` hands everything that arrives until the period's deadline to
    ``handle`` (and, when called after the deadline, what is queued by then); :meth:`overran` counts the periods the caller overran and, when it was more
    than one, starts afresh from now rather than run a burst of late periods back to back.
    """

    def __init__(self, period: float):
        self.period = period
        self._loop = asyncio.get_running_loop()
        self.deadline = self._loop.time()

    async def wait_period(self, inbox: Inbox, handle: Callable[[Message], None]) -> None:
        self.deadline += self.period
        while (left := self.deadline - self._loop.time()) > 0:
            await pump(inbox, handle, left)
        # A caller back after the deadline (it overran its period, or its process got no CPU) still
        # takes what is queued: those messages came in time, it is the caller that is late. Without
        # this a starved world found its deadline passed, handled none of the commands waiting in its
        # inbox, counted every agent as a miss and dropped their commands as stale the period after.
        for m in inbox.drain():
            handle(m)

    def overran(self) -> int:
        """Whole periods lost since the deadline (0 when on time or less than one period late)."""
        behind = self._loop.time() - self.deadline
        if behind <= self.period:
            return 0
        self.deadline = self._loop.time()
        return int(behind // self.period)
