"""The ceiling of the process design: a run's processes with roles that only exchange its messages.

``supcov bench ceiling`` starts, for a scenario, the same processes as ``supcov run`` — a launcher
hosting the Zenoh router, a fork server, the recorder, one supervisor, N agents and the world, each
its own asyncio process with its own Zenoh client session — on the same key expressions, with the
same publishers (reliable, congestion control BLOCK), the same subscriptions (the run's access plan,
:func:`supcov.security.acl.plan`, which a test holds equal to the real nodes'), liveliness tokens,
wake-up rules (:class:`~supcov.zenoh_io.Inbox` ``wake_at`` and quiet keys) and a stats report a
second.  But each role does nothing beyond the message pattern of its real counterpart:

* lockstep: the world puts clock(k) and every state(k), then waits for every pose(k) and the
  supervisor's status(k); an agent answers state(k) with pose(k) once its guidance of tick k−1 is
  in; the supervisor answers the poses of tick k with its pose, every guidance and its status;
* realtime: the world puts clock(k) and the states at the start of each period (``Ticker``, as the
  real world) and counts, at its end, every agent whose pose(k) has not arrived plus one per period
  it overran — the real world's deadline misses; agents answer the newest state at once; the
  supervisor steps at the end of each period on the newest clock;
* the recorder takes every message on one wildcard subscription (on a thread of its own, as the
  plain recorder) and counts it: nothing is written; the launcher hosts the router and takes the
  clock, statuses and stats as the real one does for its progress line.

What is put is a real run's payloads (:func:`templates_from_recording`: a recording of the same
scenario), each key cycling through a few of its recorded payloads so that the sizes follow the
real run's.  Two variants:

* ``null``: no codec at all.  A payload is its template with the tick, time and sequence number
  written in place (msgpack fixed-width fields at fixed offsets, :class:`Template`: a few bytes
  longer than the real payload); a receiver counts what arrives and reads nothing but, in realtime,
  the 4 bytes of a pose's tick (the world's misses need it);
* ``codec``: every received message is decoded and validated with :func:`supcov.wire.decode_sample`
  and every sent one encoded with :func:`supcov.wire.encode` (the template's message with the tick's
  time and tick): the real codec's work, still no control, planning, plausibility or recording.

Each process writes what it sent and received per key to ``counts/<identity>.json`` of its run
folder when it ends: the bench compares that with the real run's recording.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import os
import signal
import struct
import sys
import time
from pathlib import Path
from typing import Any

import msgpack

VARIANTS = ("null", "codec")
# Written in place of a template's fields, then overwritten per put: int32 for the tick (−1 before the
# first tick), uint32 for the sequence number, float64 for the time.  Values msgpack packs at those widths.
_K_MARK, _SEQ_MARK, _T_MARK = -0x5ABCDEF1, 0xA5BCDEF1, 1.2345678901234567e300
STALL_LIMIT = 120.0   # s without progress after which a ceiling role gives up (exit status 3): a broken pattern
POLL = 0.25           # s, as supcov.node.POLL: the longest wait before a role looks at its clocks again
STATS_PERIOD = 1.0    # s between stats reports, as NodeConfig.stats_period
# Short names of the roles as the fork server's children are known in /proc/<pid>/comm (supcov-<word>).
COMM_WORD = {"world": "world", "agent": "agent", "supervisor": "supervisor", "recorder": "record"}


class Template:
    """One recorded payload, put again with another tick, time and sequence number.

    ``null``: the msgpack map re-packed with marker values at fixed widths, and those bytes
    overwritten per put (:meth:`payload`); ``codec``: the decoded message (:attr:`message`), encoded
    per put with its time and tick replaced.
    """

    def __init__(self, payload: bytes, *, done: bool = False):
        m = msgpack.unpackb(payload, raw=False)
        if not isinstance(m, dict) or not {"t", "k", "seq"} <= m.keys():
            raise ValueError("a template must be a message map with t, k and seq")
        m.update(t=_T_MARK, k=_K_MARK, seq=_SEQ_MARK)
        if done:
            m["done"] = True   # the world's last clock
        raw = msgpack.packb(m, use_bin_type=True)
        self.raw = raw
        self.t_off = raw.index(struct.pack(">Bd", 0xCB, _T_MARK)) + 1
        self.k_off = raw.index(struct.pack(">Bi", 0xD2, _K_MARK)) + 1
        self.seq_off = raw.index(struct.pack(">BI", 0xCE, _SEQ_MARK)) + 1
        self.recorded = payload
        self.message: Any = None   # codec: the decoded template (see :meth:`decode_with`)

    def payload(self, t: float, k: int, seq: int) -> bytes:
        buf = bytearray(self.raw)
        struct.pack_into(">d", buf, self.t_off, t)
        struct.pack_into(">i", buf, self.k_off, k)
        struct.pack_into(">I", buf, self.seq_off, seq)
        return bytes(buf)

    def decode_with(self, keys, key: str, ctx) -> None:
        from supcov import wire

        _, self.message, _ = wire.decode_sample(keys, key, self.recorded, ctx)


def tick_of(payload: bytes, k_off: int) -> int:
    """The tick a null-variant payload carries (its int32 field at ``k_off``)."""
    return struct.unpack_from(">i", payload, k_off)[0]


def templates_from_recording(mcap: Path, cycle: int = 8) -> dict[str, dict[str, Any]]:
    """:func:`templates_from_messages` of a recording (``supcov run``'s ``run.mcap``)."""
    from supcov.mcap_io import read_metadata, read_records

    meta = read_metadata(mcap).get("supcov", {})
    prefix = f"{meta.get('root', 'supcov')}/{meta.get('run_id', 'run')}/"
    return templates_from_messages(((r.key, r.payload) for r in read_records(mcap)), prefix, cycle)


def templates_from_messages(messages, prefix: str, cycle: int = 8) -> dict[str, dict[str, Any]]:
    """Per key below ``prefix`` (``world/clock``, ``agent/t0/0/pose``, ...) of (key, payload) pairs in the order
    they were put: its first payload and up to ``cycle`` payloads spread evenly over the rest of the run, in
    order.  Exact repeats (a republished message: same sequence number) are left out, and ``count`` says how
    many distinct ones the run put on the key."""
    seen: dict[str, set[int]] = {}
    by_key: dict[str, list[bytes]] = {}
    for key, payload in messages:
        if not key.startswith(prefix):
            continue
        rel = key[len(prefix):]
        seq = msgpack.unpackb(payload, raw=False).get("seq")
        if seq in seen.setdefault(rel, set()):
            continue
        seen[rel].add(seq)
        by_key.setdefault(rel, []).append(payload)
    out = {}
    for rel, payloads in by_key.items():
        rest = payloads[1:] or payloads
        step = max(1, len(rest) // cycle)
        out[rel] = {"first": payloads[0], "cycle": rest[::step][:cycle], "count": len(payloads)}
    return out


# --------------------------------------------------------------------------- one ceiling role process

class Role:
    """What every ceiling role shares: the plan, a Zenoh session, counted sends and receipts, stats."""

    def __init__(self, plan: dict, ident: str, z, keys, ctx):
        self.plan, self.ident, self.z, self.keys, self.ctx = plan, ident, z, keys, ctx
        me = plan["processes"][ident]
        self.me = me
        self.codec = plan["variant"] == "codec"
        self.mode = plan["mode"]
        self.dt = plan["dt"]
        self.K = plan["ticks"] - 1          # the world runs ticks 0 … K, then a last clock with done
        self.sent: dict[str, int] = {}
        self.received: dict[str, int] = {}
        self.decode_errors = 0
        self.misses = 0
        self.seq: dict[str, int] = {}
        self.pubs: dict[str, Any] = {}
        self.templates: dict[str, tuple[Template, list[Template]]] = {}
        for key in me["publishes"]:
            if key == me["stats"]:
                continue   # reported by :meth:`report`, as every node does
            rel = key[len(keys.prefix) + 1:]
            tpl = plan["templates_loaded"].get(rel)
            if tpl is None:
                continue   # a key the real run never put on (a patch of its own, a single team's exchange)
            first = Template(tpl["first"])
            cycle = [Template(p) for p in tpl["cycle"]]
            if self.codec:
                for t in (first, *cycle):
                    t.decode_with(keys, key, ctx)
            self.templates[key] = (first, cycle)
            self.pubs[key] = z.publisher(key)
            self.seq[key] = 0
        self.stats_key = me["stats"]
        self._done: dict[str, Template] = {}
        self._k_offs: dict[str, int] = {}
        self.cpu_first: tuple[int, float] | None = None   # (tick, process CPU s) at this role's first tick
        self.cpu_last: tuple[int, float] | None = None    # and at its newest

    def _listen(self):
        """An inbox that every key this process reads in the real run feeds (its Zenoh callbacks)."""
        from supcov.zenoh_io import Inbox

        inbox = Inbox()
        for key in self.me["reads"]:
            self.z.subscribe(key, inbox.on_sample)
        return inbox

    # --- puts -------------------------------------------------------------------
    def put(self, key: str, t: float, k: int, *, first: bool = False, done: bool | None = None) -> None:
        """Put ``key``'s template for tick ``k`` (time ``t``): its first payload, or the tick's of its cycle."""
        tf, cycle = self.templates[key]
        tpl = tf if first else cycle[k % len(cycle)]
        seq = self.seq[key]
        if self.codec:
            from supcov import wire

            msg = dataclasses.replace(tpl.message, t=t, k=k, **({} if done is None else {"done": done}))
            payload = wire.encode(msg, seq)
        else:
            if done:
                if key not in self._done:
                    self._done[key] = Template(tpl.raw, done=True)
                tpl = self._done[key]
            payload = tpl.payload(t, k, seq)
        self.pubs[key].put(payload)
        self.seq[key] = seq + 1
        self.sent[key] = self.sent.get(key, 0) + 1

    def stats_payload(self, t: float, k: int, final: bool) -> bytes:
        from supcov import wire
        from supcov.messages import NodeStats

        role, _, name = self.me["node"].partition("/")
        seq = self.seq.get(self.stats_key, 0)
        self.seq[self.stats_key] = seq + 1
        return wire.encode(NodeStats(t=t, k=k, role=role, name=name, invalid=self.decode_errors, dropped=0,
                                     deadline_misses=self.misses, final=final), seq)

    async def report(self, stop: asyncio.Event, progress) -> None:
        """A stats report every second, as every node sends (at its priority); stop when the launcher (the
        parent) is gone."""
        from supcov.node import STATS_PRIORITY

        pub = self.z.publisher(self.stats_key, priority=STATS_PRIORITY)
        self._stats_pub = pub
        parent = self.plan.get("parent_pid")
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), STATS_PERIOD)
            except asyncio.TimeoutError:
                k = progress()
                pub.put(self.stats_payload(k * self.dt, k, False))
                self.sent[self.stats_key] = self.sent.get(self.stats_key, 0) + 1
                if parent is not None and os.getppid() != parent:
                    stop.set()

    def final_stats(self, k: int) -> None:
        from supcov.node import STATS_PRIORITY

        pub = getattr(self, "_stats_pub", None) or self.z.publisher(self.stats_key, priority=STATS_PRIORITY)
        pub.put(self.stats_payload(k * self.dt, k, True))
        self.sent[self.stats_key] = self.sent.get(self.stats_key, 0) + 1

    # --- receipts ---------------------------------------------------------------
    def take(self, key: str, payload: bytes) -> Any:
        """Count a received message; codec: decode and validate it (None for a refused one, counted)."""
        self.received[key] = self.received.get(key, 0) + 1
        if not self.codec:
            return None
        from supcov import wire

        try:
            return wire.decode_sample(self.keys, key, payload, self.ctx)[1]
        except wire.WireError:
            self.decode_errors += 1
            return None

    def mark(self, k: int) -> None:
        """This role's part of tick ``k`` is done: the CPU of the process (every thread) between its first and
        its last tick, over the ticks between, is its CPU per tick (startup and shutdown left out)."""
        if 0 <= k <= self.K:
            now = (k, time.process_time())
            if self.cpu_first is None:
                self.cpu_first = now
            self.cpu_last = now

    def cpu_ms_per_tick(self) -> float:
        if self.cpu_first is None or self.cpu_last is None or self.cpu_last[0] <= self.cpu_first[0]:
            return math.nan
        return (self.cpu_last[1] - self.cpu_first[1]) / (self.cpu_last[0] - self.cpu_first[0]) * 1e3

    def tick(self, key: str, payload: bytes, obj: Any) -> int:
        """The tick of a received message: the decoded one's (codec), or the 4 bytes at its template's offset
        (null: every payload of a key is its template with the tick written in place, see :class:`Template`)."""
        if obj is not None:
            return obj.k
        if self.codec:
            return -1   # refused by the codec (counted)
        off = self._k_offs.get(key)
        if off is None:
            tpl = plan_template(self.plan, self.keys, key)
            off = self._k_offs[key] = tpl.k_off if tpl is not None else -1
        return tick_of(payload, off) if off >= 0 else -1

    def counts(self) -> dict:
        return {"identity": self.ident, "sent": self.sent, "received": self.received,
                "decode_errors": self.decode_errors, "misses": self.misses, "cpu_ms_per_tick": self.cpu_ms_per_tick(),
                "cpu_ticks": (self.cpu_last[0] - self.cpu_first[0]) if self.cpu_first and self.cpu_last else 0}


