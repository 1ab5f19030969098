"""``supcov info``, ``supcov recover`` and ``supcov export --foxglove`` (supcov.app.postrun, supcov.analysis.foxglove).

Recordings are made in-test: the in-process engine runs a few hundred ticks and its bus messages are
written with McapRecorder exactly as the recorder node writes them (wire codec, one key per channel,
run metadata); a SIGKILLed recorder is a child process doing the same.  Every kind of file the
project writes (finished, recovered after SIGKILL, Foxglove export) is checked with the official
TypeScript reader through tests/js/validate_mcap.mjs (skipped, saying so, without Node or
``sh tests/js/install.sh``).
"""

from __future__ import annotations

import argparse
import base64
import importlib.util
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from supcov import wire
from supcov.analysis.foxglove import SCHEMAS, export_foxglove
from supcov.app.engine import Engine
from supcov.app.postrun import info_dict, register
from supcov.field import q_of_a
from supcov.mcap_io import McapRecorder, is_finished, mcap_info, read_records, recover, run_metadata
from supcov.scenario import load_scenario
from supcov.transition import Mode

pytestmark = pytest.mark.xdist_group("postrun")  # one worker: the recorded runs are made once (tests/conftest.py)

REPO = Path(__file__).resolve().parents[3]
TINY = REPO / "tests" / "data" / "tiny.toml"
T0_NS = 1_700_000_000_000_000_000
STEP_NS = 10_000          # synthetic receive-time step between two recorded messages, ns
WAIT_S = 15.0             # bound on any wait for an observable event (loaded 2-core machine)


