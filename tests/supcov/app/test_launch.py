"""The distributed system end to end: `supcov run` with real processes over Zenoh on 127.0.0.1.

Every run gets its own router on a free loopback port (the launcher picks it) and
its own run id, so parallel tests cannot hear each other.  Waits are bounded
waits on observable events (a file appearing, a clock message, a process exit).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np
import pytest

from supcov import wire
from supcov.analysis.recording import load_recording
from supcov.app.engine import Engine
from supcov.keys import Keys
from supcov.mcap_io import read_records
from supcov.scenario import load_scenario
from supcov.zenoh_io import Inbox, ZenohArgs, ZenohNode, make_config

TINY = str(Path(__file__).resolve().parents[2] / "data" / "tiny.toml")
CLI = [sys.executable, "-m", "supcov.app.cli"]
# The test's own Zenoh client: a lease long enough that a starved pytest worker keeps its link. With the
# 1 s default the router closed it under load and every put until the client's new session was up was
# lost at the sender (seen: garbage on two keys and part of a third reached nobody, not even the recorder).
TEST_CLIENT_LEASE_MS = 60_000


def run_cli(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def _quick_scenario(tmp_path: Path, goal: float = 0.6) -> str:
    """tiny.toml with a lower goal: 741 ticks (37 s) to 0.6 instead of 2,997 to 0.999 — for the tests whose
    property needs a run that goes on after their fault, not a whole one."""
    text = Path(TINY).read_text()
    text = re.sub(r"(?m)^goal = [0-9.]+", f"goal = {goal}", text)
    path = tmp_path / "quick.toml"
    path.write_text(text)
    return str(path)


def wait_for(cond, timeout: float, what: str, step: float = 0.05):
    """Bounded wait for an observable condition (polls; never used to order events)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def spooled(fh) -> str:
    """All that a child process has written to the file ``fh`` (its stdout or stderr instead of a pipe)."""
    fh.seek(0)
    return fh.read()


class LiveRun:
    """A `supcov run` in the background, with a Zenoh client on its router once it is up."""

    def __init__(self, tmp_path: Path, *args: str):
        # Files, not pipes: nobody reads the launcher's output until it ends, and a full pipe would block it
        # (and the router it holds) mid-run.
        self._out, self._err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
        self.dir = tmp_path / "run"
        self.proc = subprocess.Popen([*CLI, "run", *args, "--out", str(self.dir), "--quiet", "--no-figures"],
                                     stdout=self._out, stderr=self._err, text=True,
                                     start_new_session=True)
        info_path = self.dir / "run.json"
        self.info = wait_for(lambda: info_path.exists() and json.loads(info_path.read_text() or "null"),
                             60, "run.json")
        self.keys = Keys(run=self.info["run_id"], root=self.info["root"])
        self.sc = load_scenario(str(self.dir / "scenario.toml"))
        self.ctx = wire.WireContext.from_scenario(self.sc)
        self.inbox = Inbox()
        self.z = ZenohNode(make_config(ZenohArgs(mode="client", connect=[self.info["router"]],
                                                 lease_ms=TEST_CLIENT_LEASE_MS))).start()
        self.z.subscribe(self.keys.clock(), self.inbox.on_sample)
        self.t = -1.0

    def sim_time(self) -> float:
        for m in self.inbox.drain():
            clock, _ = wire.decode("clock", m.payload, self.ctx)
            self.t = max(self.t, clock.t)
        return self.t

    def wait_sim_time(self, t: float, timeout: float = 120) -> None:
        wait_for(lambda: self.sim_time() >= t, timeout, f"simulated time {t} s")

    def finish(self, timeout: float = 300) -> tuple[int, str, str]:
        try:
            self.proc.wait(timeout=timeout)
        finally:
            self.z.close()
        return self.proc.returncode, spooled(self._out), spooled(self._err)

    def summary(self) -> dict:
        return json.loads((self.dir / "summary.json").read_text())


def process_gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # A zombie still answers kill(0); it is gone for our purposes once its parent reaped it.
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split()[2] == "Z"
    except FileNotFoundError:
        return True