class Tokens:
    """The run's liveliness tokens as a watching role sees them (the real ``Alive``'s watch, without its judging)."""

    def __init__(self, z, keys):
        from supcov.zenoh_io import LivelinessInbox

        self.prefix = keys.alive("")
        self.inbox = LivelinessInbox()
        self.present: set[str] = set()
        self.ever: set[str] = set()   # every name seen present at some time
        z.watch_liveliness(self.prefix + "**", self.inbox.on_appeared, self.inbox.on_gone, history=True)

    def update(self) -> set[str]:
        for ev in self.inbox.drain():
            name = ev.key[len(self.prefix):]
            (self.present.add if ev.alive else self.present.discard)(name)
            if ev.alive:
                self.ever.add(name)
        return self.present

    async def wait_for(self, names: set[str], timeout: float, stop: asyncio.Event) -> bool:
        deadline = time.monotonic() + timeout
        while not names <= self.update():
            if stop.is_set() or time.monotonic() > deadline:
                return False
            await self.inbox.wait(timeout=POLL)
        return True


class Stalled(Exception):
    """No progress for :data:`STALL_LIMIT` s: the message pattern is broken (a message never came)."""


class _Progress:
    def __init__(self, limit: float = STALL_LIMIT):
        self.since = time.monotonic()
        self.limit = limit

    def made(self) -> None:
        self.since = time.monotonic()

    def check(self, what: str) -> None:
        if time.monotonic() - self.since > self.limit:
            raise Stalled(f"no progress for {self.limit:g} s: {what}")


