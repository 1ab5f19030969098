"""Sessions: opening one (waiting for a router), a router of our own, and :class:`ZenohNode`.

Shutdown: an open session with a callback subscriber keeps the interpreter from exiting,
so :class:`ZenohNode` closes the session on every path (``finally``), after undeclaring
everything it declared.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import random
import socket
import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Literal

import zenoh

from supcov.zenoh_io.config import ZenohArgs, ZenohIOError, RouterUnreachable, LOOPBACK, _clean, check_endpoint, make_config

log = logging.getLogger("supcov.zenoh")


def _direct(callback: Callable[[Any], None]) -> zenoh.handlers.Callback:
    """``callback`` run directly on the Zenoh thread that received the sample.

    zenoh-python's default (``indirect=True``) gives every subscription's callback an OS
    thread of its own, fed from the receiving thread: a node with 30 subscriptions had 30
    such threads, each sample cost a thread hand-over (a GIL round trip and a scheduling
    delay on a loaded host), and the order between samples of different keys was lost (a
    tick's guidance seen after its patch although it was put first).  A direct callback runs
    on the link's receiving thread in arrival order; it must stay tiny (ours only push onto
    a :class:`~supcov.zenoh_io.bridge.Bridge`), since the link reads nothing while it runs.
    """
    return zenoh.handlers.Callback(callback, indirect=False)


# Whether this process has opened a router session (set by open_router and by a ZenohNode in router
# mode).  Zenoh's receiving threads are shared by every session of a process: a direct callback
# waiting there for the GIL stops the router reading its links too (measured: 64 realtime agents lost
# their links to a launcher whose callbacks were direct; a flood between two clients of an in-process
# router stalled).  So from then on nodes default to callbacks on threads of their own.
_hosts_router = False


def _note_router(conf: zenoh.Config) -> None:
    global _hosts_router
    if json.loads(conf.get_json("mode")) == "router":
        _hosts_router = True


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` with a readable :class:`ZenohIOError` (e.g. no router reachable)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        mode = json.loads(conf.get_json("mode")) or "peer"
        if mode == "router":  # a router fails for its listeners (address in use, not this host's, ...)
            raise ZenohIOError(f"cannot open a zenoh router: {_clean(e)}") from None
        eps = json.loads(conf.get_json("connect/endpoints"))
        raise ZenohIOError(f"cannot open zenoh {mode} session (connect {eps}): {_clean(e)}") from None


def _connect_endpoints(conf: zenoh.Config) -> str:
    eps = json.loads(conf.get_json("connect/endpoints"))
    if isinstance(eps, dict):  # per-mode endpoints: {"client": [...], ...}
        eps = [ep for lst in eps.values() for ep in lst or []]
    return " or ".join(eps) or "(no --connect endpoint)"


# One connection attempt lasts at most this long (Zenoh retries inside it every 0.1–1 s), so a
# stop request is honoured within about a second while waiting for a router.
_ATTEMPT_S = 1.0


async def open_session_waiting(
    conf: zenoh.Config,
    wait: float,
    *,
    stop: asyncio.Event | None = None,
    on_wait: Callable[[str], None] | None = None,
) -> zenoh.Session | None:
    """Open a session, retrying for up to ``wait`` s while no router answers a client.

    Only a client waits: a router binds at once and a peer retries by itself in the
    background.  ``on_wait`` gets one line when the first attempt fails (then nothing until
    the end).  Attempts of at most :data:`_ATTEMPT_S` run in a thread, so the event loop
    stays free and ``stop`` (checked between attempts) ends the wait: then ``None`` is
    returned.  Raises :class:`RouterUnreachable` when ``wait`` runs out and
    :class:`ZenohIOError` at once for any failure other than a timeout (a bad TLS file, ...).
    """
    mode = json.loads(conf.get_json("mode")) or "peer"
    if mode != "client":
        return await asyncio.to_thread(open_session, conf)
    where = _connect_endpoints(conf)
    original = conf.get_json("connect/timeout_ms")
    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait
    announced = False
    try:
        while True:
            left = deadline - loop.time()
            ms = max(1, int(min(_ATTEMPT_S, left) * 1000))
            conf.insert_json5("connect/timeout_ms", str(ms))
            try:
                return await asyncio.to_thread(zenoh.open, conf)
            except zenoh.ZError as e:
                if "Timeout" not in str(e):
                    raise ZenohIOError(f"cannot open a zenoh client session to {where}: {_clean(e)}") from None
            if stop is not None and stop.is_set():
                return None
            if loop.time() >= deadline:
                raise RouterUnreachable(f"no zenoh router answered at {where} within {wait:g} s")
            if not announced and on_wait is not None:
                announced = True
                on_wait(f"waiting for the zenoh router at {where} (up to {wait:g} s)")
    finally:
        conf.insert_json5("connect/timeout_ms", original)




# A range "LO-HI" of ports that free_tcp_port() takes its ports from (the test suite gives each pytest-xdist
# worker its own, below the kernel's ephemeral range: tests/conftest.py). Unset: any free port.
PORTS_ENV = "SUPCOV_PORTS"
_range_next: dict[tuple[int, int], int] = {}   # per range, the offset of the next port to try
_range_lock = threading.Lock()


def _ephemeral_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _port_range() -> tuple[int, int] | None:
    raw = os.environ.get(PORTS_ENV, "").strip()
    if not raw:
        return None
    try:
        lo, hi = (int(x) for x in raw.split("-"))
    except ValueError:
        raise ZenohIOError(f"{PORTS_ENV}={raw!r}: expected a port range LO-HI") from None
    if not 1 <= lo <= hi <= 65535:
        raise ZenohIOError(f"{PORTS_ENV}={raw!r}: expected 1 <= LO <= HI <= 65535")
    return lo, hi


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free on ``host`` a moment ago, for a listener bound later (often by a child).

    Without ``SUPCOV_PORTS`` it is one the kernel picks (bind port 0, read it, close): another
    process may take it before you bind it, since every bind to port 0 on the machine draws
    from the same ephemeral range; callers that bind should retry, as :func:`open_router`
    does.  With ``SUPCOV_PORTS=LO-HI`` the ports come from that range, in turn from a random
    start, skipping any that cannot be bound now: a process never hands out the same port
    twice until it has gone round the range, and processes given disjoint ranges outside
    the ephemeral one (the test suite's xdist workers) never pick each other's.
    """
    rng = _port_range()
    if rng is None:
        return _ephemeral_port(host)
    lo, hi = rng
    n = hi - lo + 1
    with _range_lock:
        start = _range_next.setdefault(rng, random.randrange(n))
        for i in range(n):
            port = lo + (start + i) % n
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
                try:
                    s.bind((host, port))
                except OSError:
                    continue
            _range_next[rng] = (start + i + 1) % n
            return port
    raise ZenohIOError(f"no free TCP port on {host} in {PORTS_ENV}={lo}-{hi}")


