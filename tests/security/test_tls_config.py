"""--certs in the config builder and on the role commands: mTLS keys set, plain listeners refused, clear errors."""

import json
import subprocess
import sys

import pytest
import zenoh

from supcov.security.certs import write_certs
from supcov.zenoh_io import ZenohArgs, ZenohConfigError, make_config, open_router

CLI = [sys.executable, "-m", "supcov.app.cli"]


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    write_certs(d, ["world", "agent-t0-0"])
    return d


def get(conf, key):
    return json.loads(conf.get_json(key))


def test_client_presents_its_own_certificate(certs):
    conf = make_config(ZenohArgs(mode="client", certs=str(certs), identity="agent-t0-0"))
    assert get(conf, "transport/link/tls/connect_certificate") == str(certs / "agent-t0-0.pem")
    assert get(conf, "transport/link/tls/connect_private_key") == str(certs / "agent-t0-0.key")
    assert get(conf, "transport/link/tls/root_ca_certificate") == str(certs / "ca.pem")
    assert get(conf, "transport/link/tls/enable_mtls") is True
    assert get(conf, "connect/endpoints") == ["tls/127.0.0.1:7447"]


def test_router_listens_on_tls_only(certs):
    conf = make_config(ZenohArgs(mode="router", certs=str(certs)))
    assert get(conf, "listen/endpoints") == ["tls/127.0.0.1:7447"]
    assert get(conf, "transport/link/tls/listen_certificate") == str(certs / "router.pem")
    with pytest.raises(ZenohConfigError, match="listen on tls/ only"):
        make_config(ZenohArgs(mode="router", certs=str(certs), listen=["tls/127.0.0.1:0", "tcp/127.0.0.1:0"]))


def test_a_key_handed_over_in_memory_is_used_and_needs_certs(certs, tmp_path):
    """--key: the launcher's in-memory key (supcov.security.keyfds) replaces DIR/<name>.key, in Zenoh's config and
    for a router opened with it (the TLS handshake reads the key through /proc/self/fd)."""
    from supcov.security.keyfds import KeyFds

    held = KeyFds({"world": (certs / "world.key").read_bytes(), "router": (certs / "router.key").read_bytes()},
                  tmp_path)
    try:
        assert held.in_memory and held.path("world").startswith("/proc/self/fd/")
        conf = make_config(ZenohArgs(mode="client", certs=str(certs), identity="world", key=held.path("world")))
        assert get(conf, "transport/link/tls/connect_private_key") == held.path("world")
        with pytest.raises(OSError):   # sealed: nobody holding the descriptor can rewrite the key
            with open(held.path("world"), "r+b") as fh:
                fh.write(b"x")
        with open_router(args=ZenohArgs(certs=str(certs), key=held.path("router"))) as router:
            s = zenoh.open(make_config(ZenohArgs(mode="client", connect=[router.endpoint], certs=str(certs),
                                                 identity="world", key=held.path("world"))))
            s.close()
    finally:
        held.close()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ZenohConfigError, match="--key .* only with --certs"):
        make_config(ZenohArgs(mode="client", key="/tmp/some.key"))


def test_missing_certificate_names_the_file(certs):
    with pytest.raises(ZenohConfigError, match="no agent-t9-9.pem"):
        make_config(ZenohArgs(mode="client", certs=str(certs), identity="agent-t9-9"))
    with pytest.raises(ZenohConfigError, match="no identity"):
        make_config(ZenohArgs(mode="client", certs=str(certs)))


@pytest.mark.timeout(60)
def test_open_router_with_certs_is_reachable_only_with_a_certificate(certs):
    with open_router(args=ZenohArgs(certs=str(certs))) as router:
        assert router.endpoint.startswith("tls/127.0.0.1:")
        s = zenoh.open(make_config(ZenohArgs(mode="client", connect=[router.endpoint], certs=str(certs),
                                             identity="world")))
        s.close()
        plain = f"tcp/127.0.0.1:{router.port}"
        with pytest.raises(zenoh.ZError):
            zenoh.open(make_config(ZenohArgs(mode="client", connect=[plain], connect_timeout_ms=1000)))
        bare = make_config(ZenohArgs(mode="client", connect=[router.endpoint], connect_timeout_ms=1000))
        bare.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs / "ca.pem")))
        with pytest.raises(zenoh.ZError):
            zenoh.open(bare)


@pytest.mark.timeout(60)
def test_role_with_a_bad_certs_dir_is_one_line(tmp_path, certs):
    res = subprocess.run([*CLI, "world", "default", "--certs", str(tmp_path / "none")], capture_output=True,
                         text=True, timeout=50)
    assert res.returncode != 0 and "no ca.pem" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    # A directory without this role's certificate (no supervisor-t0 in it).
    res = subprocess.run([*CLI, "supervisor", "default", "--team", "t0", "--certs", str(certs)],
                         capture_output=True, text=True, timeout=50)
    assert res.returncode == 2 and "no supervisor-t0.pem" in res.stderr, res.stderr[-2000:]
    assert "Traceback" not in res.stderr


@pytest.mark.timeout(120)
def test_supcov_router_with_the_generated_config_serves_tls_only(tmp_path):
    """The multi-host path of the README: a router started with `supcov acl`'s output as its config."""
    from supcov.zenoh_io import free_tcp_port

    certs = tmp_path / "certs"
    assert subprocess.run([*CLI, "certs", str(certs), "default"], capture_output=True, timeout=60).returncode == 0
    port = free_tcp_port()
    conf_file = tmp_path / "router.json5"
    res = subprocess.run([*CLI, "acl", "default", "--certs-dir", str(certs), "--listen", f"tls/127.0.0.1:{port}",
                          "-o", str(conf_file)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    router = subprocess.Popen([sys.executable, "-m", "supcov.zenoh_io", "--config", str(conf_file)],
                              stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    try:
        line = router.stdout.readline()  # "zenoh router <zid> listening on ..." once it is up
        assert f"tls/127.0.0.1:{port}" in line, (line, router.stderr.read() if router.poll() is not None else "")
        s = zenoh.open(make_config(ZenohArgs(mode="client", connect=[f"tls/127.0.0.1:{port}"], certs=str(certs),
                                             identity="agent-t0-0")))
        s.close()
        with pytest.raises(zenoh.ZError):
            zenoh.open(make_config(ZenohArgs(mode="client", connect=[f"tcp/127.0.0.1:{port}"],
                                             connect_timeout_ms=1000)))
    finally:
        router.send_signal(2)
        try:
            router.wait(timeout=20)
        except subprocess.TimeoutExpired:
            router.kill()
            router.wait()