async def _pump(inbox, handle, timeout: float = POLL) -> bool:
    if not await inbox.wait(timeout=timeout):
        return False
    for m in inbox.drain():
        handle(m.key, m.payload)
    return True


class World(Role):
    def __init__(self, *a):
        super().__init__(*a)
        keys = self.keys
        self.inbox = self._listen()
        self.inbox.set_quiet(frozenset({keys.clock()}))
        self.tokens = Tokens(self.z, keys)
        self.clock_key = keys.clock()
        self.state_keys = [k for k in self.me["publishes"] if k.endswith("/state")]
        self.pose_keys = [k for k in self.me["reads"] if k.endswith("/pose")]
        self.status_keys = [k for k in self.me["reads"] if k.endswith("/status")]
        self.pose_k = {k: -1 for k in self.pose_keys}     # newest pose tick per agent
        self.status_k = {k: -2 for k in self.status_keys}  # newest status tick per team (the first is of −1)
        self.k = 0
        self.z.declare_token(keys.alive("world"))

    def handle(self, key: str, payload: bytes) -> None:
        obj = self.take(key, payload)
        if key in self.pose_k:
            self.pose_k[key] = max(self.pose_k[key], self.tick(key, payload, obj))
        elif key in self.status_k:
            self.status_k[key] = max(self.status_k[key], self.tick(key, payload, obj))

    def publish_tick(self) -> None:
        t = self.k * self.dt
        self.put(self.clock_key, t, self.k)
        for key in self.state_keys:
            self.put(key, t, self.k)

    def missing(self) -> int:
        """Messages tick k still waits for: a pose per agent, a status per team (of tick k or later)."""
        k = self.k
        return sum(1 for j in self.pose_k.values() if j < k) + sum(1 for j in self.status_k.values() if j < k)

    async def run(self, stop: asyncio.Event) -> int:
        expected = set(self.plan["alive"]) - {"world"}
        if not await self.tokens.wait_for(expected, self.plan["startup_timeout"], stop):
            return 0 if stop.is_set() else 3
        progress = _Progress(self.plan.get("stall_limit", STALL_LIMIT))
        if self.mode == "lockstep":
            while not stop.is_set():
                self.publish_tick()
                while (left := self.missing()) > 0:
                    if stop.is_set():
                        return 0
                    self.inbox.wake_at = max(1, left)
                    if await _pump(self.inbox, self.handle):
                        progress.made()
                    progress.check(f"tick {self.k} waits for {left} poses and statuses")
                self.mark(self.k)
                if self.k >= self.K:
                    break
                self.k += 1
        else:
            from supcov.node import Ticker

            ticker = Ticker(self.dt / self.plan["speed"])
            self.inbox.wake_at = math.inf
            while not stop.is_set():
                self.publish_tick()
                await ticker.wait_period(self.inbox, lambda m: self.handle(m.key, m.payload))
                self.misses += sum(1 for k in self.pose_k.values() if k < self.k)
                self.misses += ticker.overran()
                self.mark(self.k)
                if self.k >= self.K:
                    break
                self.k += 1
        self.put(self.clock_key, self.k * self.dt, self.k, done=True)
        return 0


