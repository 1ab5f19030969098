"""``supcov router`` / ``python -m supcov.zenoh_io``: hold a router session open until stopped."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from typing import Callable

import zenoh

from supcov.zenoh_io.config import (DEFAULT_LEASE_MS, DEFAULT_PORT, LOOPBACK, ZenohConfigError, ZenohIOError,
                                    add_zenoh_arguments, make_config, zenoh_args_from_namespace)
from supcov.zenoh_io.session import ZenohNode
from supcov.zenoh_io.signals import install_stop_signals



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
