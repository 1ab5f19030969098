"""Certificates: one per identity, signed by a fresh CA, keys private, router named for its hosts."""

import ipaddress
import stat
import subprocess
import sys

import pytest
from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

from supcov.scenario import load_scenario
from supcov.security.certs import CertError, common_name, identity, identity_of_node, run_identities, write_certs

CLI = [sys.executable, "-m", "supcov.app.cli"]


def test_identity_names():
    assert identity("world") == "world" and identity("launcher") == "launcher"
    assert identity("supervisor", "t0") == "supervisor-t0"
    assert identity("agent", "t1", 3) == "agent-t1-3"
    assert identity_of_node("agent", "t1/3") == "agent-t1-3"
    assert identity_of_node("supervisor", "t0") == "supervisor-t0"
    assert identity_of_node("recorder", "") == "recorder"
    for bad in [("agent", "t0", None), ("supervisor", None, None), ("world", "t0", None), ("pilot", None, None),
                ("agent", "t/0", 1), ("agent", "t0", -1)]:
        with pytest.raises(CertError):
            identity(*bad)


def test_run_identities_cover_every_process():
    sc = load_scenario("two-teams")
    names = run_identities(sc)
    assert len(names) == len(set(names)) == 3 + len(sc.teams) + sc.n_agents
    assert {"world", "recorder", "launcher", "supervisor-a", "supervisor-b", "agent-a-0", "agent-b-3"} <= set(names)


def test_written_certificates_chain_to_the_ca_and_keys_are_private(tmp_path):
    names = write_certs(tmp_path, ["world", "agent-t0-0"], router_hosts=["127.0.0.1", "10.0.0.7", "base.lab"])
    assert names == ["router", "world", "agent-t0-0"]
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.pem").read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for n in names:
        cert = x509.load_pem_x509_certificate((tmp_path / f"{n}.pem").read_bytes())
        cert.verify_directly_issued_by(ca)  # raises if not signed by this CA
        assert common_name(tmp_path / f"{n}.pem") == n
        assert stat.S_IMODE((tmp_path / f"{n}.key").stat().st_mode) == 0o600
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert list(eku) == [ExtendedKeyUsageOID.SERVER_AUTH if n == "router" else ExtendedKeyUsageOID.CLIENT_AUTH]
    router = x509.load_pem_x509_certificate((tmp_path / "router.pem").read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address("127.0.0.1"),
                                                           ipaddress.ip_address("10.0.0.7")}
    assert san.get_values_for_type(x509.DNSName) == ["base.lab"]
    assert sorted(p.name for p in tmp_path.glob("*.key")) == sorted(f"{n}.key" for n in names)  # no CA key


def test_a_fresh_ca_each_time(tmp_path):
    write_certs(tmp_path / "a", ["world"])
    write_certs(tmp_path / "b", ["world"])
    ca_a = x509.load_pem_x509_certificate((tmp_path / "a" / "ca.pem").read_bytes())
    world_b = x509.load_pem_x509_certificate((tmp_path / "b" / "world.pem").read_bytes())
    with pytest.raises(Exception):
        world_b.verify_directly_issued_by(ca_a)


@pytest.mark.parametrize("args, message", [
    (["--router-host", "bad host"], "router host 'bad host'"),
    (["--router-host", "a_b.lab"], "router host 'a_b.lab'"),
])
def test_certs_cli_bad_input_is_one_line(tmp_path, args, message):
    res = subprocess.run([*CLI, "certs", str(tmp_path / "c"), "default", *args], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_certs_cli_unwritable_dir_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = subprocess.run([*CLI, "certs", str(blocker / "sub"), "default"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "cannot write" in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_certs_cli_writes_every_identity(tmp_path):
    res = subprocess.run([*CLI, "certs", str(tmp_path), "two-teams", "--router-host", "192.0.2.10"],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    for n in ["router", *run_identities(load_scenario("two-teams"))]:
        assert common_name(tmp_path / f"{n}.pem") == n