def plan_template(plan: dict, keys, key: str) -> Template | None:
    tpl = plan["templates_loaded"].get(key[len(keys.prefix) + 1:])
    return Template(tpl["first"]) if tpl else None


class Agent(Role):
    def __init__(self, *a):
        super().__init__(*a)
        keys = self.keys
        self.inbox = self._listen()
        self.clock_key = keys.clock()
        self.state_key = next(k for k in self.me["reads"] if k.endswith("/state"))
        self.guidance_key = next(k for k in self.me["reads"] if k.endswith("/guidance"))
        self.pose_key = next(k for k in self.me["publishes"] if k.endswith("/pose"))
        others = frozenset(k for k in self.me["reads"] if k not in (self.state_key, self.clock_key))
        # As the real agent: the clock never wakes it, the supervisor's messages only while a state waits.
        self._quiet_waiting = frozenset({self.clock_key})
        self._quiet_idle = frozenset({self.clock_key, *others})
        self.clocks = 0
        self.newest_state = -1
        self.guidance_k = -2   # newest guidance tick (the first is of tick −1)
        self.superseded = 0    # states never answered: a newer one came first
        self.answered = -1
        self.done = False
        team, idx = self.me["node"].split("/", 1)[1].split("/")
        self.z.declare_token(keys.alive("agent", team, int(idx)))

    def handle(self, key: str, payload: bytes) -> None:
        obj = self.take(key, payload)
        if key == self.state_key:
            k = self.tick(key, payload, obj)
            if self.answered < self.newest_state < k:
                self.superseded += 1   # realtime: a newer state came before this one was answered (as the real agent drops it)
            self.newest_state = max(self.newest_state, k)
        elif key == self.guidance_key:
            self.guidance_k = max(self.guidance_k, self.tick(key, payload, obj))
        elif key == self.clock_key:
            self.clocks += 1
            self.done = self.done or (obj.done if obj is not None else self.clocks >= self.K + 2)

    def ready(self) -> bool:
        if self.newest_state <= self.answered:
            return False
        # Lockstep: state(k) is answered once the guidance of tick k−1 is in (the first one is of tick −1).
        return self.mode == "realtime" or self.guidance_k >= self.newest_state - 1

    async def run(self, stop: asyncio.Event) -> int:
        progress = _Progress(self.plan.get("stall_limit", STALL_LIMIT))
        while not stop.is_set() and not self.done:
            waiting = self.newest_state > self.answered
            self.inbox.set_quiet(self._quiet_waiting if waiting else self._quiet_idle)
            if await _pump(self.inbox, self.handle):
                progress.made()
            if self.ready():
                k = self.newest_state
                self.put(self.pose_key, k * self.dt, k)
                self.answered = k
                self.mark(k)
            progress.check(f"agent at tick {self.answered + 1}")
        return 0

    def counts(self) -> dict:
        return {**super().counts(), "superseded": self.superseded}