@dataclass
class Router:
    """A router session listening on ``endpoint``; close it (or use ``with``)."""

    session: zenoh.Session
    port: int
    endpoint: str

    def client_args(self, **kw: Any) -> ZenohArgs:
        """Args for a client of this router."""
        return ZenohArgs(mode="client", connect=[self.endpoint], **kw)

    def close(self) -> None:
        if not self.session.is_closed():
            self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_router(
    port: int | None = None,
    *,
    host: str = LOOPBACK,
    attempts: int = 5,
    args: ZenohArgs | None = None,
) -> Router:
    """Open a router session listening on ``tcp/<host>:<port>``.

    ``port=None`` picks a free port and retries with a new one if it was taken in the
    meantime (parallel tests).  A given port is tried once.  The router is ready when
    this returns (the listener is bound inside ``zenoh.open``).  ``args`` may carry a
    config file or a lease; its mode and listen endpoints are replaced.
    """
    base = args or ZenohArgs()
    tries = 1 if port is not None else max(1, attempts)
    last: Exception | None = None
    for _ in range(tries):
        # It binds at once and retries if the port was taken: a kernel-picked one will do, and ports of the
        # SUPCOV_PORTS range stay for listeners bound later.
        p = port if port is not None else _ephemeral_port(host)
        endpoint = f"{'tls' if base.certs else 'tcp'}/{host}:{p}"
        ra = ZenohArgs(
            mode="router",
            connect=list(base.connect),
            listen=[endpoint],
            config_file=base.config_file,
            lease_ms=base.lease_ms,
            certs=base.certs,
            identity="router" if base.certs else None,
            key=base.key,
            access_control=base.access_control,
        )
        try:
            conf = make_config(ra)
            _note_router(conf)
            return Router(zenoh.open(conf), p, endpoint)
        except zenoh.ZError as e:
            last = e
            if "in use" not in str(e):  # only a lost port race is worth another try
                break
    proto = "tls" if base.certs else "tcp"
    raise ZenohIOError(f"cannot open a zenoh router on {proto}/{host}:{port or '<free port>'}: {_clean(last)}")


