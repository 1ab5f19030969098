"""``supcov replay``: re-publish a recording onto Zenoh with its original timing ÷ rate (architecture §6).

Like ``ros2 bag play``: the recorded payloads go out verbatim, in log-time order, each on
its recorded key expression (or on the same key under another run id, ``--run-id``), so a
supervisor, recorder or viewer started against the replay sees what it would have seen
live.  Payloads carry no run id (``supcov.wire``), so remapping the key is all it takes to
replay beside a live run without crosstalk.

Timing.  Message i is published at ``t0 + (log_i − log_0) / rate`` on the monotonic
clock, where ``log_0`` is the log time of the first message selected and ``t0`` the moment
it goes out: every message is scheduled from the same origin, so lateness (a slow disk, a
busy machine) never accumulates; a late message is sent at once and the next ones catch
up.  Sleeping is only this pacing (and ``--delay``).  Before the session closes, a query
round trip to the router makes sure it has taken every message (see :func:`flush`).

Selection (documented in ``--help``).  A pattern of ``--topics``/``--exclude`` is a key
expression glob, as in Zenoh: ``*`` is one whole chunk (the text between two ``/``),
``**`` any number of chunks (zero included), ``$*`` any text inside a chunk; anything
else is literal.  A pattern matches the recorded key, or the key relative to the run's
prefix ``<root>/<run>/`` (so ``agent/**`` and ``supcov/<run>/agent/**`` mean the same).
``--regex`` is a Python regular expression searched (``re.search``) in the recorded key.
A key is replayed when it matches a ``--topics`` pattern or the ``--regex`` (either, if
both are given; everything if neither is) and no ``--exclude`` pattern.  A recorded key
with wildcards (or one that is no key at all) is never sent, whatever the selection: the
recording names its keys itself, and a put on ``supcov/**`` reaches every run on the router.

Liveliness tokens are not in a recording, and nodes wait for their peers' tokens before they
start; ``--announce`` declares the tokens of the recorded processes whose traffic is replayed
(world, supervisors, agents), so that e.g. a new supervisor can run against the world's and
agents' recorded traffic (``--exclude 'supervisor/**' --announce``).  A replay does not wait
for acknowledgements: a lockstep consumer must keep up with the rate (measured: a fresh
supervisor fed the default scenario at ``--rate 1`` republishes the recorded guidance,
patches and statuses byte for byte; at ``--rate 4`` on a busy machine it fell behind and
integrated two ticks in one step).

``--clock [HZ]`` also publishes a replay clock on ``<root>/<run>/replay/clock`` (run id
after remapping): a msgpack map ``{v, type: "replay_clock", seq, log_time_ns, offset_s,
rate, loop}`` at HZ per wall second, saying which instant of the recording is being
replayed.  The simulation clock needs no such help: the world's ``clock`` messages are
in the recording and are replayed like any other.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import zenoh

from supcov.keys import DEFAULT_ROOT, Keys, check_segment
from supcov.mcap_io import McapError, Record, read_metadata, read_records
from supcov.mcap_io.metadata import check_wire_schema
from supcov.scenario import parse_scenario
from supcov.zenoh_io import (DEFAULT_PORT, LOOPBACK, ZenohConfigError, ZenohIOError, ZenohNode, add_zenoh_arguments,
                             make_config, zenoh_args_from_namespace)

CLOCK_LEAF = "replay/clock"
CLOCK_TYPE = "replay_clock"
DEFAULT_CLOCK_HZ = 40.0   # ros2 bag play's default --clock rate
PROGRESS_PERIOD = 1.0     # s of wall time between progress lines
FLUSH_TIMEOUT = 5.0       # s to wait for the router to take the last messages before closing


# --------------------------------------------------------------------------- selection (pure)


def keyexpr_regex(pattern: str) -> re.Pattern[str]:
    """Compile a key-expression glob to a regex (full match): ``*`` one chunk, ``**`` zero or more
    chunks, ``$*`` any text inside a chunk, as Zenoh's key expressions (``a/**`` matches ``a``).

    Raises ValueError for an empty chunk (``a//b``) or a ``*`` inside a chunk, which Zenoh refuses too.
    """
    chunks = pattern.split("/")
    if not pattern or any(not c for c in chunks):
        raise ValueError(f"{pattern!r}: empty chunk (a key expression is non-empty chunks joined by '/')")
    # "**/**" means the same as "**"; collapsing keeps the separators below simple.
    chunks = [c for n, c in enumerate(chunks) if not (c == "**" and n and chunks[n - 1] == "**")]
    out, sep = [], ""
    for n, chunk in enumerate(chunks):
        if chunk == "**":
            if len(chunks) == 1:
                out.append("[^/]+(?:/[^/]+)*")
            elif n == 0:
                out.append("(?:[^/]+/)*")   # zero or more leading chunks, each with its '/'
                sep = ""
                continue
            else:
                out.append("(?:/[^/]+)*")   # zero or more further chunks, each after a '/'
        elif chunk == "*":
            out.append(sep + "[^/]+")
        elif "*" in chunk.replace("$*", ""):
            raise ValueError(f"{pattern!r}: '*' must be a whole chunk ('*' or '**'); write '$*' inside a chunk")
        else:
            out.append(sep + "[^/]*".join(re.escape(part) for part in chunk.split("$*")))
        sep = "/"
    return re.compile("".join(out))


@dataclass(frozen=True)
class KeyFilter:
    """Which recorded keys to replay (see the module docstring for the rules)."""

    topics: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    regex: str | None = None
    prefix: str = ""   # "<root>/<run>/": patterns may also be written relative to it
    _inc: tuple[re.Pattern[str], ...] = field(init=False, repr=False, compare=False)
    _exc: tuple[re.Pattern[str], ...] = field(init=False, repr=False, compare=False)
    _rx: re.Pattern[str] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_inc", tuple(_glob(p, "--topics") for p in self.topics))
        object.__setattr__(self, "_exc", tuple(_glob(p, "--exclude") for p in self.exclude))
        try:
            rx = re.compile(self.regex) if self.regex is not None else None
        except re.error as e:
            raise ValueError(f"--regex {self.regex!r}: {e}") from None
        object.__setattr__(self, "_rx", rx)

    def _hits(self, pats: tuple[re.Pattern[str], ...], key: str) -> bool:
        rel = key[len(self.prefix):] if self.prefix and key.startswith(self.prefix) else None
        return any(p.fullmatch(key) or (rel is not None and p.fullmatch(rel)) for p in pats)

    def __call__(self, key: str) -> bool:
        selecting = bool(self._inc) or self._rx is not None
        if selecting and not (self._hits(self._inc, key) or (self._rx is not None and self._rx.search(key))):
            return False
        return not self._hits(self._exc, key)


def _glob(pattern: str, what: str) -> re.Pattern[str]:
    try:
        return keyexpr_regex(pattern)
    except ValueError as e:
        raise ValueError(f"{what} {e}") from None


def is_literal_key(key: str) -> bool:
    """True if ``key`` names one key: non-empty chunks without Zenoh's wildcards (``*``, ``**``, ``$*``) or
    its reserved ``#`` and ``?``.  A recording names its keys itself: a put on ``supcov/**`` is delivered to
    every subscriber of every run on the router (measured), so a crafted recording must not get one out."""
    return bool(key) and all(chunk and not any(c in chunk for c in "*$#?") for chunk in key.split("/"))


def remap_key(key: str, old_prefix: str, new_prefix: str) -> str:
    """``<root>/<old>/rest`` → ``<root>/<new>/rest``; other keys unchanged."""
    return new_prefix + key[len(old_prefix):] if key.startswith(old_prefix) else key


@dataclass(frozen=True)
class ReplayOptions:
    """What to replay and how (every time in seconds)."""

    rate: float = 1.0               # playback speed: recorded spacing is divided by this
    topics: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    regex: str | None = None
    start_offset: float = 0.0       # skip the first S s of the recording (log time)
    loop: bool = False
    clock_hz: float | None = None   # publish the replay clock at this rate (None: off)
    run_id: str | None = None       # remap the run id segment of every key to this
    delay: float = 0.0              # wall s to wait after the session is up, before the first message
    announce: bool = False          # declare the liveliness tokens of the replayed processes
    max_loops: int | None = None    # with loop: stop after this many passes (tests); None = forever

    def validate(self) -> None:
        """Raise ValueError naming the bad option."""
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"--rate must be a positive number, got {self.rate}")
        if not (math.isfinite(self.start_offset) and self.start_offset >= 0):
            raise ValueError(f"--start-offset must be ≥ 0 s, got {self.start_offset}")
        if not (math.isfinite(self.delay) and self.delay >= 0):
            raise ValueError(f"--delay must be ≥ 0 s, got {self.delay}")
        if self.clock_hz is not None and not (math.isfinite(self.clock_hz) and self.clock_hz > 0):
            raise ValueError(f"--clock rate must be a positive number of Hz, got {self.clock_hz}")
        if self.run_id is not None:
            check_segment(self.run_id, "--run-id")


@dataclass(frozen=True)
class Source:
    """A recording's identity from its metadata: where its keys live."""

    path: Path
    root: str
    run_id: str | None
    scenario_toml: str | None = None

    @property
    def prefix(self) -> str:
        return f"{self.root}/{self.run_id}/" if self.run_id else ""

    @classmethod
    def open(cls, path: str | Path) -> Source:
        """Read the metadata (raises FileNotFoundError / McapError for a missing or non-MCAP file)."""
        p = Path(path)
        meta = read_metadata(p)
        check_wire_schema(p, meta)  # payloads of another schema would only be refused by every listener
        info = meta.get("supcov", {})
        return cls(p, info.get("root") or DEFAULT_ROOT, info.get("run_id") or None,
                   meta.get("scenario", {}).get("toml"))


def announced(src: Source, opts: ReplayOptions) -> list[tuple[str, ...]]:
    """Liveliness names (``("agent", team, i)``, ...) of the recorded processes whose traffic is replayed.

    Nodes wait for their peers' tokens before they start (architecture §9), and tokens are not in a
    recording.  A process counts as replayed when the filter selects its characteristic key:
    the world's clock, a supervisor's status, an agent's pose.
    """
    if src.scenario_toml is None or src.run_id is None:
        raise ValueError(f"--announce: {src.path} has no scenario or run id in its metadata")
    sc = parse_scenario(src.scenario_toml, origin=f"{src.path} (metadata)")
    keys = Keys(run=src.run_id, root=src.root)
    filt = KeyFilter(opts.topics, opts.exclude, opts.regex, src.prefix)
    candidates = [(("world",), keys.clock())]
    candidates += [(("supervisor", t.name), keys.status(t.name)) for t in sc.teams]
    candidates += [(("agent", team, str(i)), keys.pose(team, i)) for team, i in sc.agent_ids()]
    return [name for name, key in candidates if filt(key)]


@dataclass
class Selected:
    """One message to publish: the record and the key it goes out on."""

    record: Record
    key: str


@dataclass
class SelectStats:
    seen: int = 0
    before_offset: int = 0
    filtered: int = 0
    selected: int = 0
    not_remapped: int = 0     # keys outside <root>/<run>/ left as they were despite --run-id
    not_literal: int = 0      # on a recorded key with wildcards (or not a key at all): never published
    start_ns: int | None = None   # first log time of the recording


def select(src: Source, opts: ReplayOptions, stats: SelectStats | None = None) -> Iterator[Selected]:
    """The messages a pass of the replay publishes, in log-time order (pure: no Zenoh)."""
    stats = stats if stats is not None else SelectStats()
    filt = KeyFilter(opts.topics, opts.exclude, opts.regex, src.prefix)
    new_prefix = f"{src.root}/{opts.run_id}/" if opts.run_id else None
    offset_ns = round(opts.start_offset * 1e9)
    decided: dict[str, str | None] = {}   # recorded key → output key, None = filtered out (cache)
    for rec in read_records(src.path):
        stats.seen += 1
        if stats.start_ns is None:
            stats.start_ns = rec.log_time_ns
        if rec.log_time_ns - stats.start_ns < offset_ns:
            stats.before_offset += 1
            continue
        if not is_literal_key(rec.key):
            stats.not_literal += 1
            continue
        if rec.key not in decided:
            out = rec.key if filt(rec.key) else None
            if out is not None and new_prefix is not None:
                out = remap_key(rec.key, src.prefix, new_prefix)
            decided[rec.key] = out
        out = decided[rec.key]
        if out is None:
            stats.filtered += 1
            continue
        if new_prefix is not None and out == rec.key:
            stats.not_remapped += 1
        stats.selected += 1
        yield Selected(rec, out)


# --------------------------------------------------------------------------- playback


@dataclass
class ReplayResult:
    published: int = 0
    loops: int = 0                 # complete passes
    keys: set[str] = field(default_factory=set)
    clock_ticks: int = 0
    max_late_s: float = 0.0        # worst lateness of a message against its schedule (wall s)
    wall_s: float = 0.0            # from the first message to the last
    interrupted: bool = False
    last: SelectStats = field(default_factory=SelectStats)


class _Stop(Exception):
    """SIGTERM during playback: unwind through ``finally`` like Ctrl-C."""


class Player:
    """Publishes selected records on a :class:`ZenohNode` at their scheduled times.

    ``now``/``sleep`` are injectable so the schedule can be tested without a clock.
    """

    def __init__(self, node: ZenohNode, src: Source, opts: ReplayOptions, *,
                 progress: Callable[[str], None] | None = None,
                 now: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] = time.sleep):
        self.node, self.src, self.opts = node, src, opts
        self.progress, self.now, self.sleep = progress, now, sleep
        self.result = ReplayResult()
        run = opts.run_id or src.run_id
        self.clock_key = f"{src.root}/{run}/{CLOCK_LEAF}" if run else f"{src.root}/{CLOCK_LEAF}"
        self._clock_on = False
        self._clock_next = math.inf   # wall time of the next replay-clock tick
        self._next_progress = 0.0

    def _put(self, key: str, payload: bytes) -> None:
        # One-off puts (reliable, congestion BLOCK), not declared publishers: ZenohNode.close()
        # undeclares publishers before closing the session, and measured under load that loses
        # messages still in flight from them (the last few patches of a replay); with plain puts
        # nothing is undeclared and nothing was lost.
        self.node.put(key, payload)

    def run(self) -> ReplayResult:
        res, opts = self.result, self.opts
        if opts.delay > 0:
            self.sleep(opts.delay)   # ros2 bag play --delay: give late subscribers a moment
        first: float | None = None   # wall time of the very first message
        pass_end = 0.0               # scheduled time of the previous pass's last message
        while True:
            stats = res.last = SelectStats()
            t0: float | None = None  # wall time of this pass's first message
            log0 = 0
            for sel in select(self.src, opts, stats):
                rec = sel.record
                if t0 is None:
                    # A new pass starts where the previous one ended on the schedule: no drift.
                    t0 = self.now() if first is None else pass_end
                    first = t0 if first is None else first
                    log0 = rec.log_time_ns
                    self._start_clock(t0)
                due = t0 + (rec.log_time_ns - log0) / 1e9 / opts.rate
                self._wait_until(due, t0, log0)
                res.max_late_s = max(res.max_late_s, self.now() - due)
                self._put(sel.key, rec.payload)
                res.published += 1
                res.keys.add(sel.key)
                pass_end = due
                self._show(rec.log_time_ns, stats)
            if t0 is None:
                break   # nothing selected
            res.loops += 1
            if not opts.loop or (opts.max_loops is not None and res.loops >= opts.max_loops):
                break
        if first is not None:
            res.wall_s = self.now() - first
        return res

    # --- the replay clock ---------------------------------------------------------------
    def _start_clock(self, t0: float) -> None:
        if self.opts.clock_hz is not None and not self._clock_on:
            self._clock_on = True
            self._clock_next = t0

    def _wait_until(self, due: float, t0: float, log0: int) -> None:
        """Sleep until ``due``, publishing replay-clock ticks that fall before it."""
        while True:
            now = self.now()
            if self._clock_next <= due:
                if self._clock_next > now:
                    self.sleep(self._clock_next - now)
                self._tick_clock(t0, log0)
                continue
            if due > now:
                self.sleep(due - now)
            return

    def _tick_clock(self, t0: float, log0: int) -> None:
        opts, res = self.opts, self.result
        at = self._clock_next
        log_ns = log0 + round((at - t0) * opts.rate * 1e9)   # the recording's time now playing
        start = res.last.start_ns if res.last.start_ns is not None else log0
        payload = msgpack.packb({"v": 1, "type": CLOCK_TYPE, "seq": res.clock_ticks, "log_time_ns": log_ns,
                                 "offset_s": (log_ns - start) / 1e9, "rate": float(opts.rate),
                                 "loop": res.loops}, use_bin_type=True)
        self._put(self.clock_key, payload)
        res.clock_ticks += 1
        self._clock_next = at + 1.0 / opts.clock_hz

    def _show(self, log_ns: int, stats: SelectStats) -> None:
        if self.progress is None:
            return
        now = self.now()
        if now < self._next_progress:
            return
        self._next_progress = now + PROGRESS_PERIOD
        at = (log_ns - stats.start_ns) / 1e9 if stats.start_ns is not None else 0.0
        loop = f"  loop {self.result.loops + 1}" if self.opts.loop else ""
        self.progress(f"replay: recording time {at:8.2f} s  {self.result.published} messages sent{loop}")