class Supervisor(Role):
    def __init__(self, *a):
        super().__init__(*a)
        keys = self.keys
        self.inbox = self._listen()
        self.clock_key = keys.clock()
        if self.mode == "lockstep":
            self.inbox.set_quiet(frozenset({self.clock_key}))
        self.tokens = Tokens(self.z, keys)
        self.pose_keys = [k for k in self.me["reads"] if k.endswith("/pose")]
        self.pose_k = {k: -1 for k in self.pose_keys}   # newest pose tick per agent
        self.clocks, self.clock_k, self.done = 0, -1, False
        # What it puts per step, in the real node's order: its pose, each agent's guidance (carrying the pose
        # and the patch), its status.
        pub = self.me["publishes"]
        self.outputs = ([k for k in pub if k.endswith("/pose")] + [k for k in pub if k.endswith("/guidance")]
                        + [k for k in pub if k.endswith("/status")])
        self.outputs = [k for k in self.outputs if k in self.templates]
        team = self.me["node"].split("/", 1)[1]
        self.z.declare_token(keys.alive("supervisor", team))
        self.k = 0

    def handle(self, key: str, payload: bytes) -> None:
        obj = self.take(key, payload)
        if key in self.pose_k:
            self.pose_k[key] = max(self.pose_k[key], self.tick(key, payload, obj))
        elif key == self.clock_key:
            self.clocks += 1
            self.clock_k = max(self.clock_k, self.tick(key, payload, obj))
            self.done = self.done or (obj.done if obj is not None else self.clocks >= self.K + 2)

    def step(self, k: int, *, first: bool = False) -> None:
        for key in self.outputs:
            self.put(key, k * self.dt, k, first=first)

    async def run(self, stop: asyncio.Event) -> int:
        expected = set(self.plan["supervisor_waits"][self.ident])
        if not await self.tokens.wait_for(expected, self.plan["startup_timeout"], stop):
            return 0 if stop.is_set() else 3
        self.step(-1, first=True)
        progress = _Progress(self.plan.get("stall_limit", STALL_LIMIT))
        if self.mode == "lockstep":
            while not stop.is_set() and not self.done:
                left = sum(1 for j in self.pose_k.values() if j < self.k)
                self.inbox.wake_at = max(1, left)
                if await _pump(self.inbox, self.handle):
                    progress.made()
                if self.k <= self.K and all(j >= self.k for j in self.pose_k.values()):
                    self.step(self.k)
                    self.mark(self.k)
                    self.k += 1
                progress.check(f"supervisor at tick {self.k}")
        else:
            from supcov.node import Ticker

            ticker = Ticker(self.dt / self.plan["speed"])
            self.inbox.wake_at = math.inf
            last = -1
            while not stop.is_set() and not self.done:
                await ticker.wait_period(self.inbox, lambda m: self.handle(m.key, m.payload))
                if self.clock_k > last and not self.done:
                    self.step(self.clock_k)
                    self.mark(self.clock_k)
                    last = self.k = self.clock_k
                self.misses += ticker.overran()
        return 0


