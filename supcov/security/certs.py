"""A private CA and one certificate per process of a run (mutual TLS on the Zenoh router).

The certificate's common name *is* the process's identity: the router's access control
(:mod:`supcov.security.acl`) grants rights per common name.  :func:`identity` is the one
mapping from (role, team, index) to that name; every caller uses it.

Files written to a directory: ``ca.pem`` (the CA certificate, the only thing every process
trusts), ``<name>.pem`` (certificate) and ``<name>.key`` (PKCS#8 private key, mode 0600).
The CA's own key is not kept: a run's set of identities is fixed when the certificates are
made, so nobody can mint another one later (make a new set instead).  Keys are ECDSA P-256
(fast to make and to handshake with; rustls, inside Zenoh, accepts them).
"""

from __future__ import annotations

import datetime as _dt
import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

ROUTER = "router"
DEFAULT_ROUTER_HOSTS = ("127.0.0.1", "localhost")
VALID_DAYS = 30  # a run's certificates are throw-away; a deployment regenerates them
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
# Roles with one process per run, and the roles that take a team (and an index).
SINGLE_ROLES = ("router", "world", "recorder", "launcher")


class CertError(ValueError):
    """Bad input for certificate generation; the message names the problem."""


def identity(role: str, team: str | None = None, index: int | None = None) -> str:
    """The identity (certificate common name) of one process.

    ``router``, ``world``, ``recorder``, ``launcher`` (the launcher's watching session),
    ``supervisor-<team>``, ``agent-<team>-<index>``.
    """
    if role in SINGLE_ROLES:
        if team is not None or index is not None:
            raise CertError(f"role {role!r} takes no team or index")
        return role
    if role == "supervisor":
        if team is None or index is not None:
            raise CertError("a supervisor identity needs a team and no index")
        return f"supervisor-{_check(team, 'team')}"
    if role == "agent":
        if team is None or index is None or index < 0:
            raise CertError("an agent identity needs a team and an index >= 0")
        return f"agent-{_check(team, 'team')}-{int(index)}"
    raise CertError(f"unknown role {role!r} (one of {', '.join(SINGLE_ROLES)}, supervisor, agent)")


def identity_of_node(role: str, name: str) -> str:
    """The identity of a node from its runtime role and name (``agent``/``t0/1`` → ``agent-t0-1``)."""
    if role == "agent":
        team, _, idx = name.partition("/")
        if not idx.isdigit():
            raise CertError(f"agent name {name!r} is not <team>/<index>")
        return identity("agent", team, int(idx))
    if role == "supervisor":
        return identity("supervisor", name)
    return identity(role)


def run_identities(sc) -> list[str]:
    """Every client identity of a run of scenario ``sc`` (the router excluded)."""
    names = [identity("world"), identity("recorder"), identity("launcher")]
    names += [identity("supervisor", t.name) for t in sc.teams]
    names += [identity("agent", team, i) for team, i in sc.agent_ids()]
    return names


