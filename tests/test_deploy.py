"""The shipped deployment files parse and are private by default."""

import subprocess
from pathlib import Path

import pytest
import zenoh

from supcov.zenoh_io import ZenohArgs, make_config

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


@pytest.mark.parametrize("name", ["router", "client", "router-tls-acl"])
def test_zenoh_configs_parse_with_scouting_off(name):
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / f"{name}.json5"))
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("transport/link/tx/lease") == "1000"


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
    res = subprocess.run(["bash", str(script), "world"], capture_output=True, text=True)
    assert res.returncode == 2 and "usage" in res.stderr