class Recorder(Role):
    """Every message of the run on one wildcard subscription (its own thread, as the plain recorder), counted."""

    def __init__(self, *a):
        super().__init__(*a)
        from supcov.zenoh_io import Inbox

        keys = self.keys
        self.control = Inbox()
        self.clock_key = keys.clock()
        self.stats_prefix = keys.stats("")
        self.clock_times: list[float] = []   # wall time (s) each clock arrived: the run's tick rate
        self.tokens = Tokens(self.z, keys)
        self.z.subscribe(keys.everything, self._on_sample, direct=False)
        self.z.declare_token(keys.alive("recorder"))
        self.world_done = False
        self.clocks = 0

    def _on_sample(self, key: str, payload: bytes) -> None:
        """Zenoh's thread: count (the real recorder enqueues for its writer thread), and hand on clocks and stats."""
        self.received[key] = self.received.get(key, 0) + 1
        if key == self.clock_key:
            self.clock_times.append(time.time())
            self.mark(len(self.clock_times) - 1)
        if key == self.clock_key or key.startswith(self.stats_prefix):
            self.control.on_sample(key, payload)

    def _handle_control(self) -> None:
        for m in self.control.drain():
            obj = None
            if self.codec:
                from supcov import wire

                try:
                    obj = wire.decode_sample(self.keys, m.key, m.payload, self.ctx)[1]
                except wire.WireError:
                    self.decode_errors += 1
            if m.key == self.clock_key:
                self.clocks += 1
                self.world_done = self.world_done or (obj.done if obj is not None else self.clocks >= self.K + 2)

    async def run(self, stop: asyncio.Event) -> int:
        self.control.wake_at = math.inf
        while not stop.is_set():
            present = self.tokens.update()
            if "world" in self.tokens.ever and "world" not in present:
                break   # the world ended the run (or failed: then there is nothing more to count either)
            await self.control.wait(timeout=0.5)
            self._handle_control()
        deadline = time.monotonic() + 5.0
        while (self.tokens.update() - {"recorder"}) and time.monotonic() < deadline and not stop.is_set():
            await self.control.wait(timeout=0.1)
            self._handle_control()
        return 0

    def counts(self) -> dict:
        # What it received is what the recorder of a real run records; the clocks' arrival times give the rate.
        return {**super().counts(), "clock_times": self.clock_times}


