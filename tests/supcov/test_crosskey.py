"""A client that loses its router link under starvation never sees a sample on the wrong key.

Reproduction (measured with plain Zenoh sessions, eclipse-zenoh 1.10.2): freeze the router
for 2 s (longer than the 1 s lease its clients hear, shorter than the 3 s lease it hears
from them), let it run 0.3 s, repeat.  The clients drop the link and reconnect with the same
Zenoh id while the router is still tearing the old transport down; in about one run of five
a client then got ``clock`` payloads on its ``state`` subscription and ``state`` payloads on
its ``guidance`` one (the keys shifted), for as long as that half-dead transport lasted.
:class:`supcov.zenoh_io.ZenohNode` replaces such a session by a new one (new id, new
transport) and drops what the stale one still delivers.  The test runs the same freeze
cycles against a ZenohNode and asserts: no sample on a wrong key, the session was
replaced, and afterwards its subscriptions, publishers and token all work again.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from supcov.zenoh_io import LivelinessInbox, ZenohArgs, ZenohNode, free_tcp_port, make_config

CHILD = str(Path(__file__).with_name("crosskey_child.py"))


def _start(role: str, port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, CHILD, role, str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, start_new_session=True)
    line = p.stdout.readline()  # blocks until the child is up (or exits: then "" fails below)
    assert line.strip() == "ready", f"{role} did not start: {line!r}"
    return p


def _last_report(out: str) -> dict:
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert rows, out[-2000:]
    return rows[-1]


@pytest.mark.timeout(180)
def test_router_freezes_never_deliver_on_a_wrong_key_and_the_session_recovers():
    port = free_tcp_port()
    procs: list[subprocess.Popen] = []
    consumed: list[str] = []  # the victim's output lines read while the test waited on them
    watcher = None
    try:
        router = _start("router", port)
        procs.append(router)
        procs.append(_start("driver", port))
        victim = _start("victim", port)
        procs.append(victim)
        for _ in range(6):
            os.kill(router.pid, signal.SIGSTOP)
            time.sleep(2.0)   # the fault itself: a router starved for 2 s (not a synchronisation)
            os.kill(router.pid, signal.SIGCONT)
            time.sleep(0.3)
        # After the last freeze: the victim's token is seen again and its counters move.
        alive = LivelinessInbox()
        watcher = ZenohNode(make_config(ZenohArgs(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))).start()
        watcher.watch_liveliness("t/alive/**", alive.on_appeared, alive.on_gone)
        deadline = time.monotonic() + 20
        seen = False
        while time.monotonic() < deadline and not seen:
            seen = any(ev.alive and ev.key == "t/alive/victim" for ev in alive.drain())
            time.sleep(0.05)
        assert seen, "the victim's liveliness token did not come back"
        # Read the victim's reports (every 20 puts) until two on its latest session show samples still
        # counted, bounded: on a starved machine the second report can be seconds away.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = victim.stdout.readline()
            if not line:
                break  # the victim exited: its output is judged below
            consumed.append(line)
            if line.startswith("{"):
                rows = [json.loads(x) for x in consumed if x.startswith("{")]
                same = [r for r in rows if r["reopened"] == rows[-1]["reopened"]]
                if rows[-1]["reopened"] >= 1 and len(same) >= 2 and same[-1]["ok"] > same[0]["ok"]:
                    break
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.kill(p.pid, signal.SIGCONT)
                p.kill()
        outs = [p.communicate(timeout=10)[0] for p in procs]
        if watcher is not None:
            watcher.close()
    out = "".join(consumed) + outs[-1]
    assert "MISDELIVERED" not in out, "\n".join(line for line in out.splitlines() if "MISDELIVERED" in line)[:2000]
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    last = rows[-1]
    assert last["bad"] == 0
    assert last["reopened"] >= 1, "the router froze past the lease but the session was never replaced"
    # Samples kept arriving on the replacement session: the last report counts more than the
    # report just after the last replacement.
    after = [r for r in rows if r["reopened"] == last["reopened"]]
    assert after[-1]["ok"] > after[0]["ok"], "no samples on the replacement session"
