"""Recordings in segments (a recorder restarted with ``--continue``) read as one; gaps reported per key.

Recordings come from the in-process engine, encoded as on the wire (real payloads with their
publishers' sequence numbers), and are cut into segments here the way a recorder that died and
was restarted leaves them: the first segment killed (no summary, a torn tail), messages missing
while no recorder ran, the later segments finished.  The single file they came from is the truth
the segments are compared with.  One test runs the real recorder process twice against a router.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from supcov import wire
from supcov.app import postrun
from supcov.app import report as rpt
from supcov.app.cli import main as cli_main
from supcov.app.engine import Engine
from supcov.keys import Keys
from supcov.mcap_io import (FileOrderReader, McapRecorder, Record, is_finished, read_metadata, read_records,
                            run_metadata)
from supcov.mcap_io.segments import next_segment, recording_segments, segment_path
from supcov.messages import AgentPose, Mode
from supcov.scenario import load_scenario
from recorder.node import plan_output
from supcov.zenoh_io import ZenohArgs, ZenohNode, make_config, open_router

sys.path.insert(0, str(Path(__file__).parent))
from test_launch import process_gone  # noqa: E402  (one zombie-aware liveness check)

pytestmark = pytest.mark.xdist_group("segments")  # one worker: the engine's messages are made once (tests/conftest.py)

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "tests" / "data" / "tiny.toml"
CLI = [sys.executable, "-m", "supcov.app.cli"]
T0_NS = 1_700_000_000_000_000_000
MSG_NS = 100_000          # log time between two recorded messages, ns
WAIT_S = 30.0             # bound on any wait for an observable event (loaded 2-core machine)


def engine_messages(ticks: int, run_id: str = "seg") -> tuple[dict, list[Record]]:
    """(metadata, records) of a lockstep engine run of tiny, as the recorder would have written them."""
    sc = load_scenario(str(TINY))
    eng = Engine(sc, run_id=run_id)
    recs: list[Record] = []
    seq: Counter = Counter()

    on_wire = wire.OnTheWire(eng.keys)

    def tap(key: str, msg) -> None:
        for key, msg in on_wire(key, msg):
            recs.append(Record(key, wire.encode(msg, seq[key]), T0_NS + len(recs) * MSG_NS,
                               T0_NS + len(recs) * MSG_NS, seq[key]))
            seq[key] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=ticks)
    meta = run_metadata(scenario_name=sc.name, run_id=run_id, mode="lockstep", seed=eng.seed,
                        scenario_toml=sc.source, extra={"strategy": "supervised", "planner": sc.policy.planner,
                                                        "root": "supcov"})
    return meta, recs


def write(path: Path, meta: dict, recs: list[Record], *, chunk_size: int = 64 * 1024) -> None:
    with McapRecorder(path, meta, fsync=False, chunk_size=chunk_size) as rec:
        for r in recs:
            assert rec.write(r.key, r.payload, r.log_time_ns, r.publish_time_ns)


def kill_tail(path: Path, keep: float) -> None:
    """Cut a finished file to ``keep`` of its size: a recorder SIGKILLed mid-chunk leaves such a file."""
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])


@pytest.fixture(scope="module")
def run_msgs():
    return engine_messages(400)


@pytest.fixture(scope="module")
def single(run_msgs, tmp_path_factory):
    meta, recs = run_msgs
    path = tmp_path_factory.mktemp("single") / "run.mcap"
    write(path, meta, recs)
    return path


def split(folder: Path, meta: dict, recs: list[Record], cuts: list[tuple[float, float]], *,
          kill_first: float | None = None) -> list[Path]:
    """Segments of ``recs`` in ``folder``: cut at fractions ``(a, b)`` of the run, messages in [a, b) not
    recorded (the recorder was down); ``kill_first``: the first segment is torn to that share of its size."""
    folder.mkdir(parents=True, exist_ok=True)
    n = len(recs)
    bounds = [0] + [x for a, b in cuts for x in (int(a * n), int(b * n))] + [n]
    paths = []
    for i in range(0, len(bounds), 2):
        path = segment_path(folder / "run.mcap", i // 2)
        extra = {"segment": {"index": str(i // 2), "first": "run.mcap"}} if i else {}
        write(path, {**meta, **extra}, recs[bounds[i]:bounds[i + 1]])
        paths.append(path)
    if kill_first is not None:
        kill_tail(paths[0], kill_first)
    return paths


def fields(recs) -> list[tuple]:
    return [(r.key, r.payload, r.log_time_ns, r.publish_time_ns) for r in recs]


# ---------------------------------------------------------------------------------------------
# Naming and reading


def test_segment_names_never_reuse_a_file(tmp_path):
    first = tmp_path / "run.mcap"
    assert next_segment(first) == (0, first)
    first.write_bytes(b"x")
    assert next_segment(first) == (1, tmp_path / "run.seg1.mcap")
    (tmp_path / "run.seg1.mcap").write_bytes(b"x")
    (tmp_path / "run.seg3.mcap").write_bytes(b"x")          # a hole (seg2 deleted) is never filled
    (tmp_path / "run.seg10.mcap").write_bytes(b"x")
    (tmp_path / "run.seg02.mcap").write_bytes(b"x")         # not the scheme: ignored
    (tmp_path / "other.seg1.mcap").write_bytes(b"x")
    assert next_segment(first) == (11, tmp_path / "run.seg11.mcap")
    assert recording_segments(first) == [first] + [tmp_path / f"run.seg{i}.mcap" for i in (1, 3, 10)]
    assert recording_segments(tmp_path) == recording_segments(first)   # a run folder means its run.mcap


def test_segments_read_as_one_recording(run_msgs, single, tmp_path):
    """Killed first segment + a gap + two finished segments: every recorded message once, in log-time order,
    and nothing else; the same through the first segment and through the run folder."""
    meta, recs = run_msgs
    # The second gap ends before any key's last message (agent 0's patches stop at about 0.70 of the run): a
    # key that never speaks again cannot show what it lost.
    paths = split(tmp_path / "run", meta, recs, [(0.3, 0.4), (0.6, 0.62)], kill_first=0.6)
    last = {r.key: n for n, r in enumerate(recs)}
    assert min(last.values()) >= int(0.62 * len(recs)), "a key ends inside the gaps: the test would prove less"
    assert not is_finished(paths[0]) and all(is_finished(p) for p in paths[1:])
    per_file = [list(read_records(p)) for p in paths[1:]]
    torn = list(FileOrderReader(paths[0], lambda k: True, segments=False))
    assert 0 < len(torn) < int(0.3 * len(recs)), "the torn first segment keeps a prefix only"
    expected = sorted(fields(recs[:len(torn)]) + [f for seg in per_file for f in fields(seg)], key=lambda f: f[2])
    for given in (paths[0], tmp_path / "run"):
        assert fields(read_records(given)) == expected
        reader = FileOrderReader(given, lambda k: True)
        assert [(k, p, t) for k, p, t in reader] == [(k, p, t) for k, p, t, _ in expected]
        assert reader.total == len(expected)
    assert fields(read_records(paths[1])) == fields(per_file[0]), "a later segment given alone is read alone"
    md = read_metadata(paths[0])
    assert md["supcov"]["run_id"] == "seg" and md["segments"]["count"] == "3"
    assert md["recorder"]["messages_written"] == str(sum(len(s) for s in per_file)), "killed one has no report"


def test_overlapping_segments_are_merged_by_log_time(run_msgs, tmp_path):
    """A recorder only frozen, not dead, while its successor ran: the two files overlap in time."""
    meta, recs = run_msgs
    part = recs[:3000]
    write(tmp_path / "run.mcap", meta, part[0::2])
    write(tmp_path / "run.seg1.mcap", meta, part[1::2])
    assert fields(read_records(tmp_path)) == fields(part)


def test_gaps_name_exactly_the_messages_lost_per_key(run_msgs, tmp_path):
    meta, recs = run_msgs
    # The second gap ends before any key's last message (agent 0's patches stop at about 0.70 of the run): a
    # key that never speaks again cannot show what it lost.
    paths = split(tmp_path / "run", meta, recs, [(0.3, 0.4), (0.6, 0.62)], kill_first=0.6)
    last = {r.key: n for n, r in enumerate(recs)}
    assert min(last.values()) >= int(0.62 * len(recs)), "a key ends inside the gaps: the test would prove less"
    recorded = Counter(k for k, _, _ in FileOrderReader(paths[0], lambda k: True))
    sent = Counter(r.key for r in recs)
    info = postrun.info_dict(tmp_path / "run")
    assert [s["path"] for s in info["segments"]] == [str(p) for p in paths]
    assert info["message_count"] == sum(recorded.values()) and not info["finished"]
    assert len(info["gaps"]) == 2
    lost = Counter()
    for g in info["gaps"]:
        assert g["duration_s"] > 0
        lost.update({k: v["lost"] for k, v in g["keys"].items()})
    # Every key the engine published goes on after the last gap, so every missing message is counted.
    assert {k: sent[k] - recorded[k] for k in sent if sent[k] > recorded[k]} == dict(lost)
    # The second gap: exactly the messages not written, per key.
    a, b = int(0.6 * len(recs)), int(0.62 * len(recs))
    assert {k: v["lost"] for k, v in info["gaps"][1]["keys"].items()} == dict(Counter(r.key for r in recs[a:b]))
    text = postrun.format_full_info(info)
    assert "Segments:" in text and "run.seg1.mcap" in text and text.count("\nGap:") == 2
    prefix = "supcov/seg/"
    worst = max(info["gaps"][1]["keys"].items(), key=lambda kv: (kv[1]["lost"], [-ord(c) for c in kv[0]]))
    assert f"{worst[0][len(prefix):]}: {worst[1]['lost']} lost" in text


def test_report_of_segments_without_loss_equals_the_single_file(run_msgs, single, tmp_path):
    """Cut without losing a message (a clean restart): report's summary and consistency are the single file's."""
    meta, recs = run_msgs
    split(tmp_path / "run", meta, recs, [(0.5, 0.5)])
    one, res1, _ = rpt.report(single, tmp_path / "one", figures=False, animation=False, quiet=True)
    two, res2, files = rpt.report(tmp_path / "run", tmp_path / "two", figures=False, animation=False, quiet=True)
    assert one == two
    assert res1.consistency.as_dict() == res2.consistency.as_dict() and res2.consistency.ok
    # A run folder without summary.json (no launcher wrote one) gets it, as the launcher would write it.
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written.pop("summary_by") == rpt.SUMMARY_BY and written == one


def test_recover_joins_the_segments_into_one_finished_file(run_msgs, tmp_path, capsys):
    meta, recs = run_msgs
    paths = split(tmp_path / "run", meta, recs, [(0.3, 0.4)], kill_first=0.7)
    out = tmp_path / "joined.mcap"
    assert cli_main(["recover", str(paths[0]), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "2 segments joined" in printed and "gap run.mcap -> run.seg1.mcap" in printed
    assert is_finished(out)
    assert fields(read_records(out)) == fields(read_records(paths[0]))
    md = read_metadata(out)
    assert md["recovery"]["segments"] == "run.mcap, run.seg1.mcap" and md["supcov"]["run_id"] == "seg"
    # recover would otherwise write a file the readers then take for a segment of the input
    assert cli_main(["recover", str(paths[0]), "-o", str(tmp_path / "run" / "run.seg5.mcap")]) == 2
    assert "is named as a later segment" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["info", "report", "export", "recover", "replay"])
def test_a_segment_of_another_run_is_refused_by_name(run_msgs, tmp_path, capsys, command):
    meta, recs = run_msgs
    split(tmp_path / "run", meta, recs[:2000], [(0.5, 0.5)])
    other = tmp_path / "other.mcap"
    write(other, run_metadata(scenario_name="tiny", run_id="another", mode="lockstep"), recs[:10])
    os.replace(other, tmp_path / "run" / "run.seg1.mcap")
    argv = {"info": ["info"], "report": ["report", "--quiet"], "export": ["export"],
            "recover": ["recover"], "replay": ["replay"]}[command] + [str(tmp_path / "run")]
    if command in ("export", "recover"):
        argv += ["-o", str(tmp_path / "out.mcap")]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "run.seg1.mcap: segment of run 'another'" in err[0], err
    assert not (tmp_path / "out.mcap").exists()


# ---------------------------------------------------------------------------------------------
# The recorder process, restarted


def test_record_refuses_what_would_mix_or_lose_recordings(run_msgs, tmp_path, capsys):
    meta, recs = run_msgs
    first = tmp_path / "run.mcap"
    write(first, meta, recs[:50])
    base = ["record", str(TINY), "--output", str(first), "--startup-timeout", "1"]
    assert cli_main(base + ["--run-id", "another", "--continue"]) == 2
    assert "recording of run 'seg', not of 'another'" in capsys.readouterr().err
    (tmp_path / "run.seg1.mcap").write_bytes((tmp_path / "run.mcap").read_bytes())
    assert cli_main(base + ["--run-id", "seg"]) == 2     # would replace run.mcap and leave seg1 to be mixed in
    assert "has later segments (run.seg1.mcap)" in capsys.readouterr().err
    assert fields(read_records(tmp_path / "run.seg1.mcap")) == fields(recs[:50]), "nothing was touched"
    (tmp_path / "run.seg1.mcap").unlink()
    (tmp_path / "run.mcap").write_bytes(b"")   # killed before its first flush: nothing to keep, unreadable
    assert plan_output(tmp_path / "run.mcap", "seg", cont=True) == (tmp_path / "run.mcap", {})
    (tmp_path / "run.mcap").unlink()
    write(tmp_path / "run.mcap", meta, recs[:5])
    assert plan_output(tmp_path / "run.mcap", "seg", cont=True) == (
        tmp_path / "run.seg1.mcap", {"segment": {"index": "1", "first": "run.mcap", "previous": "run.mcap"}})


class Tokens:
    """Appearances and disappearances of the recorder's liveliness token, as events."""

    def __init__(self):
        self.cond = threading.Condition()
        self.seen: list[str] = []

    def on(self, what: str):
        def cb(_key: str) -> None:
            with self.cond:
                self.seen.append(what)
                self.cond.notify_all()
        return cb

    def wait(self, what: str, count: int) -> None:
        with self.cond:
            assert self.cond.wait_for(lambda: self.seen.count(what) >= count, WAIT_S), (what, count, self.seen)


