"""Zenoh configuration: private defaults, endpoint checks, the shared CLI flags, TLS.

Every session supcov opens is built here by :func:`make_config` from a :class:`ZenohArgs`:
loopback only unless told otherwise, multicast scouting off, a short lease (1 s) so that a
*frozen* process is seen gone quickly (the lease that matters is the one the token holder
announces, so every session sets it).
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import zenoh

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
    # This process's private key, instead of ``<certs>/<identity>.key`` (e.g. /proc/self/fd/N: a key the
    # launcher hands over in memory, supcov.security.keyfds).
    key: str | None = None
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
        if self.key is not None and self.certs is None:
            raise ZenohConfigError(f"--key {self.key!r}: only with --certs (a key without its certificate and CA)")
        if self.certs is not None:
            for f in self.tls_files().values():
                if not Path(f).is_file():
                    raise ZenohConfigError(f"--certs {self.certs!r}: no {Path(f).name} (make the directory with "
                                           "`supcov certs DIR SCENARIO`)")
            from supcov.security.certs import pem_problem   # cryptography: only for a secure process

            for key, f in self.tls_files().items():
                kind = "key" if key.endswith("private_key") else "certificate"
                own = (self.identity or "router") if key.endswith("_certificate") and "root" not in key else None
                problem = pem_problem(f, kind, own)
                if problem:
                    raise ZenohConfigError(f"--certs {self.certs!r}: {problem}")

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
                f"{side}_private_key": self.key or str(d / f"{name}.key")}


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
        "--key",
        metavar="FILE",
        default=None,
        help="with --certs: this process's private key from FILE instead of DIR/<its name>.key "
        "(`supcov run --secure` passes /proc/self/fd/N: a key kept in memory, never on disk)",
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
        key=getattr(ns, "key", None),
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
    tls_args = ZenohArgs(mode=mode, certs=args.certs, identity=args.identity, key=args.key)  # type: ignore[arg-type]
    for key, path in tls_args.tls_files().items():
        _insert(conf, f"transport/link/tls/{key}", path, "--certs")
    _insert(conf, "transport/link/tls/enable_mtls", True, "--certs")
    if mode == "router":
        # mTLS only: a plain listener next to it would let anyone in without a certificate.
        eps = json.loads(conf.get_json("listen/endpoints")) or []
        for ep in [e for lst in eps.values() for e in lst or []] if isinstance(eps, dict) else eps:
            if not str(ep).startswith("tls/"):
                raise ZenohConfigError(f"--certs: the router would also listen on {ep!r}; listen on tls/ only")