def wait_for_router(endpoint: str, timeout: float = 10.0) -> None:
    """Block until a client can open a Zenoh session to ``endpoint`` (bounded).

    A real handshake, not a TCP probe: a probe session with ``connect/timeout_ms`` that
    is closed at once.  Raises :class:`TimeoutError`.  From asyncio use
    ``await asyncio.to_thread(wait_for_router, ep)``.
    """
    check_endpoint(endpoint, "router endpoint")
    ms = max(1, int(timeout * 1000))
    conf = make_config(ZenohArgs(mode="client", connect=[endpoint], connect_timeout_ms=ms))
    try:
        s = zenoh.open(conf)
    except zenoh.ZError as e:
        raise TimeoutError(f"no zenoh router at {endpoint} after {timeout:g} s: {_clean(e)}") from None
    s.close()


_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
_PRIORITY = {
    "real_time": zenoh.Priority.REAL_TIME,
    "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
    "interactive_low": zenoh.Priority.INTERACTIVE_LOW,
    "data_high": zenoh.Priority.DATA_HIGH,
    "data": zenoh.Priority.DATA,
    "data_low": zenoh.Priority.DATA_LOW,
    "background": zenoh.Priority.BACKGROUND,
}
Congestion = Literal["block", "drop"]


class _Entity:
    """Something declared on a node; ``undeclare()`` is idempotent.

    ``_declare(session)`` declares it (again) on a session: :class:`ZenohNode` uses it to
    move every entity to a fresh session after its router link was lost.
    """

    def __init__(self, node: ZenohNode, zobj: Any, key: str, declare: Callable[[zenoh.Session], Any]) -> None:
        self._node = node
        self._z = zobj
        self.key = key
        self._declare = declare

    def undeclare(self) -> None:
        z, self._z = self._z, None
        if z is None:
            return
        self._node._forget(self)
        try:
            z.undeclare()
        except zenoh.ZError:  # session already closed: nothing left to undeclare
            pass


class Subscription(_Entity):
    """A data or liveliness subscriber."""


class Token(_Entity):
    """A liveliness token: others see ``key`` alive while it is declared."""


class Publisher(_Entity):
    """Puts ``bytes`` on one key (reliable; congestion BLOCK unless chosen otherwise)."""

    def __init__(self, node: ZenohNode, zobj: zenoh.Publisher, key: str,
                 declare: Callable[[zenoh.Session], Any]) -> None:
        super().__init__(node, zobj, key, declare)
        self.sent = 0
        self.last: bytes | None = None  # the newest payload, put again by :meth:`ZenohNode.republish`

    def put(self, payload: bytes) -> None:
        z = self._z
        if z is None:
            raise ZenohIOError(f"publisher {self.key!r} is undeclared")
        try:
            z.put(payload)
        except zenoh.ZError as e:
            raise ZenohIOError(f"put on {self.key!r} failed: {_clean(e)}") from None
        self.last = payload
        self.sent += 1

    @property
    def matched(self) -> bool:
        """Whether some subscriber currently matches this key (as the router tells us)."""
        z = self._z
        return bool(z is not None and z.matching_status.matching)

    async def wait_matched(self, timeout: float) -> bool:
        """Wait (bounded) until a subscriber matches; ``False`` on timeout.

        Use at startup so the first messages are not put before anyone listens.
        """
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while not self.matched:
            if loop.time() >= deadline:
                return False
            await asyncio.sleep(0.005)  # polled condition with a deadline (startup only)
        return True