ROLE_CLASSES = {"world": World, "agent": Agent, "supervisor": Supervisor, "recorder": Recorder}


def _load_plan(path: str) -> dict:
    plan = json.loads(Path(path).read_text(encoding="utf-8"))
    raw = msgpack.unpackb(Path(plan["templates"]).read_bytes(), raw=False)
    plan["templates_loaded"] = raw
    return plan


def _set_comm(word: str) -> None:
    try:
        with open("/proc/self/comm", "w") as fh:
            fh.write(f"supcov-{word}"[:15])
    except OSError:
        pass


async def _serve(plan: dict, ident: str, cls: type | None = None, *, signals: bool = True) -> int:
    """One ceiling role from start to end: its session, the role (``cls``: the role's class by default), its
    stats reports, and its counts written to ``counts/<ident>.json`` of the run folder."""
    from supcov.keys import Keys
    from supcov.scenario import load_scenario
    from supcov.wire import WireContext
    from supcov.zenoh_io import ZenohArgs, ZenohNode, install_stop_signals, make_config

    keys = Keys(run=plan["run_id"], root=plan["root"])
    ctx = WireContext.from_scenario(load_scenario(plan["scenario"]))
    stop = asyncio.Event()
    handlers = install_stop_signals(asyncio.get_running_loop(), stop) if signals else None
    role_name = plan["processes"][ident]["node"].split("/", 1)[0]
    try:
        z = ZenohNode(make_config(ZenohArgs(mode="client", connect=[plan["endpoint"]], lease_ms=plan["lease_ms"])))
        if not await z.start_waiting(plan["startup_timeout"], stop=stop):
            return 0
        async with z:
            role = (cls or ROLE_CLASSES[role_name])(plan, ident, z, keys, ctx)
            tick = (lambda: getattr(role, "k", 0))
            reporter = asyncio.create_task(role.report(stop, tick))
            try:
                status = await role.run(stop)
            except Stalled as exc:
                print(f"supcov ceiling {ident}: {exc}", file=sys.stderr, flush=True)
                status = 3
            finally:
                reporter.cancel()
                role.final_stats(tick())
            out = Path(plan["run_dir"]) / "counts" / f"{ident}.json"
            out.write_text(json.dumps(role.counts()), encoding="utf-8")
            return status
    finally:
        if handlers is not None:
            handlers.remove()


def role_main(argv: list[str]) -> int:
    """``python -m supcov.app.cli ceiling-role PLAN IDENTITY``: one ceiling role process (the bench starts it)."""
    if len(argv) != 2:
        print("usage: supcov ceiling-role PLAN.json IDENTITY (started by `supcov bench ceiling`)", file=sys.stderr)
        return 2
    try:
        plan = _load_plan(argv[0])
        ident = argv[1]
        role = plan["processes"][ident]["node"].split("/", 1)[0]
    except (OSError, ValueError, KeyError) as exc:
        print(f"supcov ceiling-role: bad plan {argv[0]!r} or identity {argv[1]!r}: {exc}", file=sys.stderr)
        return 2
    _set_comm(COMM_WORD[role])
    plan["parent_pid"] = os.getppid()
    try:
        return asyncio.run(_serve(plan, ident))
    except KeyboardInterrupt:
        return 130


# --------------------------------------------------------------------------- the ceiling's launcher

