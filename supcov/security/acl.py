"""Least-privilege Zenoh access control, generated from the scenario.

:func:`plan` says, per identity (certificate common name, see :mod:`supcov.security.certs`),
which keys it publishes, which it reads, its liveliness token and whether it watches the
others' tokens.  The nodes declare exactly these subscriptions (exact keys, never
wildcards) and :func:`access_control` turns the plan into the router's ``access_control``
section, default deny.

Measured with eclipse-zenoh 1.10 in client mode (tests/security/test_acl_rules.py keeps it
true): a put travels only if

* the publisher may ``put`` on the key (ingress) **and** may be told of the subscriber
  (egress ``declare_subscriber`` on a key expression that *includes* the subscriber's:
  clients filter on the writer's side, so without it the publisher sees no match and sends
  nothing; a wildcard subscription is not included in an exact-key rule, which is why a
  wildcard subscriber got almost nothing under a per-key ACL);
* the subscriber may declare its subscription (ingress ``declare_subscriber``, the declared
  expression included in the rule's) and may be sent the put (egress ``put``).

Liveliness: a holder needs ingress ``liveliness_token`` on its own key; a watcher ingress
``declare_liveliness_subscriber`` and egress ``liveliness_token`` on the pattern it watches
(``liveliness_query`` is not needed for ``history=True``).

Pure code: no Zenoh.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from supcov.keys import DEFAULT_ROOT, Keys
from supcov.security.certs import identity

ANY_RUN = "*"  # run id for a config that serves every run (a single '*' key chunk)


@dataclass
class Rights:
    """What one identity may do on the bus."""

    name: str
    publishes: list[str] = field(default_factory=list)
    reads: list[str] = field(default_factory=list)
    token: str | None = None
    watches: str | None = None  # liveliness pattern


def _keys(run_id: str, root: str) -> Keys:
    if run_id == ANY_RUN:
        # Keys validates segments; build with a placeholder and swap it for the wildcard chunk.
        return _WildKeys(run="RUNID", root=root)
    return Keys(run=run_id, root=root)


class _WildKeys(Keys):
    @property
    def prefix(self) -> str:
        return f"{self.root}/{ANY_RUN}"


def team_sizes(sc) -> list[tuple[str, int]]:
    return [(t.name, t.size) for t in sc.teams]


def plan(teams: list[tuple[str, int]], keys: Keys) -> dict[str, Rights]:
    """Rights of every client identity of a run with these (team, size) pairs, in start order."""
    names = [t for t, _ in teams]
    ids = [(t, i) for t, n in teams for i in range(n)]
    alive_all = keys.alive("") + "**"
    out: dict[str, Rights] = {}

    world = Rights(identity("world"), token=keys.alive("world"), watches=alive_all)
    world.publishes = [keys.clock(), *(keys.state(t, i) for t, i in ids), keys.stats("world")]
    # Its own clock too: the world notices clocks it did not send (see docs/hostile-bus.md).
    # Everyone's stats too: a process's stats are its heartbeat, which tells a starved process from a
    # dead one when its liveliness token goes (supcov.node.Alive).
    agent_stats = [keys.stats("agent", f"{t}/{i}") for t, i in ids]
    sup_stats = [keys.stats("supervisor", t) for t in names]
    # Each agent's command rides on its pose (wire schema 3): the world reads the pose keys.
    world.reads = [*(keys.pose(t, i) for t, i in ids), *(keys.status(t) for t in names), keys.clock(),
                   *sup_stats, *agent_stats]
    out[world.name] = world

    for t, n in teams:
        peers = [p for p in names if p != t]
        sup = Rights(identity("supervisor", t), token=keys.alive("supervisor", t), watches=alive_all)
        sup.publishes = [*(k for i in range(n) for k in (keys.guidance(t, i), keys.patch(t, i))),
                         keys.supervisor_pose(t), keys.status(t), keys.coverage(t), keys.claims(t),
                         keys.stats("supervisor", t)]
        sup.reads = [*(keys.pose(t, i) for i in range(n)), *(k for p in peers for k in (keys.coverage(p),
                                                                                        keys.claims(p))),
                     keys.clock(), *(keys.stats("agent", f"{t}/{i}") for i in range(n)),
                     *(keys.stats("supervisor", p) for p in peers)]
        out[sup.name] = sup
        for i in range(n):
            ag = Rights(identity("agent", t, i), token=keys.alive("agent", t, i))
            ag.publishes = [keys.pose(t, i), keys.stats("agent", f"{t}/{i}")]
            # The supervisor's pose reaches an agent inside its guidance: the pose key is not the agent's to read.
            ag.reads = [keys.guidance(t, i), keys.patch(t, i), keys.state(t, i), keys.clock()]
            out[ag.name] = ag

    rec = Rights(identity("recorder"), token=keys.alive("recorder"), watches=alive_all)
    rec.publishes = [keys.stats("recorder")]
    out[rec.name] = rec
    rec.reads = recorded_keys(out)
    out[rec.name] = rec

    # The launcher's watching session: progress, completion, and every process's heartbeat and token
    # (its stall report and the loss of a required process).
    out[identity("launcher")] = Rights(identity("launcher"), watches=alive_all,
                                       reads=[*(keys.status(t) for t in names), keys.clock(), keys.stats("world"),
                                              keys.stats("recorder"), *sup_stats, *agent_stats])
    return out


def recorded_keys(rights: dict[str, Rights]) -> list[str]:
    """Every data key any identity publishes, in plan order (what the recorder subscribes to)."""
    seen: dict[str, None] = {}
    for r in rights.values():
        for k in r.publishes:
            seen.setdefault(k, None)
    return list(seen)


def run_plan(sc, run_id: str = ANY_RUN, root: str = DEFAULT_ROOT) -> dict[str, Rights]:
    return plan(team_sizes(sc), _keys(run_id, root))


def _rule(rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": key_exprs}


def access_control(rights: dict[str, Rights]) -> dict[str, Any]:
    """The router's ``access_control`` section for these rights (default deny)."""
    rules, subjects, policies = [], [], []
    for name, r in rights.items():
        mine = []
        if r.publishes:
            mine += [_rule(f"{name}/put", ["put"], "ingress", r.publishes),
                     _rule(f"{name}/matching", ["declare_subscriber"], "egress", r.publishes)]
        if r.reads:
            mine += [_rule(f"{name}/subscribe", ["declare_subscriber"], "ingress", r.reads),
                     _rule(f"{name}/receive", ["put"], "egress", r.reads)]
        if r.token:
            mine.append(_rule(f"{name}/token", ["liveliness_token"], "ingress", [r.token]))
        if r.watches:
            mine += [_rule(f"{name}/watch", ["declare_liveliness_subscriber"], "ingress", [r.watches]),
                     _rule(f"{name}/seen", ["liveliness_token"], "egress", [r.watches])]
        rules += mine
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": [x["id"] for x in mine], "subjects": [name]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_config(sc, *, run_id: str = ANY_RUN, root: str = DEFAULT_ROOT, certs_dir: str = "/etc/supcov/tls",
                  listen: str = "tls/127.0.0.1:7447", lease_ms: int = 3000) -> dict[str, Any]:
    """A complete router config: mTLS only on ``listen``, scouting off, the scenario's ACL.

    ``lease_ms`` defaults to the nodes' lease (``supcov.node.NODE_LEASE_MS``; tests/test_deploy.py
    checks the shipped file against it).
    """
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": lease_ms},
                               "tls": {"root_ca_certificate": f"{certs_dir}/ca.pem",
                                       "listen_certificate": f"{certs_dir}/router.pem",
                                       "listen_private_key": f"{certs_dir}/router.key",
                                       "enable_mtls": True}}},
        "access_control": access_control(run_plan(sc, run_id, root)),
    }


def render_router_config(sc, *, command: str, **kw: Any) -> str:
    """:func:`router_config` as a JSON5 file with a header saying how it was made."""
    head = ("// Generated by `" + command + "`: do not edit by hand, regenerate.\n"
            f"// Router for scenario {sc.name!r}: mutual TLS only, least-privilege access control. Every\n"
            "// process presents a certificate from `supcov certs`; its common name is its identity\n"
            "// (world, recorder, launcher, supervisor-<team>, agent-<team>-<i>) and may publish only its\n"
            "// own keys and subscribe only to the exact keys it needs. Anything else is denied.\n")
    return head + json.dumps(router_config(sc, **kw), indent=2) + "\n"