class ZenohNode:
    """One Zenoh session and everything declared on it, closed on every path.

    Use ``async with ZenohNode(conf) as node:`` (or ``with``, or ``start()``/``close()``
    in ``try/finally``).  Callbacks given to :meth:`subscribe` and
    :meth:`watch_liveliness` run directly on Zenoh's receiving thread of the link (no thread
    per subscription), in arrival order: keep them to a :class:`Bridge` push.
    Exceptions they raise are caught and counted in :attr:`callback_errors`.

    A client whose link to its router is lost does not let Zenoh reconnect that session:
    measured here, a client that reconnects with the same Zenoh id while the router is
    still tearing down its previous transport can be attached to that old transport,
    whose key-expression ids no longer match the ones the client just declared; samples
    then arrive labelled with another subscription's key (a ``clock`` on a ``state``
    key).  So on the first sign of a lost router transport the session is marked stale
    (its callbacks drop what it still delivers, counted in :attr:`stale_samples`) and, if
    the node was started inside an asyncio loop, replaced by a new session (a new Zenoh
    id, hence a new transport) on which every subscription, publisher and token is
    declared again and every publisher's newest payload put again.  :attr:`reopened`
    counts the replacements; ``on_reopen`` callbacks run on the loop after each one.  A node
    used without a running loop (plain ``with``) cannot be replaced: it only counts
    :attr:`link_drops` and keeps Zenoh's own reconnection.
    """

    def __init__(self, config: zenoh.Config | ZenohArgs | None = None, *, direct: bool | None = None) -> None:
        if config is None or isinstance(config, ZenohArgs):
            config = make_config(config)
        self._conf = config
        _note_router(config)
        # Whether callbacks run directly on the receiving thread (see _direct); None: unless this
        # process hosts a router (see _hosts_router), decided at each declaration.
        self._direct = direct
        self._session: zenoh.Session | None = None
        self._entities: list[_Entity] = []
        self._lock = threading.Lock()
        self.callback_errors = 0
        self._logged_error_keys: set[str] = set()
        self._client = json.loads(config.get_json("mode")) == "client"
        self._generation = 0          # bumped when the session is replaced
        self._stale = False           # the current session lost its router: distrust it
        self._loop: asyncio.AbstractEventLoop | None = None
        self._reopen_failing = False
        self._reopen_task: asyncio.Task | None = None
        self._listener: Any = None
        self.reopened = 0
        self.link_drops = 0
        self.stale_samples = 0
        self.on_reopen: list[Callable[[], None]] = []

    # lifecycle ----------------------------------------------------------------
    def start(self) -> ZenohNode:
        """Open the session (blocks; a client waits up to its connect timeout for the
        router). Raises :class:`ZenohIOError`."""
        if self._session is None:
            try:
                self._loop = asyncio.get_running_loop()
            except RuntimeError:
                self._loop = None
            self._session = open_session(self._conf)
            self._watch_transports(self._session)
        return self

    async def start_waiting(
        self, wait: float, *, stop: asyncio.Event | None = None, on_wait: Callable[[str], None] | None = None
    ) -> bool:
        """Open the session like :meth:`start`, but let a client wait up to ``wait`` s for its
        router (see :func:`open_session_waiting`); ``False`` if ``stop`` was set meanwhile."""
        if self._session is None:
            self._loop = asyncio.get_running_loop()
            session = await open_session_waiting(self._conf, wait, stop=stop, on_wait=on_wait)
            if session is None:
                return False
            self._session = session
            self._watch_transports(session)
        return True

    def _watch_transports(self, session: zenoh.Session) -> None:
        if not self._client:
            return
        gen = self._generation

        def on_event(ev: Any) -> None:  # Zenoh thread: set flags, hand over to the loop
            try:
                if ev.kind == zenoh.SampleKind.DELETE and gen == self._generation and not self._stale:
                    self.link_drops += 1
                    loop = self._loop
                    if loop is not None:  # without a loop nothing could replace it: leave it to Zenoh
                        self._stale = True
                        loop.call_soon_threadsafe(self._reopen)
            except BaseException:  # noqa: BLE001 - never raise into Zenoh (e.g. the loop is closed)
                pass

        try:
            self._listener = session.info.declare_transport_events_listener(on_event, history=False)
        except (zenoh.ZError, AttributeError):  # an older binding without the listener: no guard
            self._listener = None

    def _reopen(self) -> None:
        """Loop thread: start replacing the stale session (the open runs in a worker thread)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            self._reopen_task = loop.create_task(self._reopen_async())

    async def _reopen_async(self) -> None:
        """Replace a stale session by a new one and declare everything on it again."""
        try:
            if self._session is None or not self._stale:
                return
            try:
                # A worker thread: while the router is unreachable, open waits up to the connect
                # timeout, and the node's loop must keep serving signals and timers meanwhile.
                new = await asyncio.to_thread(open_session, self._conf)
            except ZenohIOError as e:
                if not self._reopen_failing:  # once per outage, not every attempt
                    log.warning("zenoh: router link lost; reopening the session failed (%s); retrying", e)
                self._reopen_failing = True
                await asyncio.sleep(0.5)  # retry period while the router is unreachable
                if self._loop is not None:
                    self._reopen_task = asyncio.get_running_loop().create_task(self._reopen_async())
                return
            old = self._session
            if old is None:  # closed while we were opening
                new.close()
                return
            self._swap(old, new)
        except Exception:  # noqa: BLE001 - a task nobody awaits: say it loudly
            log.exception("zenoh: replacing the session failed")

    def _swap(self, old: zenoh.Session, new: zenoh.Session) -> None:
        self._reopen_failing = False
        with self._lock:
            self._generation += 1
            self._stale = False
            entities = list(self._entities)
        for ent in entities:
            if ent._z is None:
                continue
            try:
                ent._z = ent._declare(new)
            except zenoh.ZError as e:
                log.error("zenoh: re-declaring %s on the new session failed: %s", ent.key, _clean(e))
        self._session = new
        self._watch_transports(new)
        self.reopened += 1
        log.warning("zenoh: the link to the router was lost; replaced the session by a new one (%s) and "
                    "declared %d entities again", new.zid(), len(entities))
        self.republish()
        try:
            old.close()
        except zenoh.ZError:
            pass
        for cb in list(self.on_reopen):
            try:
                cb()
            except Exception:  # noqa: BLE001 - a hook must not stop the others
                log.exception("on_reopen hook failed")

    def republish(self, keys: Iterable[str] | None = None) -> int:
        """Put again the newest payload of every publisher (or of those on ``keys``); returns how many.

        Receivers must treat a repeated message as a duplicate (every supcov message carries
        its tick): this is how messages lost while a link was down are made good.
        """
        wanted = None if keys is None else set(keys)
        n = 0
        for ent in list(self._entities):
            if isinstance(ent, Publisher) and ent.last is not None and (wanted is None or ent.key in wanted):
                try:
                    ent.put(ent.last)
                    n += 1
                except ZenohIOError as e:
                    log.warning("republishing on %s failed: %s", ent.key, e)
        return n

    @property
    def generation(self) -> int:
        """How many times the session was replaced (0: the first one)."""
        return self._generation

    @property
    def stale(self) -> bool:
        """Whether the session lost its router and has not been replaced yet."""
        return self._stale

    def close(self) -> None:
        """Undeclare the subscriptions (newest first), then close the session. Idempotent.

        Publishers and tokens are left to ``session.close()``: undeclaring a publisher
        first was seen to drop its messages still in flight (a process's last words,
        such as the world's final clock or a final stats report).
        """
        session, self._session = self._session, None
        self._loop = None  # no reopening from here on
        task, self._reopen_task = self._reopen_task, None
        if task is not None and not task.done():
            task.cancel()
        try:
            while self._entities:
                ent = self._entities[-1]
                if not isinstance(ent, Subscription):
                    ent._z = None
                    self._forget(ent)
                    continue
                try:
                    ent.undeclare()
                except Exception:  # noqa: BLE001 - keep going: the session must close
                    log.exception("undeclaring %s failed", ent.key)
                    self._forget(ent)
        finally:
            if session is not None and not session.is_closed():
                session.close()

    def __enter__(self) -> ZenohNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> ZenohNode:
        return self.start()

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        """The raw session (escape hatch for what this module does not wrap)."""
        if self._session is None:
            raise ZenohIOError("session is not open (call start())")
        return self._session

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    @property
    def is_open(self) -> bool:
        return self._session is not None

    @property
    def direct(self) -> bool:
        """Whether this node's callbacks run directly on the receiving thread (see :func:`_direct`)."""
        return (not _hosts_router) if self._direct is None else self._direct

    # declarations ---------------------------------------------------------------
    def _track(self, ent: _Entity) -> Any:
        with self._lock:
            self._entities.append(ent)
        return ent

    def _declare(self, cls: type, key: str, declare: Callable[[zenoh.Session], Any], what: str) -> Any:
        """Declare on the current session and track it (``declare`` is kept to redeclare it on a
        replacement session); a Zenoh error is one :class:`ZenohIOError` naming ``what``."""
        try:
            handle = declare(self.session)
        except zenoh.ZError as e:
            raise ZenohIOError(f"{what}: {_clean(e)}") from None
        return self._track(cls(self, handle, key, declare))

    def _forget(self, ent: _Entity) -> None:
        with self._lock:
            try:
                self._entities.remove(ent)
            except ValueError:
                pass

    def _callback_failed(self, key: str) -> None:
        with self._lock:
            self.callback_errors += 1
            first = key not in self._logged_error_keys
            self._logged_error_keys.add(key)
        if first:  # log the first failure per key expression with its traceback, then count
            log.exception("callback for %r raised (further errors are only counted)", key)

    def _trusted(self, gen: int) -> bool:
        """Whether a callback of session generation ``gen`` may deliver (Zenoh thread)."""
        if gen == self._generation and not self._stale:
            return True
        with self._lock:
            self.stale_samples += 1
        return False

    def subscribe(self, key_expr: str, callback: Callable[[str, bytes], None], *,
                  direct: bool | None = None) -> Subscription:
        """Call ``callback(key, payload)`` on a Zenoh thread for each sample on ``key_expr``.

        ``direct`` (default: the node's :attr:`direct`): on the link's receiving thread, in arrival
        order (see :func:`_direct`).  ``direct=False``: on a thread of this subscription's own, in the
        order of this subscription's samples, but not in order with any other subscription's.
        """
        if direct is None:
            direct = self.direct

        def declare(session: zenoh.Session) -> Any:
            gen = self._generation

            def on_sample(sample: zenoh.Sample) -> None:
                try:
                    if self._trusted(gen):
                        callback(str(sample.key_expr), sample.payload.to_bytes())
                except BaseException:  # noqa: BLE001 - never raise into Zenoh
                    self._callback_failed(key_expr)

            return session.declare_subscriber(key_expr, _direct(on_sample) if direct else on_sample)

        return self._declare(Subscription, key_expr, declare, f"subscribe {key_expr!r}")

    def publisher(
        self,
        key: str,
        *,
        congestion: Congestion = "block",
        priority: str | None = None,
        express: bool = False,
    ) -> Publisher:
        """A reliable publisher on ``key``.

        ``congestion="block"`` (default) waits for queue space: use it for state and
        commands, since DROP loses messages under a flood.  ``"drop"`` suits high-rate
        telemetry where the newest sample supersedes.  ``express`` skips batching
        (measured: no latency gain on loopback, 5x lower flood throughput).
        """
        if congestion not in _CONGESTION:
            raise ValueError(f"congestion {congestion!r}: one of {', '.join(_CONGESTION)}")
        if priority is not None and priority not in _PRIORITY:
            raise ValueError(f"priority {priority!r}: one of {', '.join(_PRIORITY)}")

        def declare(session: zenoh.Session) -> Any:
            return session.declare_publisher(
                key,
                congestion_control=_CONGESTION[congestion],
                priority=_PRIORITY[priority] if priority else None,
                express=express,
                reliability=zenoh.Reliability.RELIABLE,
            )

        return self._declare(Publisher, key, declare, f"publisher {key!r}")

    def put(self, key: str, payload: bytes, *, congestion: Congestion = "block") -> None:
        """One-off put (declare a :meth:`publisher` for repeated puts on a key)."""
        try:
            self.session.put(key, payload, congestion_control=_CONGESTION[congestion])
        except zenoh.ZError as e:
            raise ZenohIOError(f"put on {key!r} failed: {_clean(e)}") from None

    def declare_token(self, key: str) -> Token:
        """Announce ``key`` as alive until undeclared or this process goes away."""

        def declare(session: zenoh.Session) -> Any:
            return session.liveliness().declare_token(key)

        return self._declare(Token, key, declare, f"liveliness token {key!r}")

    def watch_liveliness(
        self,
        key_expr: str,
        on_appeared: Callable[[str], None],
        on_gone: Callable[[str], None],
        *,
        history: bool = True,
    ) -> Subscription:
        """Call ``on_appeared(key)``/``on_gone(key)`` (Zenoh thread) as tokens come and go.

        ``history=True`` also reports tokens already alive when this is declared (and
        again on a replacement session, so a token seen gone by a stale session
        reappears).  A stale session's events are dropped: when a client loses its
        router, Zenoh reports every remote token gone, which says nothing about them.
        """

        def declare(session: zenoh.Session) -> Any:
            gen = self._generation

            def on_sample(sample: zenoh.Sample) -> None:
                try:
                    if not self._trusted(gen):
                        return
                    key = str(sample.key_expr)
                    if sample.kind == zenoh.SampleKind.PUT:
                        on_appeared(key)
                    else:
                        on_gone(key)
                except BaseException:  # noqa: BLE001 - never raise into Zenoh
                    self._callback_failed(key_expr)

            return session.liveliness().declare_subscriber(key_expr, _direct(on_sample) if self.direct else on_sample,
                                                           history=history)

        return self._declare(Subscription, key_expr, declare, f"liveliness subscriber {key_expr!r}")
