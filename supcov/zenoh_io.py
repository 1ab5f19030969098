"""The one module that touches Zenoh: config, router, session lifecycle, asyncio bridge.

Everything else in supcov deals in key strings and ``bytes`` payloads (``supcov.wire``
does the encoding) and never imports ``zenoh``.

Topology (the default this module builds for)
---------------------------------------------
A **client star**: one session in mode ``router`` listens on one loopback port
(``tcp/127.0.0.1:7447`` unless told otherwise) and every other process (world, agents,
supervisors, recorder) connects to it in mode ``client``.  Why a star of clients:

* O(N) TCP links instead of a full mesh; clients reconnect by themselves after a router
  restart; TLS / auth / access control live in one place (the router's config).
* Peers that only know the router exchange nothing unless gossip is on *and* each peer
  listens on an endpoint the others can reach (measured: peers with no listen endpoint
  never match).  Peer mode is supported (gossip on, listen on an ephemeral loopback port
  by default) but the launcher uses clients.

Private defaults: nothing listens on other interfaces unless a ``--listen`` flag or the
``--config`` file says so, multicast scouting is off, and each session announces a
short lease (1 s) so that a *frozen* process is seen gone quickly.  The lease that
matters is the one the token holder announces, so every session sets it.  A killed
process is seen gone at once anyway (TCP reset, ~2 ms).

Threads: Zenoh calls callbacks on its own Python threads.  Callbacks here never block,
await or call Zenoh; they push onto a :class:`Bridge` (a deque guarded by a lock) and wake
the asyncio loop with ``call_soon_threadsafe`` only on the empty → non-empty transition.

Shutdown: an open session with a callback subscriber keeps the interpreter from exiting,
so :class:`ZenohNode` closes the session on every path (``finally``), after undeclaring
everything it declared.
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import json
import logging
import re
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Generic, Iterable, Literal, NamedTuple, TypeVar

import zenoh

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT_MS",
    "DEFAULT_LEASE_MS",
    "DEFAULT_PORT",
    "LOOPBACK",
    "Bridge",
    "Inbox",
    "LivelinessEvent",
    "LivelinessInbox",
    "Message",
    "Publisher",
    "Router",
    "RouterUnreachable",
    "StopSignals",
    "Subscription",
    "Token",
    "ZenohArgs",
    "ZenohConfigError",
    "ZenohIOError",
    "ZenohNode",
    "add_router_arguments",
    "add_zenoh_arguments",
    "check_endpoint",
    "free_tcp_port",
    "install_stop_signals",
    "main",
    "make_config",
    "open_router",
    "open_session",
    "open_session_waiting",
    "run_router",
    "serve",
    "wait_for_router",
    "zenoh_args_from_namespace",
]

log = logging.getLogger("supcov.zenoh")

Mode = Literal["peer", "client", "router"]
MODES: tuple[str, ...] = ("peer", "client", "router")
LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 7447  # Zenoh's usual router port, but bound to loopback only
DEFAULT_LEASE_MS = 1000  # keep-alive every lease/4 = 250 ms; frozen holder gone after ~1 s
# A client started a moment before its router (or during a router restart) retries for
# this long instead of failing at once (Zenoh's client default is "fail immediately").
DEFAULT_CONNECT_TIMEOUT_MS = 5000


class ZenohConfigError(ValueError):
    """Bad Zenoh CLI input or config file; the message names the argument."""


class ZenohIOError(RuntimeError):
    """A Zenoh operation failed (session closed, router unreachable, ...)."""


class RouterUnreachable(ZenohIOError):
    """A client found no router within the time it was given to wait."""


def _clean(err: BaseException) -> str:
    # Zenoh errors end with "at /root/.cargo/.../file.rs:123." – noise for users.
    return re.sub(r"\s+at /\S+:\d+\.?", "", str(err)).strip()


# --------------------------------------------------------------------------- config

_IP_PROTOCOLS = {"tcp", "udp", "tls", "quic", "ws"}
_OTHER_PROTOCOLS = {"unixsock-stream", "unixpipe", "serial", "vsock"}
_ENDPOINT = re.compile(r"^(?P<proto>[a-z][a-z0-9-]*)/(?P<addr>[^?#]+)(?P<rest>[?#].*)?$")
_HOST_PORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>\d{1,5})$")


def check_endpoint(endpoint: str, what: str = "endpoint", *, allow_port_zero: bool = False) -> str:
    """Return ``endpoint`` if it looks like ``<proto>/<host>:<port>[?meta][#conf]``.

    Raises :class:`ZenohConfigError` naming ``what`` (e.g. ``--connect``).  Zenoh itself
    accepts ``tcp/127.0.0.1`` (no port) and unknown protocols, failing only later.
    """
    example = f"e.g. tcp/{LOOPBACK}:{DEFAULT_PORT}"
    m = _ENDPOINT.match(endpoint) if isinstance(endpoint, str) else None
    if m is None:
        raise ZenohConfigError(
            f"{what} {endpoint!r} is not a Zenoh endpoint: expected <protocol>/<host>:<port>, {example}"
        )
    proto, addr = m["proto"], m["addr"]
    if proto in _OTHER_PROTOCOLS:
        return endpoint
    if proto not in _IP_PROTOCOLS:
        known = ", ".join(sorted(_IP_PROTOCOLS | _OTHER_PROTOCOLS))
        raise ZenohConfigError(f"{what} {endpoint!r}: unknown protocol {proto!r} (one of {known})")
    hp = _HOST_PORT.match(addr)
    if hp is None:
        raise ZenohConfigError(f"{what} {endpoint!r}: expected {proto}/<host>:<port>, {example}")
    port = int(hp["port"])
    if port > 65535 or (port == 0 and not allow_port_zero):
        lo = 0 if allow_port_zero else 1
        raise ZenohConfigError(f"{what} {endpoint!r}: port must be in {lo}..65535")
    return endpoint


@dataclass
class ZenohArgs:
    """What a process needs to join the Zenoh network.

    ``mode=None`` means: the ``--config`` file's mode, else ``"client"``.  Empty
    ``connect``/``listen`` mean: the file's endpoints, else the private defaults
    (client → connect ``tcp/127.0.0.1:7447``; router → listen on it; peer → listen on an
    ephemeral loopback port).  ``lease_ms``/``connect_timeout_ms`` apply unless the file
    sets them (``None``: leave Zenoh's value).
    """

    mode: Mode | None = None
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config_file: str | None = None
    lease_ms: int | None = DEFAULT_LEASE_MS
    connect_timeout_ms: int | None = DEFAULT_CONNECT_TIMEOUT_MS
    # Mutual TLS: a directory written by ``supcov certs`` and this process's identity in it
    # (the router's is "router"); with it the default endpoints are tls/ and a router
    # refuses to listen on anything but tls/.
    certs: str | None = None
    identity: str | None = None
    # The router's ``access_control`` section (see supcov.security.acl), or None.
    access_control: dict | None = None

    def validate(self) -> None:
        """Raise :class:`ZenohConfigError` naming the first bad field."""
        if self.mode is not None and self.mode not in MODES:
            raise ZenohConfigError(f"--mode {self.mode!r}: must be one of {', '.join(MODES)}")
        for ep in self.connect:
            check_endpoint(ep, "--connect")
        for ep in self.listen:
            check_endpoint(ep, "--listen", allow_port_zero=True)
        if self.lease_ms is not None and not (isinstance(self.lease_ms, int) and self.lease_ms > 0):
            raise ZenohConfigError(f"lease_ms {self.lease_ms!r}: must be a positive integer (ms)")
        if self.connect_timeout_ms is not None and not (
            isinstance(self.connect_timeout_ms, int) and self.connect_timeout_ms >= -1
        ):
            raise ZenohConfigError(f"connect_timeout_ms {self.connect_timeout_ms!r}: must be >= -1 (-1 = forever)")
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ZenohConfigError(f"--config {self.config_file!r}: no such file")
        if self.certs is not None:
            for f in self.tls_files().values():
                if not Path(f).is_file():
                    raise ZenohConfigError(f"--certs {self.certs!r}: no {Path(f).name} (make the directory with "
                                           "`supcov certs DIR SCENARIO`)")

    def tls_files(self) -> dict[str, str]:
        """Config key (under transport/link/tls) → file, for :attr:`certs` and :attr:`identity`."""
        if self.certs is None:
            return {}
        d = Path(self.certs)
        name = self.identity or ("router" if self.mode == "router" else None)
        if name is None:
            raise ZenohConfigError(f"--certs {self.certs!r}: this process has no identity to pick a certificate")
        side = "listen" if self.mode == "router" else "connect"
        return {"root_ca_certificate": str(d / "ca.pem"), f"{side}_certificate": str(d / f"{name}.pem"),
                f"{side}_private_key": str(d / f"{name}.key")}


def _endpoint_type(what: str, allow_port_zero: bool) -> Callable[[str], str]:
    def parse(value: str) -> str:
        try:
            return check_endpoint(value, what, allow_port_zero=allow_port_zero)
        except ZenohConfigError as e:
            # argparse prefixes "argument --connect: ", so drop our own prefix.
            raise argparse.ArgumentTypeError(str(e).removeprefix(what + " ")) from None

    parse.__name__ = "endpoint"
    return parse


def add_zenoh_arguments(parser: argparse.ArgumentParser, *, default_mode: Mode | None = None) -> None:
    """Add ``--mode --connect --listen --config`` (a group titled "zenoh")."""
    g = parser.add_argument_group("zenoh", "How this process joins the Zenoh network (loopback only by default).")
    g.add_argument(
        "--mode",
        choices=MODES,
        default=default_mode,
        help=f"session mode (default: {default_mode})" if default_mode else
        "session mode (default: the --config file's, else 'client' connecting to a router)",
    )
    g.add_argument(
        "--connect",
        "-e",
        action="append",
        metavar="ENDPOINT",
        type=_endpoint_type("--connect", False),
        help=f"endpoint to connect to, repeatable (default for clients: tcp/{LOOPBACK}:{DEFAULT_PORT})",
    )
    g.add_argument(
        "--listen",
        "-l",
        action="append",
        metavar="ENDPOINT",
        type=_endpoint_type("--listen", True),
        help=f"endpoint to listen on, repeatable; use tcp/0.0.0.0:PORT to accept other hosts "
        f"(default: router tcp/{LOOPBACK}:{DEFAULT_PORT}, peer tcp/{LOOPBACK}:0, client none)",
    )
    g.add_argument(
        "--certs",
        metavar="DIR",
        default=None,
        help="mutual TLS with the certificates `supcov certs` wrote to DIR (this process presents its own, "
        "named after its role); default endpoints become tls/",
    )
    g.add_argument(
        "--config",
        dest="zenoh_config",
        metavar="FILE",
        help="Zenoh config file (JSON5, .json5/.json/.yaml); loaded first, the flags above override it",
    )


def zenoh_args_from_namespace(ns: argparse.Namespace, **overrides: Any) -> ZenohArgs:
    """Build :class:`ZenohArgs` from a namespace filled by :func:`add_zenoh_arguments`."""
    args = ZenohArgs(
        mode=getattr(ns, "mode", None),
        connect=list(getattr(ns, "connect", None) or []),
        listen=list(getattr(ns, "listen", None) or []),
        config_file=getattr(ns, "zenoh_config", None),
        certs=getattr(ns, "certs", None),
    )
    for k, v in overrides.items():
        setattr(args, k, v)
    return args


_CLIENT_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
_PRISTINE = zenoh.Config()  # Zenoh's defaults, to tell "the file set this" from "unset"


def _unset(conf: zenoh.Config, key: str) -> bool:
    # Config has no "is set" query; a value equal to Zenoh's default counts as unset
    # (so a file that spells out a default, e.g. lease 10000, gets ours instead).
    return conf.get_json(key) == _PRISTINE.get_json(key)


def _insert(conf: zenoh.Config, key: str, value: Any, what: str) -> None:
    try:
        conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as e:
        raise ZenohConfigError(f"{what}: {_clean(e)}") from None


def _check_file_endpoints(conf: zenoh.Config, path: str) -> None:
    for section in ("connect", "listen"):
        eps = json.loads(conf.get_json(f"{section}/endpoints"))
        lists = eps.values() if isinstance(eps, dict) else [eps]
        for lst in lists:
            for ep in lst or []:
                check_endpoint(ep, f"--config {path!r} {section}/endpoints", allow_port_zero=section == "listen")


def make_config(args: ZenohArgs | None = None) -> zenoh.Config:
    """Build a private :class:`zenoh.Config`: file first, explicit flags override, defaults fill.

    Raises :class:`ZenohConfigError` with one message naming the bad argument.
    """
    args = args or ZenohArgs()
    args.validate()
    if args.config_file:
        try:
            conf = zenoh.Config.from_file(args.config_file)
        except zenoh.ZError as e:
            raise ZenohConfigError(f"--config {args.config_file!r}: {_clean(e)}") from None
        _check_file_endpoints(conf, args.config_file)
    else:
        conf = zenoh.Config()

    mode: str = args.mode or json.loads(conf.get_json("mode")) or "client"
    _insert(conf, "mode", mode, "--mode")
    proto = "tls" if args.certs else "tcp"

    if args.connect:
        _insert(conf, "connect/endpoints", args.connect, "--connect")
    elif mode == "client" and _unset(conf, "connect/endpoints"):
        _insert(conf, "connect/endpoints", [f"{proto}/{LOOPBACK}:{DEFAULT_PORT}"], "--connect")

    if args.listen:
        _insert(conf, "listen/endpoints", args.listen, "--listen")
    elif _unset(conf, "listen/endpoints"):
        # Zenoh's default listens on tcp/[::] (all interfaces): never keep it.
        default_listen = {
            "router": [f"{proto}/{LOOPBACK}:{DEFAULT_PORT}"],
            # Peers must be reachable by each other (gossip hands out listen locators).
            "peer": [f"tcp/{LOOPBACK}:0"],
            "client": [],
        }[mode]
        _insert(conf, "listen/endpoints", default_listen, "--listen")

    if _unset(conf, "scouting/multicast/enabled"):
        _insert(conf, "scouting/multicast/enabled", False, "scouting/multicast/enabled")
    if mode in ("peer", "router") and _unset(conf, "scouting/gossip/enabled"):
        # Peers learn about each other only through gossip (relayed by the router).
        _insert(conf, "scouting/gossip/enabled", True, "scouting/gossip/enabled")
    if mode == "router" and _unset(conf, "scouting/delay"):
        # With multicast off a router has nothing to scout; this cuts open() from 0.5 s to ~2 ms.
        _insert(conf, "scouting/delay", 0, "scouting/delay")
    if args.lease_ms is not None and _unset(conf, "transport/link/tx/lease"):
        _insert(conf, "transport/link/tx/lease", args.lease_ms, "lease_ms")
    if mode == "client" and args.connect_timeout_ms is not None and _unset(conf, "connect/timeout_ms"):
        _insert(conf, "connect/timeout_ms", args.connect_timeout_ms, "connect_timeout_ms")
    if mode == "client" and _unset(conf, "connect/retry"):
        # Zenoh's retry starts at 1 s and backs off to 4 s; 100 ms → 1 s makes a client
        # started just before its router (or a router restart) cost ≤ ~1 s, not up to 4 s.
        _insert(conf, "connect/retry", _CLIENT_RETRY, "connect/retry")
    if args.certs:
        _apply_tls(conf, args, mode)
    if args.access_control is not None:
        _insert(conf, "access_control", args.access_control, "access_control")
    return conf


def _apply_tls(conf: zenoh.Config, args: ZenohArgs, mode: str) -> None:
    tls_args = ZenohArgs(mode=mode, certs=args.certs, identity=args.identity)  # type: ignore[arg-type]
    for key, path in tls_args.tls_files().items():
        _insert(conf, f"transport/link/tls/{key}", path, "--certs")
    _insert(conf, "transport/link/tls/enable_mtls", True, "--certs")
    if mode == "router":
        # mTLS only: a plain listener next to it would let anyone in without a certificate.
        eps = json.loads(conf.get_json("listen/endpoints")) or []
        for ep in [e for lst in eps.values() for e in lst or []] if isinstance(eps, dict) else eps:
            if not str(ep).startswith("tls/"):
                raise ZenohConfigError(f"--certs: the router would also listen on {ep!r}; listen on tls/ only")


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


# --------------------------------------------------------------------------- ports, router


def free_tcp_port(host: str = LOOPBACK) -> int:
    """A TCP port that was free on ``host`` a moment ago (bind port 0, read it, close).

    Another process (a parallel pytest-xdist worker, or any outgoing connection, which
    draws from the same ephemeral range) may take it before you bind it: callers that
    bind should retry, as :func:`open_router` does when it picks the port itself.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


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
        p = port if port is not None else free_tcp_port(host)
        endpoint = f"{'tls' if base.certs else 'tcp'}/{host}:{p}"
        ra = ZenohArgs(
            mode="router",
            connect=list(base.connect),
            listen=[endpoint],
            config_file=base.config_file,
            lease_ms=base.lease_ms,
            certs=base.certs,
            identity="router" if base.certs else None,
            access_control=base.access_control,
        )
        try:
            return Router(zenoh.open(make_config(ra)), p, endpoint)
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


# --------------------------------------------------------------------------- bridge

T = TypeVar("T")


class Message(NamedTuple):
    key: str
    payload: bytes
    t: float  # arrival time (Bridge clock, monotonic by default)


class LivelinessEvent(NamedTuple):
    key: str
    alive: bool  # True: token appeared, False: token gone
    t: float


class Bridge(Generic[T]):
    """Hand items from Zenoh threads to one asyncio consumer, never blocking the producer.

    ``push`` (any thread) appends under a lock and, only when the queue went from empty to
    non-empty, wakes the loop with ``call_soon_threadsafe``.  The consumer awaits
    :meth:`wait` and takes everything with :meth:`drain`.  ``maxlen=None`` is unbounded
    (lockstep: nothing may be lost); with ``maxlen`` the *oldest* item is dropped and
    counted (realtime: newest data wins).  The loop is the running one at the first
    ``wait``/``get`` unless given.
    """

    def __init__(self, maxlen: int | None = None, *, loop: asyncio.AbstractEventLoop | None = None) -> None:
        if maxlen is not None and maxlen < 1:
            raise ValueError(f"maxlen must be >= 1 or None, got {maxlen}")
        self.maxlen = maxlen
        self._q: collections.deque[T] = collections.deque()
        # The lock makes "was empty" and the append one step; without it two producer
        # threads and a draining consumer can lose a wake-up.
        self._lock = threading.Lock()
        self._loop = loop
        self._event = asyncio.Event()
        self.received = 0
        self.dropped = 0
        self.errors = 0

    # producer side (Zenoh threads) -------------------------------------------------
    def push(self, item: T) -> None:
        """Queue ``item``; never raises, never blocks beyond a short lock."""
        try:
            with self._lock:
                was_empty = not self._q
                if self.maxlen is not None and len(self._q) >= self.maxlen:
                    self._q.popleft()
                    self.dropped += 1
                self._q.append(item)
                self.received += 1
                loop = self._loop
            if was_empty and loop is not None:
                try:
                    loop.call_soon_threadsafe(self._event.set)
                except RuntimeError:  # loop closed during shutdown: nobody is waiting
                    pass
        except BaseException:  # noqa: BLE001 - a callback must never raise into Zenoh
            self.errors += 1

    # consumer side (event loop) ----------------------------------------------------
    def _bind(self) -> None:
        loop = asyncio.get_running_loop()
        if self._loop is None:
            with self._lock:
                self._loop = loop
        elif self._loop is not loop:
            raise RuntimeError("a Bridge serves one event loop")

    def __len__(self) -> int:
        return len(self._q)

    def drain(self, max_items: int | None = None) -> list[T]:
        """Take up to ``max_items`` (all by default) queued items, oldest first."""
        with self._lock:
            if max_items is None or max_items >= len(self._q):
                items = list(self._q)
                self._q.clear()
            else:
                items = [self._q.popleft() for _ in range(max_items)]
        return items

    async def wait(self, timeout: float | None = None) -> bool:
        """Wait until an item is queued; ``False`` on timeout."""
        self._bind()
        loop = asyncio.get_running_loop()
        deadline = None if timeout is None else loop.time() + timeout
        while True:
            with self._lock:
                if self._q:
                    return True
                # Cleared under the lock: a push after this sees "empty" and sets it again.
                self._event.clear()
            if deadline is None:
                await self._event.wait()
                continue
            remaining = deadline - loop.time()
            if remaining <= 0:
                return False
            try:
                async with asyncio.timeout(remaining):
                    await self._event.wait()
            except TimeoutError:
                pass  # loop re-checks the queue once more, then returns False

    async def get(self, timeout: float | None = None) -> T:
        """The oldest item, waiting for one; :class:`TimeoutError` after ``timeout``."""
        while True:
            if not await self.wait(timeout):
                raise TimeoutError("no message within timeout")
            items = self.drain(1)
            if items:
                return items[0]

    def stats(self) -> dict[str, int]:
        return {
            "received": self.received,
            "dropped_messages": self.dropped,
            "callback_errors": self.errors,
            "queued": len(self._q),
        }


class _StampedBridge(Bridge[T]):
    """A bridge whose items carry the arrival time from ``clock``."""

    def __init__(
        self,
        maxlen: int | None = None,
        *,
        loop: asyncio.AbstractEventLoop | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(maxlen, loop=loop)
        self.clock = clock  # e.g. time.time_ns for a recorder's log time


class Inbox(_StampedBridge[Message]):
    """Bridge of :class:`Message`; pass ``inbox.on_sample`` to :meth:`ZenohNode.subscribe`."""

    def on_sample(self, key: str, payload: bytes) -> None:
        self.push(Message(key, payload, self.clock()))


class LivelinessInbox(_StampedBridge[LivelinessEvent]):
    """Bridge of :class:`LivelinessEvent`; pass ``on_appeared``/``on_gone`` to ``watch_liveliness``."""

    def on_appeared(self, key: str) -> None:
        self.push(LivelinessEvent(key, True, self.clock()))

    def on_gone(self, key: str) -> None:
        self.push(LivelinessEvent(key, False, self.clock()))


# --------------------------------------------------------------------------- node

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
    :meth:`watch_liveliness` run on Zenoh threads: keep them to a :class:`Bridge` push.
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

    def __init__(self, config: zenoh.Config | ZenohArgs | None = None) -> None:
        if config is None or isinstance(config, ZenohArgs):
            config = make_config(config)
        self._conf = config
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

    # declarations ---------------------------------------------------------------
    def _track(self, ent: _Entity) -> Any:
        with self._lock:
            self._entities.append(ent)
        return ent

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

    def subscribe(self, key_expr: str, callback: Callable[[str, bytes], None]) -> Subscription:
        """Call ``callback(key, payload)`` on a Zenoh thread for each sample on ``key_expr``."""

        def declare(session: zenoh.Session) -> Any:
            gen = self._generation

            def on_sample(sample: zenoh.Sample) -> None:
                try:
                    if self._trusted(gen):
                        callback(str(sample.key_expr), sample.payload.to_bytes())
                except BaseException:  # noqa: BLE001 - never raise into Zenoh
                    self._callback_failed(key_expr)

            return session.declare_subscriber(key_expr, on_sample)

        try:
            sub = declare(self.session)
        except zenoh.ZError as e:
            raise ZenohIOError(f"subscribe {key_expr!r}: {_clean(e)}") from None
        return self._track(Subscription(self, sub, key_expr, declare))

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

        try:
            pub = declare(self.session)
        except zenoh.ZError as e:
            raise ZenohIOError(f"publisher {key!r}: {_clean(e)}") from None
        return self._track(Publisher(self, pub, key, declare))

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

        try:
            tok = declare(self.session)
        except zenoh.ZError as e:
            raise ZenohIOError(f"liveliness token {key!r}: {_clean(e)}") from None
        return self._track(Token(self, tok, key, declare))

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

            return session.liveliness().declare_subscriber(key_expr, on_sample, history=history)

        try:
            sub = declare(self.session)
        except zenoh.ZError as e:
            raise ZenohIOError(f"liveliness subscriber {key_expr!r}: {_clean(e)}") from None
        return self._track(Subscription(self, sub, key_expr, declare))


# --------------------------------------------------------------------------- signals


class StopSignals:
    """Handle returned by :func:`install_stop_signals`."""

    def __init__(self, loop: asyncio.AbstractEventLoop, stop_event: asyncio.Event, sigs: Iterable[int], escalate: bool):
        self._loop = loop
        self._stop = stop_event
        self._sigs = tuple(sigs)
        self._escalate = escalate
        self.signum: int | None = None  # the first signal received
        for s in self._sigs:
            loop.add_signal_handler(s, self._on_signal, s)

    def _on_signal(self, signum: int) -> None:
        if self.signum is None or not self._escalate:
            self.signum = self.signum or signum
            self._stop.set()
            return
        # A second signal while shutting down (ros2-launch style SIGINT → SIGTERM): hand
        # it to the default disposition – SIGTERM terminates, SIGINT raises
        # KeyboardInterrupt, which asyncio.run turns into cancellation of the main task.
        self.remove()
        signal.raise_signal(signum)

    def remove(self) -> None:
        for s in self._sigs:
            try:
                self._loop.remove_signal_handler(s)
            except (RuntimeError, ValueError):  # loop closed / not main thread
                pass


def install_stop_signals(
    loop: asyncio.AbstractEventLoop,
    stop_event: asyncio.Event,
    signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM),
    *,
    escalate: bool = True,
) -> StopSignals:
    """SIGINT/SIGTERM set ``stop_event`` (main then shuts down cleanly); a repeat kills.

    Call from the main thread with the running loop (``asyncio.get_running_loop()``).
    """
    return StopSignals(loop, stop_event, signals, escalate)


# --------------------------------------------------------------------------- CLI: a router


async def serve(conf: zenoh.Config, *, announce: Callable[[str], None] = print) -> None:
    """Hold a session (normally a router) open until SIGINT/SIGTERM."""
    stop = asyncio.Event()
    sigs = install_stop_signals(asyncio.get_running_loop(), stop)
    try:
        with ZenohNode(conf) as node:
            mode = json.loads(conf.get_json("mode"))
            listen = json.loads(conf.get_json("listen/endpoints"))
            announce(f"zenoh {mode} {node.zid} listening on {' '.join(listen) or '-'}")
            await stop.wait()
    finally:
        sigs.remove()


def main(conf: zenoh.Config) -> None:
    asyncio.run(serve(conf))


ROUTER_DESCRIPTION = (
    "Run a Zenoh router: the hub every process of a multi-host run connects to as a client. "
    f"It listens on tcp/{LOOPBACK}:{DEFAULT_PORT} unless --listen or the --config file says otherwise "
    "(tcp/<this host's address>:7447 to accept other hosts); multicast scouting stays off. "
    "Stop it with Ctrl-C or SIGTERM. Exit status 2 for a bad option or config file, 1 when it cannot listen."
)


def add_router_arguments(parser: argparse.ArgumentParser, *, lease_ms: int = DEFAULT_LEASE_MS) -> None:
    """The router's options: the Zenoh ones (mode defaults to ``router``) and ``--lease-ms``."""
    add_zenoh_arguments(parser, default_mode="router")
    parser.add_argument(
        "--lease-ms", type=int, default=lease_ms,
        help=f"lease this router announces: its clients drop the link after this long without hearing from it "
        f"(default {lease_ms} ms; a lease in the --config file wins)",
    )


def run_router(ns: argparse.Namespace, prog: str) -> int:
    """Run a router from arguments added by :func:`add_router_arguments`; returns the exit status.

    Every expected failure is one line on stderr: a bad option or config file (status 2), an
    address that cannot be bound (status 1).
    """
    if not ns.lease_ms > 0:
        print(f"{prog}: --lease-ms must be > 0", file=sys.stderr)
        return 2
    try:
        conf = make_config(zenoh_args_from_namespace(ns, lease_ms=ns.lease_ms))
    except ZenohConfigError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    try:
        main(conf)
    except ZenohIOError as e:
        print(f"{prog}: {e}", file=sys.stderr, flush=True)
        return 1
    except KeyboardInterrupt:  # a second Ctrl-C while closing
        return 130
    return 0


def router_cli(argv: list[str] | None = None) -> None:
    prog = "python -m supcov.zenoh_io"
    parser = argparse.ArgumentParser(prog=prog, description=ROUTER_DESCRIPTION)
    add_router_arguments(parser)
    raise SystemExit(run_router(parser.parse_args(argv), prog))


if __name__ == "__main__":
    router_cli()
