"""The generated ACL: least privilege per identity, consistent with what the nodes subscribe to."""

import json
from pathlib import Path

import pytest
import zenoh

from agent.core import AgentCore
from agent.node import node_inputs
from supcov import wire
from supcov.keys import Keys
from supcov.scenario import load_scenario, make_grid, make_importance
from supcov.security.acl import access_control, plan, recorded_keys, render_router_config, team_sizes
from supcov.security.certs import run_identities
from supervisor.core import SupervisorCore

ROOT = Path(__file__).resolve().parents[2]
DEPLOY_ACL = ROOT / "deploy" / "zenoh" / "router-tls-acl.json5"
KEYS = Keys(run="r1")


def owner_ok(name: str, info) -> bool:
    """Whether identity ``name`` may own (publish) a key of this (kind, team, agent)."""
    role, _, rest = name.partition("-")
    if role == "world":
        return info.kind in ("clock", "state")
    if role == "agent":
        team, _, i = rest.rpartition("-")
        return info.kind == "pose" and (info.team, info.agent) == (team, int(i))
    if role == "supervisor":
        return info.kind in ("guidance", "patch", "supervisor_pose", "status", "coverage", "claims") \
            and info.team == rest
    return False


def own_stats_key(name: str) -> str:
    role, _, rest = name.partition("-")
    if role == "agent":
        team, _, i = rest.rpartition("-")
        return KEYS.stats("agent", f"{team}/{i}")
    return KEYS.stats(role, rest)


@pytest.mark.parametrize("scenario", ["default", "two-teams"])
def test_each_identity_publishes_only_its_own_keys(scenario):
    sc = load_scenario(scenario)
    rights = plan(team_sizes(sc), KEYS)
    assert set(rights) == set(run_identities(sc))
    owners: dict[str, str] = {}
    for name, r in rights.items():
        for key in r.publishes:
            assert key not in owners, f"{key} published by {owners.get(key)} and {name}"
            owners[key] = name
            if key.startswith(KEYS.stats("")):
                assert key == own_stats_key(name), (name, key)
                continue
            info = wire.kind_of_key(KEYS, key)
            assert info is not None and owner_ok(name, info), (name, key)
        if r.token is not None:
            assert r.token == KEYS.alive(*name.replace("-", "/").split("/")), (name, r.token)
    assert rights["launcher"].publishes == [] and rights["launcher"].token is None
    assert rights["recorder"].publishes == [KEYS.stats("recorder")]
    # Everything anyone reads has exactly one publisher; the recorder reads all of it.
    for name, r in rights.items():
        assert set(r.reads) <= set(owners), (name, set(r.reads) - set(owners))
    assert set(rights["recorder"].reads) == set(owners) == set(recorded_keys(rights))


def test_reads_are_only_what_each_role_needs():
    sc = load_scenario("two-teams")
    rights = plan(team_sizes(sc), KEYS)
    # The supervisor's pose comes inside the guidance: an agent reads no supervisor_pose key.
    assert set(rights["agent-a-1"].reads) == {KEYS.guidance("a", 1), KEYS.patch("a", 1), KEYS.state("a", 1),
                                             KEYS.clock()}
    # Stats are heartbeats: a watcher reads those of the processes whose tokens it judges.
    agent_stats = {KEYS.stats("agent", f"{t}/{i}") for t, i in sc.agent_ids()}
    assert set(rights["supervisor-a"].reads) == {*(KEYS.pose("a", i) for i in range(4)), KEYS.coverage("b"),
                                                KEYS.claims("b"), KEYS.clock(), KEYS.stats("supervisor", "b"),
                                                *(KEYS.stats("agent", f"a/{i}") for i in range(4))}
    # The world reads its own clock key too, to notice clocks it did not send; and each agent's pose, which carries
    # its command (wire schema 3).
    assert set(rights["world"].reads) == {*(KEYS.pose(t, i) for t, i in sc.agent_ids()), KEYS.status("a"),
                                         KEYS.status("b"), KEYS.clock(), KEYS.stats("supervisor", "a"),
                                         KEYS.stats("supervisor", "b"), *agent_stats}
    assert set(rights["launcher"].reads) == {KEYS.status("a"), KEYS.status("b"), KEYS.clock(), KEYS.stats("world"),
                                            KEYS.stats("recorder"), KEYS.stats("supervisor", "a"),
                                            KEYS.stats("supervisor", "b"), *agent_stats}
    watchers = {n for n, r in rights.items() if r.watches}
    assert watchers == {"world", "recorder", "launcher", "supervisor-a", "supervisor-b"}


def test_the_plan_is_what_the_cores_subscribe_to():
    """The nodes subscribe to their core's inputs (+ state and clock): exactly the plan's reads."""
    sc = load_scenario("two-teams")
    grid = make_grid(sc)
    phi = make_importance(sc, grid)
    rights = plan(team_sizes(sc), KEYS)
    ag = AgentCore(sc, "b", 2, "supervised", grid, phi)
    assert set(node_inputs(ag, KEYS)) | {KEYS.state("b", 2), KEYS.clock()} == set(rights["agent-b-2"].reads)
    sup = SupervisorCore(sc, "b", "supervised", grid, phi, peers=[t.name for t in sc.teams])
    heartbeats = {KEYS.stats("agent", f"b/{i}") for i in range(sc.team("b").size)} | {KEYS.stats("supervisor", "a")}
    assert set(sup.inputs(KEYS)) | {KEYS.clock()} | heartbeats == set(rights["supervisor-b"].reads)


def test_default_deny_and_one_policy_per_identity():
    sc = load_scenario("default")
    ac = access_control(plan(team_sizes(sc), KEYS))
    assert ac["enabled"] is True and ac["default_permission"] == "deny"
    assert all(r["permission"] == "allow" for r in ac["rules"])
    assert sorted(s["cert_common_names"] for s in ac["subjects"]) == sorted([n] for n in run_identities(sc))
    rule_ids = {r["id"] for r in ac["rules"]}
    assert all(set(p["rules"]) <= rule_ids and len(p["subjects"]) == 1 for p in ac["policies"])
    # No wildcard anywhere but the liveliness watch pattern.
    for r in ac["rules"]:
        for k in r["key_exprs"]:
            assert "*" not in k or k == KEYS.alive("") + "**", k


def test_the_shipped_router_config_is_the_generators_output():
    text = DEPLOY_ACL.read_text()
    command = text.splitlines()[0].split("`")[1]
    assert command == ("supcov acl deploy/scenarios/default.toml --certs-dir /etc/supcov/tls "
                       "--listen tls/192.0.2.10:7448")
    sc = load_scenario(str(ROOT / "deploy" / "scenarios" / "default.toml"))
    assert text == render_router_config(sc, command=command, certs_dir="/etc/supcov/tls",
                                        listen="tls/192.0.2.10:7448"), \
        "deploy/zenoh/router-tls-acl.json5 is stale: regenerate it with the command in its first line"
    conf = zenoh.Config.from_file(str(DEPLOY_ACL))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/192.0.2.10:7448"]
    assert conf.get_json("access_control/default_permission") == '"deny"'


def test_the_security_modules_do_not_touch_zenoh():
    import ast

    for path in (ROOT / "supcov" / "security").glob("*.py"):
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not {m for m in names if m.split(".")[0] in ("zenoh", "asyncio", "msgpack", "mcap")}, path
        assert not {m for m in names if m.startswith("supcov.zenoh_io")}, path