def _load_mcap_io_tests():
    # tests are not a package (--import-mode=importlib): load the sibling module by path to reuse its helpers.
    spec = importlib.util.spec_from_file_location("_mcap_io_tests", REPO / "tests" / "supcov" / "test_mcap_io.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_mio = _load_mcap_io_tests()
needs_node, node_validate = _mio.needs_node, _mio.node_validate


# ---------------------------------------------------------------------------------------------
# Recordings
# ---------------------------------------------------------------------------------------------


class EngineRun:
    """An engine run's bus messages as the recorder would store them, and the engine for reference values."""

    def __init__(self, scenario: str | Path, ticks: int, run_id: str = "test"):
        self.sc = load_scenario(str(scenario))
        self.engine = Engine(self.sc, run_id=run_id)
        self.run_id = run_id
        self.messages: list[tuple[str, bytes, object]] = []   # (key, payload, message object)
        seqs: Counter = Counter()

        on_wire = wire.OnTheWire(self.engine.keys)

        def tap(key: str, msg) -> None:
            for key, msg in on_wire(key, msg):
                self.messages.append((key, wire.encode(msg, seqs[key]), msg))
                seqs[key] += 1

        self.engine.bus.tap(tap)
        self.engine.run(max_ticks=ticks)

    def metadata(self) -> dict:
        return run_metadata(scenario_name=self.sc.name, run_id=self.run_id, mode="lockstep", seed=self.engine.seed,
                            scenario_toml=self.sc.source,
                            extra={"strategy": "supervised", "planner": self.sc.policy.planner, "root": "supcov"})

    def write(self, path: Path, keep=lambda key, msg: True) -> Counter:
        """Write the messages ``keep`` accepts, ``STEP_NS`` apart from T0_NS; returns the count per key."""
        counts: Counter = Counter()
        with McapRecorder(path, self.metadata(), fsync=False, chunk_size=64 * 1024) as rec:
            i = 0
            for key, payload, msg in self.messages:
                if keep(key, msg):
                    assert rec.write(key, payload, T0_NS + i * STEP_NS)
                    counts[key] += 1
                    i += 1
        return counts


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """400 ticks (20 s) of the 3-agent test scenario, recorded; plus the run's reference values."""
    run = EngineRun(TINY, ticks=400)
    path = tmp_path_factory.mktemp("tiny") / "tiny.mcap"
    counts = run.write(path)
    return {"run": run, "path": path, "counts": counts}


@pytest.fixture(scope="module")
def two_teams(tmp_path_factory):
    """120 ticks of the shipped two-team scenario, agent b/1 silent after tick 60 (as if lost)."""
    run = EngineRun("two-teams", ticks=120, run_id="two")
    path = tmp_path_factory.mktemp("two") / "two.mcap"

    def keep(key, msg):
        return not (key.startswith("supcov/two/agent/b/1/") and msg.k > 60)

    counts = run.write(path, keep)
    return {"run": run, "path": path, "counts": counts}


KILL_CHILD = r"""
import sys, time
from collections import Counter
from supcov import wire
from supcov.app.engine import Engine
from supcov.mcap_io import McapRecorder, run_metadata
from supcov.scenario import load_scenario

path, scenario = sys.argv[1], sys.argv[2]
sc = load_scenario(scenario)
eng = Engine(sc, run_id="killed")
rec = McapRecorder(path, run_metadata(scenario_name=sc.name, run_id="killed", mode="lockstep", seed=eng.seed,
                                      scenario_toml=sc.source, extra={"strategy": "supervised"}),
                   flush_interval_s=0.1, on_flush=lambda i: print("flush", i.messages_durable, flush=True))
seqs = Counter()

on_wire = wire.OnTheWire(eng.keys)

def tap(key, msg):
    for key, msg in on_wire(key, msg):
        rec.write(key, wire.encode(msg, seqs[key]), time.time_ns())
        seqs[key] += 1

eng.bus.tap(tap)
rec.start()
for s in eng.supervisors:
    s.initial().publish(eng.bus.publish, eng.keys)
while True:  # until SIGKILLed: finish() never runs, as in a hard crash
    eng.tick()
    time.sleep(0.002)
"""


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A recorder of a real engine run SIGKILLed in a child process after three flushes."""
    path = tmp_path_factory.mktemp("killed") / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(path), str(TINY)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stdout], daemon=True).start()
    try:
        flushes, deadline = 0, time.monotonic() + WAIT_S
        while flushes < 3:
            try:
                line = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"child reported {flushes} flushes in {WAIT_S} s; stderr: {proc.stderr.read()}")
            flushes += line.startswith("flush")
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=WAIT_S) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not is_finished(path)
    return path


# ---------------------------------------------------------------------------------------------
# CLI helpers: the sub-commands as `supcov` builds them (register() on a fresh parser)
# ---------------------------------------------------------------------------------------------


def supcov(capsys, *argv: str) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="supcov")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    register(sub)
    ns = parser.parse_args([str(a) for a in argv])
    rc = ns.func(ns)
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_error_line(err: str, command: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"supcov {command}: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------------------------------
# info
# ---------------------------------------------------------------------------------------------


def test_info_on_a_finished_file(tiny, capsys):
    path, counts = tiny["path"], tiny["counts"]
    n = sum(counts.values())
    info = info_dict(path)
    assert info["finished"] and info["status"] == "finished"
    assert info["message_count"] == n
    assert {k: v["count"] for k, v in info["keys"].items()} == dict(counts)
    assert info["duration_s"] == pytest.approx((n - 1) * STEP_NS / 1e9)
    assert info["start_time_ns"] == T0_NS and info["end_time_ns"] == T0_NS + (n - 1) * STEP_NS
    # Per kind: every key of the run is classified, nothing is "other".
    kinds = info["kinds"]
    assert sum(v["count"] for v in kinds.values()) == n and "other" not in kinds
    assert kinds["pose"]["keys"] == 3 and kinds["pose"]["count"] == sum(c for k, c in counts.items()
                                                                        if k.endswith("/pose") and "/agent/" in k)
    assert kinds["pose"]["rate_hz"] == pytest.approx(kinds["pose"]["count"] / info["duration_s"])
    run = info["run"]
    assert (run["run_id"], run["scenario"], run["mode"], run["seed"], run["strategy"]) == \
        ("test", "tiny", "lockstep", "0", "supervised")
    assert run["versions"]["supcov"] and run["scenario_info"]["agents"] == 3

    rc, out, err = supcov(capsys, "info", path)
    assert rc == 0 and not err
    for needle in ("Status:            finished cleanly", "Run:               test (scenario tiny, lockstep, seed 0, "
                   "strategy supervised, planner nearest)", "Versions:", "Scenario:          tiny: 3 agents",
                   "Recorder:          " + str(n) + " messages written, 0 dropped", "Message kinds:",
                   "Kind: pose", "Topic information:", f"Messages:          {n}"):
        assert needle in out, needle
    assert "toml:" not in out  # the scenario is summarised, not dumped

    rc, out, _ = supcov(capsys, "info", "--json", path)
    got = json.loads(out)
    assert rc == 0 and got["keys"] == json.loads(json.dumps(info["keys"])) and got["status"] == "finished"


def test_info_on_a_sigkilled_file(killed, capsys):
    recs = list(read_records(killed))
    info = info_dict(killed)
    assert not info["finished"] and info["status"] == "unfinished" and info["recovered"]
    assert info["message_count"] == len(recs) > 0
    assert {k: v["count"] for k, v in info["keys"].items()} == dict(Counter(r.key for r in recs))
    assert info["duration_s"] == pytest.approx((max(r.log_time_ns for r in recs) -
                                                min(r.log_time_ns for r in recs)) / 1e9)
    assert info["run"]["run_id"] == "killed"
    rc, out, err = supcov(capsys, "info", killed)
    assert rc == 0 and not err
    assert "NOT finished" in out and f"supcov recover {killed} -o OUT" in out
    assert "no final report" in out


# ---------------------------------------------------------------------------------------------
# recover
# ---------------------------------------------------------------------------------------------


def test_recover_a_sigkilled_file(killed, tmp_path, capsys):
    dst = tmp_path / "recovered.mcap"
    rc, out, err = supcov(capsys, "recover", killed, "-o", dst)
    assert rc == 0 and not err
    assert is_finished(dst)
    original = list(read_records(killed))
    assert list(read_records(dst)) == original
    assert f"recovered {len(original)} messages" in out and "[unfinished:" in out and "finished)" in out
    info = info_dict(dst)
    assert info["finished"] and info["metadata"]["recovery"]["source_finished"] == "false"
    rc, out, _ = supcov(capsys, "info", dst)
    assert "Recovered:         from killed.mcap (unfinished)" in out

    # An existing output is refused, and left alone, without --force.
    before = dst.read_bytes()
    rc, out, err = supcov(capsys, "recover", killed, "-o", dst)
    assert rc == 2 and "already exists (pass --force" in one_error_line(err, "recover")
    assert dst.read_bytes() == before
    rc, out, err = supcov(capsys, "recover", killed, "-o", dst, "--force", "--compression", "lz4")
    assert rc == 0 and list(read_records(dst)) == original
    assert set(mcap_info(dst)["compression"]) == {"lz4"}


def test_cli_errors_are_one_line(tiny, tmp_path, capsys):
    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_text("hello\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    foreign = tmp_path / "foreign.mcap"   # a valid MCAP file that is not a supcov recording
    with McapRecorder(foreign) as rec:
        rec.write("some/key", b"\x00", 1)
    src = tiny["path"]
    cases = [
        (("info", tmp_path / "missing.mcap"), "no such file"),
        (("info", not_mcap), "not an MCAP file"),
        (("info", empty), "empty file"),
        (("info", tmp_path), "is a directory"),
        (("recover", tmp_path / "missing.mcap", "-o", tmp_path / "o.mcap"), "no such file"),
        (("recover", not_mcap, "-o", tmp_path / "o.mcap"), "not an MCAP file"),
        (("recover", src, "-o", src), "is the input file"),
        (("recover", src, "-o", src, "--force"), "is the input file"),
        (("recover", src, "-o", tmp_path), "is a directory"),
        (("recover", src, "-o", tmp_path / "no" / "o.mcap"), "does not exist"),
        (("recover", src), "-o/--output FILE is required"),
        (("recover", src, tmp_path / "o.mcap", "-o", tmp_path / "p.mcap"), "not both"),
        (("export", not_mcap, "-o", tmp_path / "o.mcap"), "not an MCAP file"),
        (("export", src, "-o", src), "is the input file"),
        (("export", foreign, "-o", tmp_path / "o.mcap"), "not a supcov recording"),
        (("export", "--foxglove", src), "-o/--output FILE is required"),
    ]
    for argv, needle in cases:
        rc, out, err = supcov(capsys, *argv)
        assert rc == 2, (argv, rc, err)
        assert needle in one_error_line(err, argv[0]), (argv, err)
    assert not (tmp_path / "o.mcap").exists() and not list(tmp_path.glob("*.partial"))
    # argparse refuses a negative rate and an unknown format flag itself (exit status 2).
    for argv in (("export", src, "-o", tmp_path / "o.mcap", "--rate", "-1"),
                 ("export", "--json", src, "-o", tmp_path / "o.mcap")):
        with pytest.raises(SystemExit) as exc:
            supcov(capsys, *argv)
        assert exc.value.code == 2


# ---------------------------------------------------------------------------------------------
# export --foxglove
# ---------------------------------------------------------------------------------------------


def check_schema(value, schema: dict, where: str = "$") -> None:
    """Validate ``value`` against the JSON-schema subset the export uses (type, properties, required, items,
    oneOf/const, minimum, maximum, base64 strings); stricter than JSON Schema: unknown fields are errors."""
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        ok = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
        good = any((t == "number" and isinstance(value, (int, float)) and not isinstance(value, bool)) or
                   (t == "integer" and isinstance(value, int) and not isinstance(value, bool)) or
                   (t in ok and isinstance(value, ok[t])) for t in types)
        assert good, f"{where}: {value!r} is not {types}"
    if "oneOf" in schema:
        assert sum(value == alt["const"] and type(value) is type(alt["const"]) for alt in schema["oneOf"]) == 1, \
            f"{where}: {value!r} not one of {[a['const'] for a in schema['oneOf']]}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        assert np.isfinite(value), where
        assert value >= schema.get("minimum", -np.inf) and value <= schema.get("maximum", np.inf), where
    if schema.get("contentEncoding") == "base64":
        base64.b64decode(value, validate=True)
    if isinstance(value, dict):
        props = schema["properties"]
        assert set(schema.get("required", [])) <= set(value), f"{where}: missing {set(schema['required']) - set(value)}"
        assert set(value) <= set(props), f"{where}: unknown fields {set(value) - set(props)}"
        for k, v in value.items():
            check_schema(v, props[k], f"{where}.{k}")
    if isinstance(value, list):
        for i, v in enumerate(value):
            check_schema(v, schema["items"], f"{where}[{i}]")


def read_export(path: Path) -> dict[str, list[tuple[int, dict]]]:
    """{topic: [(log_time_ns, message)]}, checking encodings and schema names on the way."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for ch in summary.channels.values():
            sch = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and sch.encoding == "jsonschema"
            assert json.loads(sch.data) == SCHEMAS[sch.name]
        for sch, ch, m in reader.iter_messages():
            msg = json.loads(m.data)
            check_schema(msg, SCHEMAS[sch.name], ch.topic)
            out.setdefault(ch.topic, []).append((m.log_time, msg))
    return out


def ns(ts: dict) -> int:
    """A Foxglove time as ns since 1970."""
    return ts["sec"] * 1_000_000_000 + ts["nsec"]


def entity_tick(m: dict) -> int:
    """The tick of a /scene/agents update (from its first entity's metadata)."""
    return int(next(kv["value"] for kv in m["entities"][0]["metadata"] if kv["key"] == "k"))


@pytest.fixture(scope="module")
def tiny_export(tiny, tmp_path_factory):
    dst = tmp_path_factory.mktemp("fox") / "tiny.foxglove.mcap"
    stats = export_foxglove(tiny["path"], dst)
    return {"path": dst, "stats": stats, "topics": read_export(dst)}


def test_export_topics_schemas_and_times(tiny, tiny_export):
    sc, topics, stats = tiny["run"].sc, tiny_export["topics"], tiny_export["stats"]
    schema_of = {"/scene/domain": "foxglove.SceneUpdate", "/scene/agents": "foxglove.SceneUpdate",
                 "/scene/supervisors": "foxglove.SceneUpdate", "/coverage": "foxglove.Grid",
                 "/poses/t0": "foxglove.PosesInFrame", "/tf": "foxglove.FrameTransforms",
                 "/status/t0": "supcov.TeamStatus", **{f"/agent/t0/{i}": "supcov.AgentStatus" for i in range(3)}}
    assert set(topics) == set(schema_of) == set(stats.topics)
    assert stats.undecodable == 0 and stats.src_messages == sum(tiny["counts"].values())
    # Rates: 20 ticks/s recorded; scenes at 10 Hz, grids at 2 Hz (sim time), both with the last tick.
    statuses = [m for _, m in topics["/status/t0"]]
    ks = [m["k"] for m in statuses]
    assert ks == sorted(ks) and len(ks) == stats.ticks
    # One time base: every timestamp is its message's log time (the recording's wall clock for that tick);
    # the simulated time of a scene or grid is that of the status with the same log time.
    t_at = {log_ns: m["t"] for log_ns, m in topics["/status/t0"]}
    assert len(t_at) == len(statuses)   # one log time per tick
    for topic, lst in topics.items():
        for log_ns, m in lst:
            stamps = [m["timestamp"]] if "timestamp" in m else \
                [x["timestamp"] for key in ("entities", "deletions", "transforms") for x in m.get(key, [])]
            assert stamps and all(ns(s) == log_ns for s in stamps), topic
    scene_t = [t_at[lt] for lt, _ in topics["/scene/agents"]]
    grid_t = [t_at[lt] for lt, _ in topics["/coverage"]]
    assert np.allclose(np.diff(scene_t[:-1]), 0.1) and np.allclose(np.diff(grid_t[:-1]), 0.5)
    assert scene_t[-1] == grid_t[-1] == pytest.approx(statuses[-1]["t"])
    for _, m in topics["/scene/agents"]:    # each agent entity names its tick and simulated time
        for e in m["entities"]:
            meta = {kv["key"]: kv["value"] for kv in e["metadata"]}
            assert float(meta["t"]) == pytest.approx(int(meta["k"]) * sc.run.dt, abs=1e-6)
    log_times = [lt for lst in topics.values() for lt, _ in lst]
    n = stats.src_messages
    assert T0_NS <= min(log_times) and max(log_times) <= T0_NS + (n - 1) * STEP_NS
    assert [lt for lt, _ in topics["/status/t0"]] == sorted(lt for lt, _ in topics["/status/t0"])
    # The source's metadata is carried over, with the export's provenance.
    with open(tiny_export["path"], "rb") as f:
        md = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert md["supcov"]["run_id"] == "test" and md["scenario"]["toml"] == sc.source
    assert md["export"]["source"] == "tiny.mcap" and md["export"]["format"] == "foxglove"


def test_export_values_match_the_run(tiny, tiny_export):
    run, topics = tiny["run"], tiny_export["topics"]
    sc, eng = run.sc, run.engine
    # The last grid is Q of the supervisor's own A: the rebuild integrates exactly as the supervisor does.
    _, grid = topics["/coverage"][-1]
    q = np.frombuffer(base64.b64decode(grid["data"]), dtype="<f4").reshape(-1, grid["column_count"])
    assert q.shape == eng.supervisors[0].field.a.shape
    assert grid["row_stride"] == 4 * grid["column_count"] and grid["cell_stride"] == 4
    assert grid["fields"] == [{"name": "q", "offset": 0, "type": 7}]
    np.testing.assert_allclose(q, q_of_a(eng.supervisors[0].field.a, sc.coverage), rtol=1e-6, atol=1e-6)
    # Team status: the supervisor's last status, field by field.
    last = next(m for _, _, m in reversed(run.messages) if type(m).__name__ == "Status")
    _, st = topics["/status/t0"][-1]
    assert (st["k"], st["covered_fraction"], st["e"], st["done"]) == (last.k, last.covered_fraction, last.e, last.done)
    assert st["modes"] == {m.name.lower(): last.modes.get(int(m), 0) for m in Mode}
    # Agent scalars and scene entities: the agents' last poses.
    poses = {(m.team, m.agent): m for _, _, m in run.messages if type(m).__name__ == "AgentPose"}
    for (team, i), p in poses.items():
        _, a = topics[f"/agent/{team}/{i}"][-1]
        assert (a["k"], a["x"], a["y"], a["gamma"], a["mode"]) == (p.k, p.p[0], p.p[1], p.gamma, int(p.mode))
    _, scene = topics["/scene/agents"][-1]
    ents = {e["id"]: e for e in scene["entities"]}
    assert set(ents) == {f"t0/{i}" for i in range(3)}
    p0 = poses[("t0", 0)]
    dot = ents["t0/0"]["spheres"][1]["pose"]["position"]   # the control point
    assert (dot["x"], dot["y"]) == pytest.approx((p0.p[0], p0.p[1]), abs=1e-4)
    # A sensing disk of radius R exactly while the agent senses, fainter as it senses less.
    disks = [(float(kv["value"]), e["cylinders"]) for _, m in topics["/scene/agents"] for e in m["entities"]
             for kv in e["metadata"] if kv["key"] == "sense"]
    assert any(s > 0 for s, _ in disks) and any(s == 0 for s, _ in disks)
    for s, cyl in disks:
        assert bool(cyl) == (s > 0)
        if cyl:
            assert cyl[0]["size"]["x"] == 2 * sc.sensor.R and cyl[0]["color"]["a"] == pytest.approx(0.25 * s, abs=2e-3)
    _, dom = topics["/scene/domain"][0]
    assert len(dom["entities"][0]["lines"][0]["points"]) == 4                 # the box outline
    _, tf = topics["/tf"][-1]
    assert {t["child_frame_id"] for t in tf["transforms"]} == {"t0/0", "t0/1", "t0/2", "t0/supervisor"}


@pytest.fixture(scope="module")
def two_export(two_teams, tmp_path_factory):
    dst = tmp_path_factory.mktemp("fox2") / "two.foxglove.mcap"
    stats = export_foxglove(two_teams["path"], dst, scene_rate_hz=0, grid_rate_hz=1, disks=False)
    return {"path": dst, "stats": stats}


@pytest.fixture(scope="module")
def killed_export(killed, tmp_path_factory):
    dst = tmp_path_factory.mktemp("fox3") / "killed.foxglove.mcap"
    export_foxglove(killed, dst)
    return dst


def test_export_two_teams_and_a_lost_agent(two_teams, two_export):
    stats = two_export["stats"]
    topics = read_export(two_export["path"])
    assert {"/status/a", "/status/b", "/poses/a", "/poses/b", "/agent/b/1"} <= set(topics)
    assert len(topics["/scene/agents"]) == stats.ticks == stats.scene_ticks       # rate 0 = every tick
    assert len(topics["/scene/supervisors"][0][1]["entities"]) == 2
    # b/1 disappears after tick 60: one deletion, then no entity, and its scalars stop.
    deletions = [(entity_tick(m), d) for _, m in topics["/scene/agents"] for d in m["deletions"]]
    assert [d["id"] for _, d in deletions] == ["b/1"] and deletions[0][1]["type"] == 0
    assert deletions[0][0] == 61
    later = [m for _, m in topics["/scene/agents"] if entity_tick(m) > deletions[0][0]]
    assert later and all("b/1" not in {e["id"] for e in m["entities"]} for m in later)
    assert topics["/agent/b/1"][-1][1]["k"] == 60
    assert all(not e["cylinders"] for _, m in topics["/scene/agents"] for e in m["entities"])   # --no-disks


def test_export_cli_and_export_of_an_unfinished_file(killed, tmp_path, capsys):
    dst = tmp_path / "killed.foxglove.mcap"
    rc, out, err = supcov(capsys, "export", killed, "-o", dst, "--rate", "5", "--grid-rate", "1")
    assert rc == 0 and not err and is_finished(dst)
    assert out.startswith(f"exported {killed} -> {dst}: ") and "/status/t0.covered_fraction" in out
    topics = read_export(dst)
    # Every status of a tick the recorder got to disk (the first one, before tick 0, has no tick: k = -1).
    n_status = sum(r.key.endswith("/status") for r in read_records(killed))
    assert len(topics["/status/t0"]) == n_status - 1 > 0 and "/coverage" in topics
    rc, out, err = supcov(capsys, "export", killed, "-o", dst)
    assert rc == 2 and "--force" in one_error_line(err, "export")


def test_the_old_spellings_of_export_and_recover_still_work_and_say_so(killed, tmp_path, capsys):
    """`export --foxglove IN OUT` and `recover IN OUT` (the spellings before -o) write the same files."""
    for argv, dst in ((("export", "--foxglove", killed), tmp_path / "old.foxglove.mcap"),
                      (("recover", killed), tmp_path / "old.mcap")):
        rc, out, err = supcov(capsys, *argv, dst)
        assert rc == 0 and is_finished(dst), (argv, err)
        assert err.strip() == f"supcov: the output file as a second argument ({dst}) is deprecated; use -o {dst}"
        new = tmp_path / f"new-{dst.name}"
        rc, _, err = supcov(capsys, *argv, "-o", new)
        assert rc == 0 and not err
        assert list(read_records(new)) == list(read_records(dst))


# ---------------------------------------------------------------------------------------------
# Every kind of file the project writes, read by the official TypeScript reader
# ---------------------------------------------------------------------------------------------


@needs_node
def test_node_reads_every_kind_of_file(tiny, killed, tiny_export, killed_export, two_export, tmp_path):
    recovered = tmp_path / "recovered.mcap"
    recover(killed, recovered)
    files = [tiny["path"], recovered, tiny_export["path"], killed_export, two_export["path"], killed]
    *good, raw = node_validate(*files)
    assert not raw["ok"]   # the SIGKILLed file itself has no footer: refused, as it should be
    for path, res in zip(files, good):
        assert res["ok"], res
        assert res["topics"] == _mio.python_counts(path) and res["dataSectionCrc"] == "ok", path
    assert good[0]["topics"] == dict(tiny["counts"]) and good[0]["json"]["messages"] == 0
    for path, res in zip(files[2:5], good[2:]):
        # Every message of the export parsed as JSON by Node and held its schema's required fields.
        assert res["json"]["messages"] == res["messageCount"] > 0
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        expected = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert res["json"]["schemas"] == expected
        assert set(expected.values()) <= set(SCHEMAS)
