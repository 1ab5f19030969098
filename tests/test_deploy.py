"""The shipped deployment files parse and are private by default."""

import os
import subprocess
from pathlib import Path

import pytest
import zenoh

from supcov.app.cli import build_parser
from supcov.node import NODE_LEASE_MS, node_config_from_namespace
from supcov.zenoh_io import ZenohArgs, make_config

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


@pytest.mark.parametrize("name", ["router", "client", "router-tls-acl"])
def test_zenoh_configs_parse_with_scouting_off_and_the_nodes_lease(name):
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / f"{name}.json5"))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    # docs/choices.md: 1 s made live processes count as gone; the nodes use NODE_LEASE_MS (3 s).
    assert conf.get_json("transport/link/tx/lease") == str(NODE_LEASE_MS)


def test_a_node_started_with_the_client_config_announces_the_nodes_lease():
    ns = build_parser().parse_args(["agent", "default", "--team", "t0", "--agent", "0",
                                    "--config", str(DEPLOY / "zenoh" / "client.json5")])
    conf = make_config(node_config_from_namespace(ns).zenoh)
    assert conf.get_json("transport/link/tx/lease") == "3000" == str(NODE_LEASE_MS)


def test_client_config_goes_through_the_config_builder():
    conf = make_config(ZenohArgs(mode="client", config_file=str(DEPLOY / "zenoh" / "client.json5")))
    assert "192.0.2.10:7447" in conf.get_json("connect/endpoints")


def test_tls_router_denies_by_default():
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "router-tls-acl.json5"))
    assert conf.get_json("access_control/enabled") == "true"
    assert conf.get_json("access_control/default_permission") == '"deny"'
    assert conf.get_json("transport/link/tls/enable_mtls") == "true"


def test_launch_script_is_valid_bash_and_rejects_bad_usage():
    script = DEPLOY / "launch-hosts.sh"
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    res = subprocess.run(["bash", str(script), "world"], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "usage" in res.stderr
    # A bad role is refused before any role starts (SUPCOV=echo would print the started ones).
    res = subprocess.run(["bash", str(script), "world", "agent:t0", "--", "default", "lab1"], capture_output=True,
                         text=True, timeout=30, env=dict(os.environ, SUPCOV="echo STARTED"))
    assert res.returncode == 2 and "unknown role 'agent:t0'" in res.stderr and "STARTED" not in res.stdout


def _launched(*args: str, **env: str) -> list[str]:
    """The command line of the one role the script starts (the role is `echo`, so it exits at once)."""
    res = subprocess.run(["bash", str(DEPLOY / "launch-hosts.sh"), *args], capture_output=True, text=True, timeout=30,
                         env=dict(os.environ, SUPCOV="echo supcov", **env))
    assert res.returncode == 0, res.stderr
    (line,) = res.stdout.splitlines()
    return line.split()


def test_launch_script_passes_the_configs_the_readme_says_to_edit():
    router = _launched("router", "--", "default", "lab1")
    assert router == ["supcov", "router", "--config", str(DEPLOY / "zenoh" / "router.json5")]
    world = _launched("world", "--", "default", "lab1")
    client = str(DEPLOY / "zenoh" / "client.json5")
    # No --connect: the address comes from the file.
    assert world == ["supcov", "world", "default", "--run-id", "lab1", "--config", client, "--expect-recorder"]


def test_launch_script_router_endpoint_and_options_override_the_files(tmp_path):
    mine = tmp_path / "mine.json5"
    args = ("--", "default", "lab1", "tcp/10.0.0.1:7447", "--seed", "4")
    agent = _launched("agent:t0:2", *args, SUPCOV_CLIENT_CONFIG=str(mine))
    assert agent == ["supcov", "agent", "default", "--run-id", "lab1", "--config", str(mine), "--connect",
                     "tcp/10.0.0.1:7447", "--team", "t0", "--agent", "2", "--seed", "4"]
    router = _launched("router", *args, SUPCOV_ROUTER_OPTS="--lease-ms 5000")
    assert router == ["supcov", "router", "--config", str(DEPLOY / "zenoh" / "router.json5"), "--listen",
                      "tcp/10.0.0.1:7447", "--lease-ms", "5000"]


@pytest.mark.timeout(60)
def test_launch_script_stops_its_other_roles_when_one_fails_and_exits_with_its_status(tmp_path):
    # `world` fails once the other two roles are up (each touches a file once its TERM trap is set);
    # the others run until signalled.
    fake = tmp_path / "fake-supcov"
    fake.write_text('#!/bin/sh\ncd "%s"\n'
                    'if [ "$1" = world ]; then\n'
                    '  for i in $(seq 300); do [ -e router.up ] && [ -e agent.up ] && exit 7; sleep 0.1; done; exit 1\n'
                    'fi\n'
                    'trap \'echo "$1 stopped"; exit 0\' TERM; touch "$1.up"\n'
                    'while :; do sleep 0.1; done\n' % tmp_path)
    fake.chmod(0o755)
    res = subprocess.run(["bash", str(DEPLOY / "launch-hosts.sh"), "router", "agent:t0:0", "world", "--", "default",
                          "lab1"], capture_output=True, text=True, timeout=40, env=dict(os.environ, SUPCOV=str(fake)))
    assert res.returncode == 7, res.stderr
    assert "world exited with status 7" in res.stderr
    assert "router stopped" in res.stdout and "agent stopped" in res.stdout


def test_supcov_router_announces_the_nodes_lease_by_default():
    from supcov.zenoh_io import zenoh_args_from_namespace

    ns = build_parser().parse_args(["router"])
    conf = make_config(zenoh_args_from_namespace(ns, lease_ms=ns.lease_ms))
    assert conf.get_json("transport/link/tx/lease") == str(NODE_LEASE_MS)
    assert conf.get_json("mode") == '"router"' and "127.0.0.1:7447" in conf.get_json("listen/endpoints")