def _check(value: str, what: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise CertError(f"{what} {value!r} may contain only letters, digits, '_' and '-'")
    return value


@dataclass(frozen=True)
class CertPaths:
    """Where one identity's files are in a certificate directory."""

    ca: Path
    cert: Path
    key: Path


def paths(directory: str | os.PathLike, name: str) -> CertPaths:
    d = Path(directory)
    return CertPaths(d / "ca.pem", d / f"{name}.pem", d / f"{name}.key")


def _san_entries(hosts: Iterable[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for h in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            if not re.match(r"^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$", h):
                raise CertError(f"router host {h!r} is neither an IP address nor a DNS name") from None
            out.append(x509.DNSName(h))
    return out


def _name(cn: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "supcov"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    """A private key as unencrypted PKCS#8 PEM (what Zenoh's TLS reads)."""
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key_pem(key)
    # Created 0600 from the start (no window in which the key is world-readable).
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(path, 0o600)  # an existing file keeps its old mode through O_CREAT


def write_certs(directory: str | os.PathLike, names: Iterable[str], *,
                router_hosts: Iterable[str] = DEFAULT_ROUTER_HOSTS, valid_days: int = VALID_DAYS,
                keys_in: dict[str, bytes] | None = None) -> list[str]:
    """Write a fresh CA and a certificate for ``router`` plus each of ``names``; returns the names written.

    ``keys_in``: put each private key there (name → PEM bytes) instead of into ``<name>.key``, so that
    no key ever reaches the directory (``supcov run --secure`` hands them to its children in memory).

    ``router_hosts`` are the IP addresses / DNS names clients dial (the router certificate's
    subjectAltNames: a client refuses a router whose certificate does not name the address
    it connected to).  Raises :class:`CertError` for a bad name or host, ``OSError`` if the
    directory cannot be written.
    """
    names = [ROUTER] + [n for n in names if n != ROUTER]
    for n in names:
        _check(n, "identity")
    if len(set(names)) != len(names):
        raise CertError("identities must be unique")
    hosts = list(router_hosts)
    if not hosts:
        raise CertError("the router certificate needs at least one host")
    sans = _san_entries(hosts)
    if not valid_days > 0:
        raise CertError(f"valid_days must be > 0, got {valid_days}")
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    now = _dt.datetime.now(_dt.timezone.utc) - _dt.timedelta(minutes=5)  # tolerate small clock skew
    until = now + _dt.timedelta(days=valid_days)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name("supcov run CA")
    ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
               .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now).not_valid_after(until)
               .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
               .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False, key_encipherment=False,
                                            data_encipherment=False, key_agreement=False, key_cert_sign=True,
                                            crl_sign=True, encipher_only=False, decipher_only=False), critical=True)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
               .sign(ca_key, hashes.SHA256()))
    (d / "ca.pem").write_bytes(ca_cert.public_bytes(serialization.Encoding.PEM))

    for n in names:
        key = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder().subject_name(_name(n)).issuer_name(ca_name)
             .public_key(key.public_key()).serial_number(x509.random_serial_number())
             .not_valid_before(now).not_valid_after(until)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False, key_encipherment=False,
                                          data_encipherment=False, key_agreement=False, key_cert_sign=False,
                                          crl_sign=False, encipher_only=False, decipher_only=False), critical=True)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
        if n == ROUTER:
            b = (b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
                 .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False))
        else:
            b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        cert = b.sign(ca_key, hashes.SHA256())
        p = paths(d, n)
        if keys_in is None:
            _write_key(p.key, key)
        else:
            keys_in[n] = key_pem(key)
        p.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return names


MAX_PEM_BYTES = 1 << 20   # a certificate or key is about 1 KiB; a CA bundle some hundreds


def read_pem_file(path: str | os.PathLike) -> bytes:
    """A certificate or key file's bytes; ValueError if it is not a regular file of at most MAX_PEM_BYTES.

    Whoever hands over a run folder decides what its ``certs/ca.pem`` is: a FIFO would block the read
    for ever, a sparse file of gigabytes would be read whole into memory.
    """
    import stat as _stat

    st = os.stat(path)
    if not _stat.S_ISREG(st.st_mode):
        raise ValueError(f"{path} is not a regular file")
    if st.st_size > MAX_PEM_BYTES:
        raise ValueError(f"{path} has {st.st_size} bytes, more than a PEM file's {MAX_PEM_BYTES}")
    with open(path, "rb") as fh:
        data = fh.read(MAX_PEM_BYTES + 1)
    if len(data) > MAX_PEM_BYTES:
        raise ValueError(f"{path} grew beyond {MAX_PEM_BYTES} bytes while read")
    return data


def common_name(cert_path: str | os.PathLike) -> str:
    """The common name of a PEM certificate (for checks and error messages)."""
    cert = x509.load_pem_x509_certificate(read_pem_file(cert_path))
    return cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value


def pem_problem(path: str | os.PathLike, kind: str, name: str | None = None) -> str | None:
    """None if ``path`` holds a PEM ``kind`` ("certificate" or "key"; a certificate named ``name`` if given), else why not.

    Zenoh given an unreadable certificate or key only fails to connect, which reads like a router that is
    not up: checking first names the file instead.
    """
    try:
        data = read_pem_file(path)
        if kind == "key":
            serialization.load_pem_private_key(data, password=None)
            return None
        cert = x509.load_pem_x509_certificate(data)
    except (OSError, ValueError, TypeError) as exc:
        why = str(exc).split(". See ")[0]   # cryptography appends a link to its FAQ
        return f"{path} is not a PEM {'private key' if kind == 'key' else 'certificate'} ({why})"
    if name is not None:
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        got = cn[0].value if cn else None
        if got != name:
            return f"{path} is the certificate of {got!r}, not of {name!r}"
    return None
