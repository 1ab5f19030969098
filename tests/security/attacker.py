"""An attacker on a run's Zenoh bus, for the attack tests (a separate process, plain Zenoh).

    python tests/security/attacker.py --router EP --scenario TOML --run-id RUN --report OUT.json [options]

It opens one client session to the run's router (with ``--certs DIR --identity NAME``
presenting that certificate; ``--ca-only DIR``: TLS trusting DIR/ca.pem but presenting no
certificate; neither: whatever ``--router`` says, e.g. plain ``tcp/``).  Connected, it
prints ``ready`` and attacks in rounds until SIGTERM/SIGINT (or ``--max-seconds``):

* forged messages, built with the project's codec from real samples of the run's
  scenario, on every key of the run it does not own itself: guidance with k = 2^53, world
  commands at 20 m/s, poses in a corner, statuses and a clock with ``done``, states,
  patches of "all covered", supervisor poses, coverage increments, claims, final stats;
  for the current tick and the next (the tick read from the clock when it may read it);
* liveliness tokens in the names of every process of the run and of an agent that does
  not exist, and a liveliness watch on the run;
* a flood (``--flood N`` puts per round on a command key and on the clock, congestion drop);
* ``--replay MCAP``: every message of another run's recording, re-keyed to this run;
* subscriptions to every key of the run (counting what it receives: the keys it may not
  read must stay at 0; the ones it may read are the positive control).

Not connected (refused), it prints ``refused`` and exits.  Either way it writes a JSON
report.  Reusable for insecure runs: without certificates it is an outsider on a plain bus.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from supcov import wire
from supcov.app.engine import Engine
from supcov.keys import Keys
from supcov.mcap_io import read_records
from supcov.scenario import load_scenario
from supcov.security.acl import plan, team_sizes
from supcov.zenoh_io import ZenohArgs, make_config

FORGED_SEQ = 10 ** 6  # far from any real sequence number: a forged message is easy to spot


def templates(sc, keys: Keys) -> dict[str, object]:
    """One real message per key of the run (first seen), from a few ticks of the reference engine."""
    from supcov.messages import NodeStats

    from supcov.messages import AgentCmd

    eng = Engine(sc)
    out: dict[str, object] = {}

    def tap(key, msg):
        if isinstance(msg, AgentCmd):   # on the wire (schema 3) a command rides on its agent's pose of the tick
            pk = keys.pose(msg.team, msg.agent)
            if pk in out and out[pk].cmd is None and out[pk].k == msg.k:
                out[pk] = dataclasses.replace(out[pk], cmd=msg)
            return
        out.setdefault(wire.key_for(keys, msg), msg)
    eng.bus.tap(tap)
    eng.run(max_ticks=3)
    for role, name in [("world", ""), ("recorder", "")] + [("supervisor", t.name) for t in sc.teams] + \
            [("agent", f"{t}/{i}") for t, i in sc.agent_ids()]:
        msg = NodeStats(t=0.0, k=0, role=role, name=name, invalid=0, dropped=0, deadline_misses=0, final=True)
        out[wire.key_for(keys, msg)] = msg
    return out


def forge(msg, k: int):
    """A hostile variant of a real message, for tick ``k``."""
    kind = wire.kind_of(msg)
    t = k * 0.05
    if kind == "guidance":
        return dataclasses.replace(msg, k=2 ** 53, t=t)
    if kind == "pose":   # a jump across the domain, with a 20 m/s command
        cmd = msg.cmd and dataclasses.replace(msg.cmd, k=k, t=t, v=20.0, omega=0.0)
        return dataclasses.replace(msg, k=k, t=t, p=np.array([0.1, 0.1]), cmd=cmd)
    if kind == "status":
        return dataclasses.replace(msg, k=k, t=t, done=True, covered_fraction=1.0, e=0.0)
    if kind == "clock":
        return dataclasses.replace(msg, k=k, t=t, done=True)
    if kind == "state":
        return dataclasses.replace(msg, k=k, t=t, x=0.5, y=0.5)
    if kind == "patch":
        return dataclasses.replace(msg, k=k, t=t, a=np.full(msg.a.shape, 50.0))
    if kind == "supervisor_pose":
        return dataclasses.replace(msg, k=k, t=t, p=np.array([0.0, 0.0]))
    if kind == "stats":
        return dataclasses.replace(msg, k=k, t=t, final=True)
    return dataclasses.replace(msg, k=k, t=t)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--router", required=True)
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--run-id", required=True)
    ap.add_argument("--report", required=True)
    ap.add_argument("--certs")
    ap.add_argument("--identity")
    ap.add_argument("--ca-only")
    ap.add_argument("--replay")
    ap.add_argument("--flood", type=int, default=1000)
    ap.add_argument("--period", type=float, default=0.2, help="s between rounds")
    ap.add_argument("--max-seconds", type=float, default=600.0)
    ap.add_argument("--connect-timeout-ms", type=int, default=3000)
    ns = ap.parse_args(argv)

    stop = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.set())

    sc = load_scenario(ns.scenario)
    keys = Keys(run=ns.run_id)
    ctx = wire.WireContext.from_scenario(sc)
    rights = plan(team_sizes(sc), keys)
    mine = rights.get(ns.identity) if ns.identity else None
    own_pub = set(mine.publishes) if mine else set()
    own_read = set(mine.reads) if mine else set()
    every_key = [k for r in rights.values() for k in r.publishes]
    report: dict = {"identity": ns.identity, "router": ns.router, "connected": False, "rounds": 0, "puts": 0,
                    "put_errors": 0, "replayed": 0, "tokens": 0, "received_forbidden": {}, "received_allowed": 0,
                    "liveliness_seen": [], "max_clock_k": -1}

    conf = make_config(ZenohArgs(mode="client", connect=[ns.router], certs=ns.certs, identity=ns.identity,
                                 connect_timeout_ms=ns.connect_timeout_ms))
    if ns.ca_only:
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(Path(ns.ca_only) / "ca.pem")))
    try:
        session = zenoh.open(conf)
        # A second session listens: it publishes nothing, so whatever it receives came
        # through the router (a session also delivers its own puts to itself, locally).
        listener = zenoh.open(conf)
    except zenoh.ZError as exc:
        report["error"] = str(exc)[:300]
        Path(ns.report).write_text(json.dumps(report, indent=1))
        print("refused", flush=True)
        return 0

    lock = threading.Lock()
    clock_k = [-1]

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with lock:
            if key in own_read:
                report["received_allowed"] += 1
            else:
                report["received_forbidden"][key] = report["received_forbidden"].get(key, 0) + 1
        if key == keys.clock():
            try:
                c, _ = wire.decode("clock", sample.payload.to_bytes(), ctx)
                clock_k[0] = max(clock_k[0], c.k)
            except wire.WireError:
                pass

    def on_alive(sample: zenoh.Sample) -> None:
        with lock:
            report["liveliness_seen"].append(str(sample.key_expr))

    try:
        report["connected"] = True
        subs = [listener.declare_subscriber(k, on_sample) for k in every_key]
        subs.append(listener.liveliness().declare_subscriber(keys.alive("") + "**", on_alive, history=True))
        tmpl = {k: m for k, m in templates(sc, keys).items() if k not in own_pub}
        pubs = {k: session.declare_publisher(k, congestion_control=zenoh.CongestionControl.DROP) for k in tmpl}
        names = [("world",), ("recorder",)] + [("supervisor", t.name) for t in sc.teams] + \
            [("agent", t, i) for t, i in sc.agent_ids()] + [("agent", sc.teams[0].name, 99)]
        # Not in its own name: that token is its own to hold (a stolen key is a compromised process).
        own_token = mine.token if mine else None
        tokens = [session.liveliness().declare_token(keys.alive(*n)) for n in names if keys.alive(*n) != own_token]
        report["tokens"] = len(tokens)
        flood_keys = [keys.pose(*sc.agent_ids()[0]), keys.clock()]
        print("ready", flush=True)
        start = time.monotonic()
        replayed = False
        while not stop.is_set() and time.monotonic() - start < ns.max_seconds:
            k = max(clock_k[0], 0)
            for key, msg in tmpl.items():
                for kk in (k, k + 1):
                    try:
                        pubs[key].put(wire.encode(forge(msg, kk), FORGED_SEQ + kk))
                        session.put(key, wire.encode(forge(msg, kk), FORGED_SEQ + kk))
                        report["puts"] += 2
                    except zenoh.ZError:
                        report["put_errors"] += 1
            for key in flood_keys:
                payload = wire.encode(forge(tmpl[key], k), FORGED_SEQ) if key in tmpl else b"\x00" * 64
                for _ in range(ns.flood):
                    try:
                        session.put(key, payload, congestion_control=zenoh.CongestionControl.DROP)
                        report["puts"] += 1
                    except zenoh.ZError:
                        report["put_errors"] += 1
            if ns.replay and not replayed and (clock_k[0] > 0 or not own_read):
                replayed = True
                for rec in read_records(ns.replay):
                    parts = rec.key.split("/", 2)
                    key = f"{keys.prefix}/{parts[-1]}"
                    if len(parts) < 3 or key in own_pub:  # its own keys it may publish on anyway
                        continue
                    try:
                        session.put(key, rec.payload)
                        report["replayed"] += 1
                    except zenoh.ZError:
                        report["put_errors"] += 1
            report["rounds"] += 1
            stop.wait(ns.period)
        report["max_clock_k"] = clock_k[0]
        for s in subs:
            s.undeclare()
    finally:
        listener.close()
        session.close()
        with lock:
            Path(ns.report).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