# --------------------------------------------------------------------------- command line


def options_from_namespace(ns: argparse.Namespace) -> ReplayOptions:
    return ReplayOptions(rate=ns.rate, topics=tuple(ns.topics or ()), exclude=tuple(ns.exclude or ()),
                         regex=ns.regex, start_offset=ns.start_offset, loop=ns.loop, clock_hz=ns.clock,
                         run_id=ns.run_id, delay=ns.delay, announce=ns.announce)


def _install_sigterm() -> Callable[[], None]:
    """SIGTERM raises :class:`_Stop` in the main thread (so ``finally`` closes the session)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def on_term(signum, frame):
        raise _Stop()

    old = signal.signal(signal.SIGTERM, on_term)
    return lambda: signal.signal(signal.SIGTERM, old)


def replay(path: str | Path, opts: ReplayOptions, zenoh_args=None, *, quiet: bool = False,
           out: Callable[[str], None] | None = None) -> ReplayResult:
    """Replay ``path`` with ``opts`` on a session built from ``zenoh_args`` (a ZenohArgs or Config).

    Raises ValueError (bad option), FileNotFoundError / McapError (bad file), ZenohConfigError /
    ZenohIOError (Zenoh).  Ctrl-C and SIGTERM end the replay early (``result.interrupted``).
    """
    opts.validate()
    src = Source.open(path)
    if opts.run_id is not None and src.run_id is None:
        raise ValueError(f"--run-id: {path} has no run id in its metadata, so its keys cannot be remapped")
    say = out or (lambda s: print(s, file=sys.stderr, flush=True))
    names = announced(src, opts) if opts.announce else []
    restore = _install_sigterm()
    player = None
    try:
        with _open(zenoh_args) as node:   # a ZenohArgs, a zenoh.Config or None (client of :7447)
            keys = Keys(run=opts.run_id or src.run_id, root=src.root) if names else None
            for name in names:
                node.declare_token(keys.alive(*name))
            if names:
                # Wait until the router has answered a query sent after the declarations, i.e. has taken them,
                # so that subscribers learn of the tokens before their holders' first message (without it, seen
                # once under load: a token reached a subscriber one message late).
                flush(node, keys.clock().rsplit("/", 1)[0] + "/flush")
            player = Player(node, src, opts, progress=None if quiet else say)
            try:
                player.run()
            except (KeyboardInterrupt, _Stop):
                player.result.interrupted = True
            finally:
                flush(node, player.clock_key.rsplit("/", 1)[0] + "/flush")
    finally:
        restore()
    return player.result


class NoRouter(ZenohIOError):
    """A client replay found no router to connect to; the message says how to get one."""


def _open(zenoh_args) -> ZenohNode:
    """The replay's session, opened; a client that finds no router raises :class:`NoRouter`."""
    conf = zenoh_args if isinstance(zenoh_args, zenoh.Config) else make_config(zenoh_args)
    node = ZenohNode(conf)
    if json.loads(conf.get_json("mode")) != "client":
        return node   # a peer or router opens without anyone else; `with` starts it
    try:
        return node.start()
    except ZenohIOError:
        eps = json.loads(conf.get_json("connect/endpoints"))
        eps = [ep for lst in eps.values() for ep in lst or []] if isinstance(eps, dict) else list(eps or [])
        ep = eps[0] if eps else f"tcp/{LOOPBACK}:{DEFAULT_PORT}"
        raise NoRouter(f"no Zenoh router answered at {' or '.join(eps) or ep}: start one with `supcov router "
                       f"--listen {ep}` (or use a running `supcov run`'s, named in its run.json), or let the replay "
                       f"be the router: `supcov replay FILE --listen {ep}`") from None


