"""The one package that touches Zenoh: config, router, session lifecycle, asyncio bridge.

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

Threads: Zenoh calls callbacks on its own threads (directly on the link's receiving
thread: no thread per subscription, samples in arrival order).  Callbacks here never block,
await or call Zenoh; they push onto a :class:`Bridge` (a deque guarded by a lock) and wake
the asyncio loop with ``call_soon_threadsafe`` only on the empty → non-empty transition.

Shutdown: an open session with a callback subscriber keeps the interpreter from exiting,
so :class:`ZenohNode` closes the session on every path (``finally``), after undeclaring
everything it declared.

Modules: :mod:`~supcov.zenoh_io.config` (flags, private defaults, TLS),
:mod:`~supcov.zenoh_io.bridge` (thread → asyncio), :mod:`~supcov.zenoh_io.session`
(sessions, routers, :class:`ZenohNode`), :mod:`~supcov.zenoh_io.signals` and
:mod:`~supcov.zenoh_io.router` (the router command).  Everything is re-exported here.
"""

from __future__ import annotations

from supcov.zenoh_io.bridge import Bridge, Inbox, LivelinessEvent, LivelinessInbox, Message
from supcov.zenoh_io.config import (DEFAULT_CONNECT_TIMEOUT_MS, DEFAULT_LEASE_MS, DEFAULT_PORT, LOOPBACK, MODES,
                                    RouterUnreachable, ZenohArgs, ZenohConfigError, ZenohIOError,
                                    add_zenoh_arguments, check_endpoint, make_config, zenoh_args_from_namespace)
from supcov.zenoh_io.router import ROUTER_DESCRIPTION, add_router_arguments, main, router_cli, run_router, serve
from supcov.zenoh_io.session import (Publisher, Router, Subscription, Token, ZenohNode, free_tcp_port, open_router,
                                     open_session, open_session_waiting, wait_for_router)
from supcov.zenoh_io.signals import StopSignals, install_stop_signals

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT_MS",
    "DEFAULT_LEASE_MS",
    "DEFAULT_PORT",
    "LOOPBACK",
    "MODES",
    "ROUTER_DESCRIPTION",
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
    "router_cli",
    "run_router",
    "serve",
    "wait_for_router",
    "zenoh_args_from_namespace",
]