def group_empty(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return all(process_gone(int(p)) for p in os.listdir("/proc") if p.isdigit() and _pgid(int(p)) == pgid)


def _pgid(pid: int) -> int | None:
    try:
        return os.getpgid(pid)
    except ProcessLookupError:
        return None


# ---------------------------------------------------------------------------
# Lockstep reproduces the engine exactly.

# Every per-tick array of a run log: what the README's "bit-identical" covers.
BIT_FOR_BIT = ("k", "t", "p", "theta", "gamma", "sense", "mode", "u", "lhat", "cmd", "ps", "wk", "wstate", "wfresh",
               "wps")


def _status_rows(statuses: list) -> list[tuple]:
    """Every distinct status, in tick order.  A recording holds a status again where its supervisor put its
    outputs once more after a stalled second (receivers drop the exact repeat); a repeat that differed would
    stay a row of its own and fail the comparison."""
    return sorted({(s.k, s.t, s.covered_fraction, s.e, tuple(sorted(s.modes.items())), s.done, tuple(s.lost))
                   for s in statuses})


def assert_bit_for_bit(mcap: Path) -> None:
    """A lockstep recording equals `supcov sim` of its scenario and seed exactly: every pose (control point,
    θ, γ, sensing, u, ℓ̂, mode), command, world state, supervisor pose and status, as float64 bits.

    The engine's log holds its messages as computed (never encoded), the recording's went through the
    wire codec: equality also shows the codec loses nothing.
    """
    rec = load_recording(mcap)
    dist = rec.log.arrays()
    ref = Engine(rec.scenario, seed=rec.seed).run().log
    arr = ref.arrays()
    assert dist.p.shape == arr.p.shape, f"different number of ticks: {dist.p.shape} vs {arr.p.shape}"
    assert np.isfinite(dist.p).all() and np.isfinite(dist.cmd).all()
    for name in BIT_FOR_BIT:
        a, b = getattr(dist, name), getattr(arr, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        floats = a.dtype.kind == "f"
        if not np.array_equal(a, b, equal_nan=floats):
            same = (a == b) | (np.isnan(a) & np.isnan(b)) if floats else a == b
            at = tuple(np.argwhere(~same)[0])
            raise AssertionError(f"{name} differs, first at {at}: {a[at]!r} vs {b[at]!r}")
    for team in (t.name for t in rec.scenario.teams):
        assert _status_rows(rec.log.statuses[team]) == _status_rows(ref.statuses[team]), f"statuses of {team}"

# Timeouts: the launcher's own --timeout ends a run cleanly first; the subprocess timeout and the
# per-test timeout are each a minute longer, so a failure shows the launcher's message, never a
# bare pytest-timeout (the 300 s global default is too short for the full scenarios on a loaded machine).
# Which runs: the shipped default's lockstep run is tests/security/test_secure_run.py's (--secure: the same
# nodes and barriers over TLS, checked bit for bit the same way; a second, plain run of it here took 3-5 min
# of a loaded suite). Here the plain bus with two teams exchanging increments and claims: the small two-team
# test scenario (4 agents, 2,295 ticks), which exercises every path the shipped two-teams does (8 agents,
# 6,426 ticks: 5.6 times the agent-ticks).
TWO_TEAMS = str(Path(TINY).with_name("tiny-two-teams.toml"))


@pytest.mark.slow
@pytest.mark.timeout(520)
@pytest.mark.parametrize("scenario", [TWO_TEAMS], ids=["tiny-two-teams"])
def test_lockstep_run_reproduces_the_engine(tmp_path, scenario):
    out = tmp_path / "run"
    res = run_cli("run", scenario, "--out", str(out), "--quiet", "--no-figures", "--timeout", "400", timeout=460)
    assert res.returncode == 0, res.stderr[-3000:]
    assert_bit_for_bit(out / "run.mcap")
    assert_one_supervisor_message_per_agent_and_tick(out / "run.mcap")
    assert_one_agent_message_per_tick(out / "run.mcap")
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "lockstep" and s["goal_reached"] and s["collision_free"] and s["proximity_kept"]
    assert s["invalid_messages"] == 0 and s["lost_agents"] == []


def assert_one_supervisor_message_per_agent_and_tick(mcap: Path) -> None:
    """What an agent hears from its supervisor is one guidance a tick, carrying the supervisor's pose of that
    tick (bit for bit the one on the pose key) and the agent's patch: nothing is sent on the patch keys."""
    rec = load_recording(mcap)
    ctx = wire.WireContext.from_scenario(rec.scenario)
    poses, guidance, patches = {}, [], 0
    for r in read_records(mcap):
        info = wire.kind_of_key(rec.keys, r.key)
        if info is None or info.kind not in ("guidance", "patch", "supervisor_pose"):
            continue
        _, obj, _ = wire.decode_sample(rec.keys, r.key, r.payload, ctx)
        if info.kind == "supervisor_pose":
            poses[obj.team, obj.k] = obj
        elif info.kind == "guidance":
            guidance.append(obj)
        else:
            patches += 1
    assert patches == 0, f"{patches} patches sent on their own keys"
    assert guidance and all(g.sup_p is not None for g in guidance)
    for g in guidance:
        pose = poses[g.team, g.k]
        assert (g.sup_p, g.sup_v) == ((pose.p[0], pose.p[1]), (pose.v[0], pose.v[1])), (g.team, g.agent, g.k)
        assert g.patch is None or (g.patch.k, g.patch.agent) == (g.k, g.agent)
    assert any(g.patch is not None for g in guidance)


def assert_one_agent_message_per_tick(mcap: Path) -> None:
    """What an agent sends a tick is one pose carrying its command of the same tick: nothing goes out on the
    command keys, every recorded pose has its command, and every agent-tick of the run has a command."""
    rec = load_recording(mcap)
    ctx = wire.WireContext.from_scenario(rec.scenario)
    cmd_keys = {rec.keys.cmd(t, i) for t, i in rec.scenario.agent_ids()}
    poses = 0
    for r in read_records(mcap):
        assert r.key not in cmd_keys, f"a message on the command key {r.key}"
        info = wire.kind_of_key(rec.keys, r.key)
        if info is not None and info.kind == "pose":
            _, obj, _ = wire.decode_sample(rec.keys, r.key, r.payload, ctx)
            assert obj.cmd is not None and (obj.cmd.k, obj.cmd.team, obj.cmd.agent) == (obj.k, obj.team, obj.agent)
            poses += 1
    assert poses > 0 and np.isfinite(rec.log.arrays().cmd).all()


# ---------------------------------------------------------------------------
# Realtime.

@pytest.mark.slow
@pytest.mark.timeout(1000)
def test_realtime_default_reaches_the_goal(tmp_path):
    out = tmp_path / "run"
    res = run_cli("run", "default", "--time-mode", "realtime", "--speed", "8", "--out", str(out), "--quiet",
                  "--no-figures", "--timeout", "840", timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "realtime"
    assert s["goal_reached"] and s["collision_free"] and s["proximity_kept"]
    assert isinstance(s["deadline_misses"], int) and s["deadline_misses"] >= 0
    assert "deadline misses" in res.stdout
    sc = load_scenario("default")
    share = s["deadline_misses"] / (max(1, round(s["sim_time"] / sc.run.dt)) * sc.n_agents)
    assert ("lower" in res.stderr and "--speed" in res.stderr) == (share > 0.03), (share, res.stderr[-2000:])


# ---------------------------------------------------------------------------
# Faults.

@pytest.mark.timeout(600)  # startup (60) + 5 s of simulation (120) + the rest of tiny (300)
def test_sigkilled_agent_is_detected_and_the_run_completes(tmp_path):
    # To 0.6, not 0.999: the two agents left took 4,262 ticks to cover the whole of tiny, and what is checked
    # (the loss noticed, the others going on, the goal reached safely) is all there in the shorter run.
    run = LiveRun(tmp_path, _quick_scenario(tmp_path), "--no-restart")
    run.wait_sim_time(5.0)
    victim = run.info["children"]["agent/t0/1"]
    os.kill(victim, signal.SIGKILL)
    killed_at = time.time_ns()   # after the kill: a stall of this thread in between is not the supervisor's
    code, out, err = run.finish()
    assert code == 0, err[-3000:]
    assert "agent/t0/1 killed by SIGKILL" in err
    s = run.summary()
    assert [a["agent"] for a in s["lost_agents"]] == ["t0/1"]
    assert s["goal_reached"] and s["collision_free"] and s["proximity_kept"]
    # The supervisor noticed through the token: the first status naming it, by wall clock.
    rec = load_recording(run.dir / "run.mcap")
    from supcov.mcap_io import read_records

    first = next(r.log_time_ns for r in read_records(run.dir / "run.mcap", keys=[run.keys.status("t0")])
                 if 1 in wire.decode("status", r.payload, run.ctx)[0].lost)
    assert (first - killed_at) / 1e9 < 1.0
    arr = rec.log.arrays()
    after = arr.t > s["lost_agents"][0]["t"] + 1.0
    assert np.isnan(arr.p[after, 1]).all(), "the lost agent kept publishing"
    assert np.isfinite(arr.p[after][:, [0, 2]]).all(), "the others stopped"


def hostile_payloads(kind: str, sample) -> list[tuple[str, bytes]]:
    """(reason, bytes) that must each be rejected by the codec: junk, wrong types, bad numbers, bad ids, old
    versions; the reason is the class a receiver must count it under (supcov.invalid), stated here by
    construction of each payload."""
    good = msgpack.unpackb(wire.encode(sample, 0))
    rng = np.random.default_rng(7)
    # 0xc1 is the one byte msgpack never uses: junk that cannot start a valid payload, whatever follows.
    out = [("undecodable", b"\xc1" + rng.bytes(n)) for n in (0, 6, 199)] + [("undecodable", b"")]
    out += [("undecodable", msgpack.packb(x)) for x in ([1, 2, 3], 42, "pose", None)]
    out.append(("type", msgpack.packb({"v": wire.SCHEMA_VERSION})))
    out.append(("version", msgpack.packb({**good, "v": 0})))                     # an old schema version
    out.append(("type", msgpack.packb({**good, "type": "teleport"})))
    out.append(("field", msgpack.packb({**good, "t": float("nan")})))
    out.append(("field", msgpack.packb({**good, "k": "seven"})))
    if "team" in good:
        out.append(("field", msgpack.packb({**good, "team": "nobody"})))        # an unknown id
    if "agent" in good:
        out.append(("field", msgpack.packb({**good, "agent": 99})))
    for name, value in good.items():
        if isinstance(value, dict) and "shape" in value:            # a huge claimed array
            out.append(("field", msgpack.packb({**good, name: {**value, "shape": [10 ** 7, 2]}})))
        if isinstance(value, float):
            out.append(("field", msgpack.packb({**good, name: float("inf")})))
    return out


def expected_invalid(sc, keys: Keys, sent: dict[str, Counter]) -> dict[str, Counter]:
    """Per reporting process, the invalid counts by kind/reason that garbage ``sent`` (key → reasons) must give:
    every process decodes what it subscribes to (the run's access plan, supcov.security.acl), other
    processes' stats included (world and supervisors judge each as a heartbeat: only a valid report of the
    process the key names is one); the recorder decodes only the clock and the stats it watches (it writes
    the rest undecoded)."""
    from supcov.security.acl import plan, team_sizes
    from supcov.security.certs import identity_of_node

    rights = plan(team_sizes(sc), keys)
    names = ["world", *(f"supervisor/{t.name}" for t in sc.teams),
             *(f"agent/{team}/{i}" for team, i in sc.agent_ids())]
    out: dict[str, Counter] = {}
    for name in names:
        role, _, rest = name.partition("/")
        reads = set(rights[identity_of_node(role, rest)].reads)
        out[name] = _counts(keys, {k: v for k, v in sent.items() if k in reads})
    watched = {k: v for k, v in sent.items() if k == keys.clock() or k.startswith(f"{keys.prefix}/stats/")}
    out["recorder"] = _counts(keys, watched)
    return out


def _counts(keys: Keys, sent: dict[str, Counter]) -> Counter:
    c: Counter = Counter()
    for key, reasons in sent.items():
        kind = wire.kind_of_key(keys, key).kind
        for reason, n in reasons.items():
            c[f"{kind}/{reason}"] += n
    return c


@pytest.mark.timeout(600)
def test_garbage_on_every_key_only_changes_counters(tmp_path):
    """Garbage of every class on every key: each process counts exactly what reached it, by kind and
    reason, and the lockstep run is still `supcov sim`'s bit for bit."""
    run = LiveRun(tmp_path, TINY)
    run.wait_sim_time(2.0)
    keys, sc = run.keys, run.sc
    engine = Engine(sc)
    samples: dict[str, object] = {}
    from supcov.messages import AgentCmd, NodeStats

    def tap(key, msg):
        if isinstance(msg, AgentCmd):   # the engine's own key for it; on the wire it rides on the pose (schema 3)
            if samples["pose"].cmd is None:
                samples["pose"] = dataclasses.replace(samples["pose"], cmd=msg)
            return
        samples.setdefault(wire.kind_of(msg), msg)
    engine.bus.tap(tap)
    engine.run(max_ticks=3)

    samples["stats"] = NodeStats(t=1.0, k=20, role="agent", name="t0/0", invalid=0, dropped=0, deadline_misses=0,
                                 final=False)
    targets = {keys.clock(): "clock", keys.supervisor_pose("t0"): "supervisor_pose", keys.status("t0"): "status",
               keys.stats("agent", "t0/0"): "stats"}
    for i in range(3):
        targets |= {keys.state("t0", i): "state", keys.pose("t0", i): "pose",
                    keys.guidance("t0", i): "guidance", keys.patch("t0", i): "patch"}
    sent: dict[str, Counter] = {}
    for key, kind in targets.items():
        # A client sends on a key only once it knows of a subscriber (writer-side filtering, see
        # tests/security/test_acl_rules.py), and the run's declarations reach this fresh client one by one:
        # each key's garbage goes out once its publisher is matched, so that all of it is sent.
        pub = run.z.publisher(key)
        wait_for(lambda: pub.matched, 120, f"a subscriber of {key} known to the attacking client")
        payloads = hostile_payloads(kind, samples[kind])
        if kind == "stats":   # well-formed reports of other processes: no heartbeat of t0/0's, and counted
            payloads += [("field", wire.encode(dataclasses.replace(samples[kind], role=role, name=name), 5))
                         for role, name in (("agent", "t0/1"), ("supervisor", "t0"), ("world", ""))]
        for reason, payload in payloads:
            with pytest.raises(wire.WireError):
                wire.decode_sample(keys, key, payload, run.ctx)  # really garbage
            pub.put(payload)
            sent.setdefault(key, Counter())[reason] += 1
    code, out, err = run.finish()
    assert code == 0, err[-3000:]
    s = run.summary()
    assert s["goal_reached"] and s["lost_agents"] == [] and s["failed"] == []
    rec = load_recording(run.dir / "run.mcap")
    want = expected_invalid(sc, keys, sent)
    assert set(want) <= set(s["processes_reporting"])
    reports = {f"{st.role}/{st.name}" if st.name else st.role: st for st in rec.stats.values()}
    for name, counts in want.items():
        st = reports[name]
        # The newest report each process made, final or not (a final one may come after the recorder closed
        # its file): all the garbage was sent before the run went on, so any later report counts all of it.
        # `dropped` counts well-formed messages refused as stale or repeated, which no garbage is (each
        # payload was checked above to fail decoding): the garbage's own count is `invalid`. The transport
        # can repeat a genuine message now and then (test_segments.py's RUN_SPECIFIC: CI once saw one
        # drop), so 0 would judge the machine. That no genuine message was lost for the garbage's sake is
        # the bit-for-bit check below; here only that the garbage was not counted as dropped as well.
        assert st.dropped < sum(counts.values()), (name, st)
        assert Counter(st.invalid_by) == counts, name      # every kind and reason moved by exactly what was sent
        assert st.invalid == sum(counts.values()), name
    # Every kind is decoded by some process but the supervisor's pose: since wire schema 2 agents take it from
    # their guidance and only the recorder (which writes it undecoded) and a view subscribe to its key, so the
    # garbage sent there must move no counter at all (the exact counts above say so).
    decoded = set(targets.values()) - {"supervisor_pose"}
    assert {k for c in want.values() for k in c} >= {f"{kind}/field" for kind in decoded}
    assert not any(k.startswith("supervisor_pose/") for c in want.values() for k in c)
    for name in ("world", "supervisor/t0", "recorder"):   # each watches agent t0/0's reports
        assert want[name]["stats/field"] >= 3, name
    total = Counter()
    for c in want.values():
        total.update(c)
    assert Counter(s["invalid_by_kind"]) == total
    assert s["invalid_messages"] == sum(total.values()) + rec.undecodable
    assert_bit_for_bit(run.dir / "run.mcap")


def test_ctrl_c_stops_every_child_within_10_s(tmp_path):
    run = LiveRun(tmp_path, TINY)
    run.wait_sim_time(1.0)
    pgid = run.info["process_group"]
    pids = list(run.info["children"].values())
    os.killpg(run.proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the launcher's own group
    start = time.monotonic()
    code, out, err = run.finish(timeout=30)
    wait_for(lambda: group_empty(pgid) and all(process_gone(p) for p in pids), 10 - (time.monotonic() - start),
             "every child to exit")
    assert time.monotonic() - start < 10
    assert code == 130
    assert (run.dir / "run.mcap").exists()
    from supcov.mcap_io import is_finished

    assert is_finished(run.dir / "run.mcap"), "the recorder did not finish the file on Ctrl-C"


def test_a_required_child_dying_stops_the_run(tmp_path):
    run = LiveRun(tmp_path, TINY, "--no-restart")
    run.wait_sim_time(1.0)
    pids = list(run.info["children"].values())
    os.kill(run.info["children"]["world"], signal.SIGKILL)
    code, out, err = run.finish(timeout=60)
    assert code == 1
    assert "world killed by SIGKILL" in err
    wait_for(lambda: all(process_gone(p) for p in pids), 15, "every child to exit")


def test_bad_scenario_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(Path(TINY).read_text().replace("r_a = 0.9", "r_a = 3.0"))
    res = run_cli("run", str(bad), "--out", str(tmp_path / "x"), timeout=60)
    assert res.returncode == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "r_a" in lines[0], res.stderr
    assert not (tmp_path / "x").exists(), "nothing may start before the input is validated"


def test_sigkilled_recorder_loses_at_most_one_flush_interval(tmp_path):
    """The real recorder process, killed mid-run: its file is still read, and it lacks at most ~1 s of traffic.

    The launcher's recorder flushes every 0.5 s; the bound allows as much again for a loaded machine.
    """
    from supcov.mcap_io import is_finished, read_records

    run = LiveRun(tmp_path, TINY, "--no-restart")
    run.wait_sim_time(5.0)
    # The kill lands between these two readings: what was lost is judged from the first, nothing recorded
    # after it from the second, so a stall of this thread around the kill moves neither.
    before = time.time_ns()
    os.kill(run.info["children"]["recorder"], signal.SIGKILL)
    after = time.time_ns()
    code, out, err = run.finish(timeout=60)
    assert code == 1 and "recorder killed by SIGKILL" in err
    path = run.dir / "run.mcap"
    assert not is_finished(path)
    last = max(r.log_time_ns for r in read_records(path))
    assert last <= after, "a message recorded after the kill"
    assert (before - last) / 1e9 <= 1.0, "more than a second of traffic was lost"
    arr = load_recording(path).log.arrays()
    # Poses up to the last flush, of every agent.  The newest recorded tick may be cut in the middle
    # (the kill lands between two agents' poses of one tick): the one before it is whole.
    assert len(arr.t) > 1 and np.isfinite(arr.p[-2]).all()