@pytest.mark.timeout(150)
def test_a_restarted_recorder_continues_the_recording_and_the_gap_is_counted(tmp_path):
    """The real recorder, SIGKILLed and started again with --continue: two segments, read as one; the
    messages published while no recorder ran are exactly the gap's losses, per key."""
    run_id = "restart"
    keys = Keys(run=run_id)
    out = tmp_path / "run.mcap"
    ctx = wire.WireContext.from_scenario(load_scenario(str(TINY)))
    agents = [("t0", i) for i in range(3)]
    sent: dict[str, list[int]] = {keys.pose(t, i): [] for t, i in agents}
    seq = Counter()

    def publish(pubs, n: int) -> None:
        for _ in range(n):
            for (t, i), pub in zip(agents, pubs):
                key = keys.pose(t, i)
                k = seq[key]
                pose = AgentPose(t=k * 0.05, k=k, team=t, agent=i, p=np.array([1.0 + i, 2.0]), theta=0.0,
                                 mode=Mode.COVERAGE, gamma=1.0, sense=1.0, u=np.zeros(2), lhat=float("nan"))
                pub.put(wire.encode(pose, k))
                sent[key].append(k)
                seq[key] += 1

    # The router (in this process) announces a long lease too: a starved pytest process must not make the
    # recorder child drop its link and lose poses that are not the gap's (see test_replay.ROUTER_LEASE_MS).
    with open_router(args=ZenohArgs(lease_ms=60_000)) as router:
        def recorder() -> subprocess.Popen:
            return subprocess.Popen([*CLI, "record", str(TINY), "--run-id", run_id, "--connect", router.endpoint,
                                     "--output", str(out), "--continue", "--flush-interval", "0.1"],
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        tokens = Tokens()
        procs = []
        # A long lease: a starved pytest worker keeps its link, and no put is lost while it reconnects
        # (test_launch.TEST_CLIENT_LEASE_MS); the gap counted below must be the recorder's alone.
        with ZenohNode(make_config(ZenohArgs(mode="client", connect=[router.endpoint], lease_ms=60_000))) as z:
            z.watch_liveliness(keys.alive("recorder"), tokens.on("up"), tokens.on("gone"))
            pubs = [z.publisher(keys.pose(t, i)) for t, i in agents]
            try:
                procs.append(recorder())
                tokens.wait("up", 1)
                publish(pubs, 40)
                # Durable: the first recorder flushed all 120 to its (first) segment.
                deadline_ok = _wait(lambda: out.exists() and sum(
                    1 for r in FileOrderReader(out, lambda k: "/pose" in k, segments=False)) >= 120)
                assert deadline_ok, "the first recorder never flushed the first 120 poses"
                procs[0].send_signal(signal.SIGKILL)
                assert procs[0].wait(timeout=WAIT_S) == -signal.SIGKILL
                tokens.wait("gone", 1)
                publish(pubs, 25)                 # nobody records these: the gap
                procs.append(recorder())
                tokens.wait("up", 2)
                publish(pubs, 30)
                assert _wait(lambda: (tmp_path / "run.seg1.mcap").exists() and sum(
                    1 for r in FileOrderReader(tmp_path / "run.seg1.mcap", lambda k: "/pose" in k,
                                               segments=False)) >= 90)
                procs[1].send_signal(signal.SIGINT)   # a clean stop finishes the second segment
                assert procs[1].wait(timeout=WAIT_S) == 0, procs[1].stdout.read()
            finally:
                for p in procs:
                    if p.poll() is None:
                        p.kill()
                        p.wait()
    assert not is_finished(out) and is_finished(tmp_path / "run.seg1.mcap")
    assert read_metadata(tmp_path / "run.seg1.mcap")["segment"] == {"index": "1", "first": "run.mcap",
                                                                      "previous": "run.mcap"}
    poses = [r for r in read_records(out) if r.key in sent]
    got = {k: [wire.decode("pose", r.payload, ctx)[1] for r in poses if r.key == k] for k in sent}
    for k, seqs in sent.items():
        assert got[k] == seqs[:40] + seqs[65:], k     # in order, once each; the 25 of the gap missing
    info = postrun.info_dict(out)
    (gap,) = info["gaps"]
    assert {k: v["lost"] for k, v in gap["keys"].items() if k in sent} == {k: 25 for k in sent}
    assert gap["duration_s"] > 0


def _wait(cond, timeout: float = WAIT_S) -> bool:
    """Bounded wait on a condition of the file system (the recorder's flushes): polls, orders nothing."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.05)
    return False


# ---------------------------------------------------------------------------------------------
# A launcher killed after the world finished: report writes the summary it would have written

# Fields only the launcher knows (its own wall clock, the processes it watched), or that differ by design.
LAUNCHER_ONLY = {"wall_time", "realtime_factor", "launcher_lost", "failed", "interrupted", "restarts", "summary_by"}
# Counters of one run's transport and load, not of the method: a lockstep node that sees no progress for a
# second puts its outputs again, and its receivers drop the repeats (seen in CI: one drop in one of two runs);
# a lockstep tick that waits longer than the stall warning (5 s, a starved machine) is a deadline miss of
# that run only (docs/messages.md). The rebuild of the same run below still compares both.
RUN_SPECIFIC = {"dropped_messages", "deadline_misses"}


@pytest.mark.timeout(400)
def test_report_writes_the_summary_of_a_run_whose_launcher_was_sigkilled(tmp_path):
    """`supcov run` SIGKILLed once the world sent its last clock (router and all: it lives in the launcher):
    the children stop by themselves, the recording is complete, and `supcov report RUN_FOLDER` writes the
    summary.json and figures the launcher would have: equal, field for field, to a normal run's but for what
    only a launcher knows."""
    quick = tmp_path / "quick.toml"
    quick.write_text(TINY.read_text().replace("goal = 0.999 ", "goal = 0.5   "), encoding="utf-8")
    normal = tmp_path / "normal"
    res = subprocess.run([*CLI, "run", str(quick), "--out", str(normal), "--quiet", "--no-figures",
                          "--timeout", "300"], capture_output=True, text=True, timeout=360)
    assert res.returncode == 0, res.stderr[-3000:]

    killed = tmp_path / "killed"
    proc = subprocess.Popen([*CLI, "run", str(quick), "--out", str(killed), "--quiet", "--no-figures",
                             "--timeout", "300"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    info = None
    try:
        assert _wait(lambda: (killed / "run.json").exists() and (killed / "run.json").read_text().strip(), 120)
        info = json.loads((killed / "run.json").read_text())
        keys = Keys(run=info["run_id"], root=info["root"])
        ctx = wire.WireContext.from_scenario(load_scenario(str(quick)))
        done = threading.Event()

        def on_clock(_key: str, payload: bytes) -> None:
            try:
                if wire.decode("clock", payload, ctx)[0].done:
                    done.set()
            except wire.WireError:
                pass

        with ZenohNode(make_config(ZenohArgs(mode="client", connect=[info["router"]], lease_ms=60_000))) as z:
            z.subscribe(keys.clock(), on_clock)   # (long lease: the last clock is not missed while reconnecting)
            assert done.wait(300), "the world never sent its last clock"
            proc.send_signal(signal.SIGKILL)
            assert proc.wait(timeout=WAIT_S) == -signal.SIGKILL
        children = info["children"]
        assert _wait(lambda: all(process_gone(pid) for pid in children.values()), 60), "children outlived the launcher"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if info is not None:
            try:
                os.killpg(info["process_group"], signal.SIGKILL)   # only if a child was left behind
            except ProcessLookupError:
                pass
    assert not (killed / "summary.json").exists(), "the launcher was killed too late to test anything"

    res = subprocess.run([*CLI, "report", str(killed), "--no-animation", "--quiet"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads((killed / "summary.json").read_text())
    want = json.loads((normal / "summary.json").read_text())
    assert got["summary_by"] == rpt.SUMMARY_BY
    assert {k: v for k, v in got.items() if k not in LAUNCHER_ONLY | RUN_SPECIFIC} == \
        {k: v for k, v in want.items() if k not in LAUNCHER_ONLY | RUN_SPECIFIC}
    # The transport's counters too are the launcher's own, where both read the same run.
    again = tmp_path / "normal-again"
    shutil.copytree(normal, again)
    (again / "summary.json").unlink()
    res = subprocess.run([*CLI, "report", str(again), "--no-animation", "--quiet"], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    rebuilt = json.loads((again / "summary.json").read_text())
    assert {k: v for k, v in rebuilt.items() if k not in LAUNCHER_ONLY} == \
        {k: v for k, v in want.items() if k not in LAUNCHER_ONLY}
    assert got["goal_reached"] and got["ticks"] > 0
    for png in ("trajectories.png", "error.png", "gamma.png", "distances.png"):
        assert (killed / png).stat().st_size > 0, png
    assert (killed / "run-report" / "consistency.json").exists()