async def _launch(plan_path: Path, timeout: float) -> int:
    """As ``supcov run``'s launcher: a fork server (started first), the router in this process, the roles
    forked in the real launcher's order (recorder, supervisors, agents, world) into one process group; this
    process's own session takes the clock, statuses and stats and watches the tokens, as the real one does."""
    from supcov.app.forkserver import ForkServer
    from supcov.keys import Keys
    from supcov.scenario import load_scenario
    from supcov.wire import WireContext
    from supcov.zenoh_io import Inbox, ZenohArgs, ZenohNode, make_config, open_router

    plan = json.loads(plan_path.read_text(encoding="utf-8"))
    run_dir = Path(plan["run_dir"])
    logs = run_dir / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    (run_dir / "counts").mkdir(exist_ok=True)
    server = await ForkServer.start(logs / "forkserver.log", dict(os.environ), plan["scenario"])
    keys = Keys(run=plan["run_id"], root=plan["root"])
    ctx = WireContext.from_scenario(load_scenario(plan["scenario"]))
    procs: list = []
    try:
        with open_router(args=ZenohArgs(lease_ms=plan["lease_ms"])) as router:
            plan["endpoint"] = router.endpoint
            plan_path.write_text(json.dumps(plan), encoding="utf-8")
            if not await server.ready(60.0):
                print(f"supcov ceiling: the fork server did not get ready ({server.log_path})", file=sys.stderr)
                return 1
            me = {"node": "launcher", "publishes": [], "reads": plan["processes"]["launcher"]["reads"],
                  "stats": ""}
            with ZenohNode(make_config(ZenohArgs(mode="client", connect=[router.endpoint],
                                                 lease_ms=plan["lease_ms"])), direct=False) as z:
                counter = Role({**plan, "processes": {"launcher": me}, "templates_loaded": {}}, "launcher", z, keys,
                               ctx)
                inbox = Inbox()
                for key in me["reads"]:
                    z.subscribe(key, inbox.on_sample)
                tokens = Tokens(z, keys)
                order = [i for i in plan["processes"] if i != "launcher"]
                pgid = 0
                for ident in order:
                    argv = ["ceiling-role", str(plan_path), ident]
                    p = await server.spawn(argv, logs / f"{ident}.log", "wb", pgid)
                    if p is None:
                        print(f"supcov ceiling: the fork server would not fork {ident}", file=sys.stderr)
                        return 1
                    procs.append(p)
                    pgid = pgid or p.pid
                deadline = time.monotonic() + timeout
                while any(p.returncode is None for p in procs):
                    failed = [i for i, p in zip(order, procs) if p.returncode not in (None, 0)]
                    if failed:
                        # As the real launcher: a process that failed ends the run (the others would wait for it).
                        print(f"supcov ceiling: {', '.join(failed)} failed (logs in {logs}); stopping the run",
                              file=sys.stderr)
                        await _stop(procs)
                        return 1
                    if await inbox.wait(timeout=0.2):
                        for m in inbox.drain():
                            counter.take(m.key, m.payload)
                            if m.key == keys.clock():
                                counter.mark(counter.received[m.key] - 1)
                    tokens.update()
                    if time.monotonic() > deadline:
                        print(f"supcov ceiling: not over within {timeout:g} s; stopping", file=sys.stderr)
                        await _stop(procs)
                        return 1
                for m in inbox.drain():
                    counter.take(m.key, m.payload)
                (run_dir / "counts" / "launcher.json").write_text(json.dumps(counter.counts()), encoding="utf-8")
        bad = {i: p.returncode for i, p in zip(order, procs) if p.returncode != 0}
        if bad:
            print(f"supcov ceiling: processes failed: {bad} (logs in {logs})", file=sys.stderr)
            return 1
        return 0
    finally:
        for p in procs:
            if p.returncode is None:
                p.send_signal(signal.SIGKILL)
        await server.close()


async def _stop(procs: list, grace: float = 5.0) -> None:
    """SIGTERM to every process still running, SIGKILL to those still there ``grace`` s later."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        running = [p for p in procs if p.returncode is None]
        for p in running:
            p.send_signal(sig)
        if running:
            await asyncio.wait([asyncio.ensure_future(p.wait()) for p in running], timeout=grace)


def launch_main(argv: list[str]) -> int:
    """``python -m supcov.app.ceiling PLAN.json TIMEOUT``: the ceiling run's launcher (the bench starts it)."""
    if len(argv) != 2:
        print("usage: python -m supcov.app.ceiling PLAN.json TIMEOUT (started by `supcov bench ceiling`)",
              file=sys.stderr)
        return 2
    try:
        return asyncio.run(_launch(Path(argv[0]), float(argv[1])))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(launch_main(sys.argv[1:]))