def flush(node: ZenohNode, key: str, timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait (bounded) until the router has taken every message put so far; False if it did not answer.

    Closing a session right after its last puts was measured to lose some of them under load
    (they die with the session).  A query travels behind them on the same link at the same
    priority and the router answers it (no queryable: an empty final reply) after routing
    what came before, so the answer is the event to close on.  It does not cover the router's
    own queue towards a slow subscriber: with every session in one loaded process, messages
    still queued there were seen lost when their source closed (about 1 run in 25).
    """
    try:
        for _ in node.session.get(key, timeout=timeout):
            pass
        return True
    except Exception:  # noqa: BLE001 - a failed barrier must not hide the replay's own outcome
        return False


def describe(res: ReplayResult, opts: ReplayOptions) -> str:
    """The final line: what was sent."""
    s = res.last
    skipped = [f"{s.filtered} filtered out"] if s.filtered else []
    if s.before_offset:
        skipped.append(f"{s.before_offset} before the start offset")
    loops = f" in {res.loops} pass{'es' if res.loops != 1 else ''}" if opts.loop else ""
    clock = f"; {res.clock_ticks} replay clock ticks" if res.clock_ticks else ""
    state = "interrupted after" if res.interrupted else "replayed"
    if s.not_remapped:
        skipped.append(f"{s.not_remapped} sent on keys outside the run's prefix, not remapped")
    if s.not_literal:
        skipped.append(f"{s.not_literal} on recorded keys with wildcards, not sent")
    extra = f" (per pass: {', '.join(skipped)})" if skipped else ""
    return (f"supcov replay: {state} {res.published} messages on {len(res.keys)} keys{loops} "
            f"over {res.wall_s:.2f} s at rate {opts.rate:g}{extra}{clock}; "
            f"worst lateness {1e3 * res.max_late_s:.1f} ms")


def _positive(value: str) -> float:
    x = float(value)
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {value}")
    return x


def _non_negative(value: str) -> float:
    x = float(value)
    if not (math.isfinite(x) and x >= 0):
        raise argparse.ArgumentTypeError(f"must be a number ≥ 0, got {value}")
    return x


def _run_id(value: str) -> str:
    try:
        return check_segment(value, "run id")
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="MCAP recording of a run (e.g. runs/<...>/run.mcap; its later segments "
                   "run.seg1.mcap, ... are replayed after it, the time the recorder was down included) or a run folder")
    p.add_argument("--rate", "-r", type=_positive, default=1.0,
                   help="playback speed: recorded spacing ÷ RATE (default 1: as recorded)")
    g = p.add_argument_group(
        "selection", "PATTERNs are key-expression globs: '*' one chunk between '/', '**' any number of chunks, "
        "'$*' any text inside a chunk; they match the recorded key or the key relative to <root>/<run>/ "
        "(so 'agent/**' works). A key is replayed if it matches a --topics pattern or --regex (all keys if neither "
        "is given) and no --exclude pattern.")
    g.add_argument("--topics", nargs="+", metavar="PATTERN", help="replay only keys matching one of these")
    g.add_argument("--exclude", nargs="+", metavar="PATTERN", help="never replay keys matching these")
    g.add_argument("--regex", metavar="RE",
                   help="also select keys in which this Python regular expression is found (re.search)")
    p.add_argument("--start-offset", type=_non_negative, default=0.0, metavar="S",
                   help="skip the first S seconds of the recording (log time; default 0)")
    p.add_argument("--loop", action="store_true", help="replay again and again until Ctrl-C")
    p.add_argument("--clock", nargs="?", type=_positive, const=DEFAULT_CLOCK_HZ, default=None, metavar="HZ",
                   help=f"also publish a replay clock (which instant of the recording is playing) on "
                   f"<root>/<run>/{CLOCK_LEAF} at HZ per wall second (default {DEFAULT_CLOCK_HZ:g} Hz); "
                   "the world's simulation clock is in the recording and is replayed anyway")
    p.add_argument("--run-id", type=_run_id, default=None, metavar="NEW",
                   help="publish under <root>/NEW/... instead of the recorded run id, e.g. to replay beside a "
                   "live run without crosstalk")
    p.add_argument("--delay", type=_non_negative, default=0.0, metavar="S",
                   help="wait S seconds after joining the network before the first message (default 0)")
    p.add_argument("--announce", action="store_true",
                   help="declare the liveliness tokens of the recorded processes whose traffic is replayed (world, "
                   "supervisors, agents; e.g. all but the supervisor with --exclude 'supervisor/**'), so that a live "
                   "node which waits for its peers, such as a new supervisor, starts against the replay; with "
                   "--delay S to give it time to start first")
    p.add_argument("--quiet", action="store_true", help="no progress lines, only the final count")
    # No default mode: --listen without --mode makes the replay the router (run_from_args).
    add_zenoh_arguments(p)


def run_from_args(ns: argparse.Namespace) -> int:
    """Exit status: 0 done, 1 Zenoh failure, 2 bad input, 130 interrupted."""
    try:
        opts = options_from_namespace(ns)
        opts.validate()
        KeyFilter(opts.topics, opts.exclude, opts.regex)   # pattern errors before anything starts
        zargs = zenoh_args_from_namespace(ns)
        if zargs.listen and zargs.mode is None and zargs.config_file is None:
            zargs.mode = "router"   # --listen alone: this replay is the router the others connect to
        conf = make_config(zargs)
    except (ValueError, ZenohConfigError) as e:
        print(f"supcov replay: {e}", file=sys.stderr)
        return 2
    from supcov.mcap_io.segments import input_problem

    problem = input_problem(ns.file)
    if problem:
        print(f"supcov replay: {problem}", file=sys.stderr)
        return 2
    try:
        res = replay(ns.file, opts, conf, quiet=ns.quiet)
    except (KeyboardInterrupt, _Stop):   # before the first message or during the final flush
        print("supcov replay: interrupted", file=sys.stderr)
        return 130
    except (McapError, ValueError) as e:
        print(f"supcov replay: {e}", file=sys.stderr)
        return 2
    except ZenohIOError as e:
        print(f"supcov replay: {e}", file=sys.stderr)
        return 1
    print(describe(res, opts), flush=True)
    if res.published == 0 and not res.interrupted:
        print("supcov replay: nothing selected (check --topics/--exclude/--regex/--start-offset)", file=sys.stderr)
    return 130 if res.interrupted else 0


def register(sub) -> argparse.ArgumentParser:
    """Add ``replay`` to an argparse sub-parsers object; returns its parser."""
    p = sub.add_parser(
        "replay", help="re-publish a recording onto Zenoh with its original timing (like ros2 bag play)",
        description="Re-publish the messages of an MCAP recording onto Zenoh, in log-time order, with the recorded "
        "spacing divided by --rate, so a supervisor, recorder or viewer can run against recorded traffic. "
        f"Connects as a client to a router at tcp/{LOOPBACK}:{DEFAULT_PORT} unless told otherwise (--connect); "
        "with no router there it says how to start one. With --listen ENDPOINT (and no --mode) the replay is "
        "the router itself: the others connect to ENDPOINT (give them time with --delay S). A recorded key with "
        "wildcards is never sent (it would reach every run on the router). Exit status 0 when "
        "done, 2 on bad input, 1 if Zenoh fails or no router answers, 130 on Ctrl-C.")
    add_arguments(p)
    p.set_defaults(func=run_from_args)
    return p
