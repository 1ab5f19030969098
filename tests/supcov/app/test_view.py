"""``supcov view`` / ``supcov run --view``: the live Foxglove view (supcov.viewer), checked with a Foxglove
WebSocket protocol client against the run's own recording."""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from supcov.analysis.figures import accumulate  # noqa: E402
from supcov.analysis.foxglove import SCHEMAS  # noqa: E402
from supcov.analysis.recording import load_recording  # noqa: E402
from supcov.field import q_of_a  # noqa: E402
from supcov.scenario import load_scenario  # noqa: E402
from supcov.viewer import channel_topics  # noqa: E402
from supcov.zenoh_io import free_tcp_port  # noqa: E402

from supcov.app.foxglove_ws import SUBPROTOCOL, capture  # noqa: E402

pytestmark = pytest.mark.xdist_group("view")  # one worker: the live run of `live` is built once (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[3]
TINY = ROOT / "tests" / "data" / "tiny.toml"
CLI = [sys.executable, "-m", "supcov.app.cli"]
# Bound on one CLI call that only parses its arguments (or finds its port taken) and exits: a second on a
# quiet machine, over 30 s beside CPU hogs (the Python start and imports alone; seen).
SUBPROCESS_S = 90


def ns(ts: dict) -> int:
    return ts["sec"] * 1_000_000_000 + ts["nsec"]


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """A lockstep run of tiny with --view, watched from start to end by a protocol client."""
    out = tmp_path_factory.mktemp("view") / "run"
    port = free_tcp_port()
    t0 = time.time_ns()
    proc = subprocess.Popen(CLI + ["run", str(TINY), "--view", str(port), "--out", str(out), "--no-figures",
                                   "--quiet", "--timeout", "240"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        cap = asyncio.run(capture(f"ws://127.0.0.1:{port}", connect_timeout=150, run_timeout=260))
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, stderr.decode()
    return {"cap": cap, "rec": load_recording(out / "run.mcap"), "t0": t0, "t1": time.time_ns(), "out": out}


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_view_advertises_the_exports_channels_and_schemas(live):
    cap = live["cap"]
    sc = live["rec"].scenario
    assert cap.server_info is not None and cap.server_info["op"] == "serverInfo"
    topics = {ch["topic"]: ch for ch in cap.channels.values()}
    assert set(topics) == set(channel_topics(sc))
    assert {"/scene/agents", "/coverage", "/poses/t0", "/status/t0", "/agent/t0/2"} <= set(topics)
    for topic, ch in topics.items():
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        assert ch["schemaName"] == channel_topics(sc)[topic]
        assert json.loads(ch["schema"]) == SCHEMAS[ch["schemaName"]]
    # The server closed the connection itself, after the run's end (--linger), not our timeout.
    assert cap.closed_by_server


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_view_values_match_the_recording(live):
    cap, rec = live["cap"], live["rec"]
    sc, arr = rec.scenario, rec.log.arrays()
    by_topic: dict[str, list[tuple[int, dict]]] = {}
    for topic, log_ns, m in cap.messages:
        by_topic.setdefault(topic, []).append((log_ns, m))
    row = {int(k): r for r, k in enumerate(arr.k)}
    # Team status: every tick, each equal to what the supervisor published (the recording holds it).
    recorded = {s.k: s for s in rec.log.statuses["t0"]}
    statuses = [m for _, m in by_topic["/status/t0"]]
    # Counted from the first status the client got: the run does not wait for the view, whose process and
    # client can be up seconds after the first tick on a loaded machine (the whole of tiny takes ~17 s
    # beside 4 CPU hogs, and the first status seen was tick 24 or 52 there); from then on, every tick.
    since = [k for k in recorded if k >= statuses[0]["k"]]
    assert len(statuses) > 0.9 * len(since) and statuses[-1]["done"]
    for m in statuses:
        r = recorded[m["k"]]
        assert (m["covered_fraction"], m["e"], m["t"]) == (r.covered_fraction, r.e, r.t)
    # Time base: wall clock, every timestamp equal to the message's log time, within the run.
    tick_of_ns = {}
    for topic, lst in by_topic.items():
        for log_ns, m in lst:
            stamps = [m["timestamp"]] if "timestamp" in m else \
                [x["timestamp"] for key in ("entities", "deletions", "transforms") for x in m.get(key, [])]
            assert stamps and all(ns(s) == log_ns for s in stamps), topic
            assert live["t0"] <= log_ns <= live["t1"]
            if topic.startswith(("/status/", "/agent/")):  # a tick drawn before its status came has none
                tick_of_ns[log_ns] = m["k"]
    # Agents: scalars and the scene's control-point dots at the recorded poses of their tick.
    n_checked = 0
    for i in range(3):
        for _, m in by_topic[f"/agent/t0/{i}"]:
            r = row[m["k"]]
            assert (m["x"], m["y"], m["theta"]) == (arr.p[r, i, 0], arr.p[r, i, 1], arr.theta[r, i])
    for log_ns, m in by_topic["/scene/agents"]:
        for e in m["entities"]:
            meta = {kv["key"]: kv["value"] for kv in e["metadata"]}
            k, i = int(meta["k"]), int(e["id"].split("/")[1])
            assert tick_of_ns[log_ns] == k
            dot = e["spheres"][1]["pose"]["position"]
            assert (dot["x"], dot["y"]) == pytest.approx(tuple(arr.p[row[k], i]), abs=1e-4)
            n_checked += 1
    assert n_checked >= 30
    # Coverage: the last grid is Q of the sensing rebuilt from the recorded poses of the ticks the view had
    # (a Rebuild of the recording, not the view's own integration).  The view starts at the first tick it had
    # whole; the client, which connects while the run goes on, may have joined a few ticks later (its first
    # status is then later than the view's), so the start is found: the latest tick up to the client's first
    # status whose rebuild holds as much sensing as the grid (rebuilding from an earlier tick only adds).
    log_ns, grid = by_topic["/coverage"][-1]
    k_grid, k_first = tick_of_ns[log_ns], statuses[0]["k"]
    assert k_grid == statuses[-1]["k"]     # the final frame has the final grid
    q = np.frombuffer(base64.b64decode(grid["data"]), dtype="<f4").reshape(-1, grid["column_count"])
    inside = np.isfinite(q)
    assert inside.sum() > 0.9 * q.size

    def rebuilt_from(r0: int) -> np.ndarray:
        p = arr.p.copy()
        p[:r0] = np.nan
        _, a = next(accumulate(sc, dataclasses.replace(arr, p=p), [row[k_grid]]))
        return q_of_a(a, sc.coverage)[inside]

    lo, hi = 0, row[k_first]
    while lo < hi:   # float32 rounding of the grid sums to ~1e-4; one tick of one agent's sensing to ≫ 1e-3
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if rebuilt_from(mid).sum() >= q[inside].sum() - 1e-3 else (lo, mid - 1)
    np.testing.assert_allclose(q[inside], rebuilt_from(lo), rtol=1e-5, atol=1e-5)
    # The covered fraction seen in the grid is the supervisor's (φ = 1 everywhere in tiny).
    if lo == 0:
        frac = float((q[inside] >= sc.coverage.c_star).mean())
        assert frac == pytest.approx(statuses[-1]["covered_fraction"], abs=2 / q.size)


@pytest.mark.timeout(5 * SUBPROCESS_S + 30)
def test_view_bad_arguments_are_one_line(tmp_path):
    for argv, needle in ((["--port", "70000"], "--port"), (["--rate", "0"], "--rate"),
                         (["--linger", "-1"], "--linger"), (["--nice", "30"], "--nice")):
        r = subprocess.run(CLI + ["view", str(TINY), *argv], capture_output=True, text=True, timeout=SUBPROCESS_S)
        assert r.returncode != 0 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run(CLI + ["run", str(TINY), "--view", "0"], capture_output=True, text=True, timeout=SUBPROCESS_S)
    assert r.returncode != 0 and "--view" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.timeout(SUBPROCESS_S + 30)
def test_view_port_in_use_is_one_line():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run(CLI + ["view", str(TINY), "--port", str(port), "--startup-timeout", "1"],
                           capture_output=True, text=True, timeout=SUBPROCESS_S)
    assert r.returncode == 2 and f"cannot serve on 127.0.0.1:{port}" in r.stderr and "Traceback" not in r.stderr


def test_channel_topics_cover_every_team_and_agent():
    sc = load_scenario(str(ROOT / "tests" / "data" / "tiny-two-teams.toml"))
    topics = channel_topics(sc)
    for tm in sc.teams:
        assert topics[f"/status/{tm.name}"] == "supcov.TeamStatus"
    assert sum(t.startswith("/agent/") for t in topics) == sc.n_agents
    assert SUBPROTOCOL == "foxglove.sdk.v1"


def test_layout_names_only_served_topics_and_fields():
    """deploy/foxglove-layout.json shows topics the view serves, plots fields their schemas have."""
    layout = json.loads((ROOT / "deploy" / "foxglove-layout.json").read_text(encoding="utf-8"))
    served = {}
    for name in ("default", "two-teams"):
        served.update(channel_topics(load_scenario(name)))
    panels = layout["configById"]
    shown = set(panels["3D!supcov"]["topics"])
    assert {"/scene/agents", "/coverage", "/scene/domain", "/scene/supervisors"} <= shown <= set(served)
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert paths
    for path in paths:
        topic, _, field_path = path.partition(".")
        schema = SCHEMAS[served[topic]]
        for part in field_path.split("."):
            schema = schema["properties"][part]
        assert schema.get("type") in ("number", "integer"), path
    assert panels["RawMessages!agent"]["topicPath"] in served


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_view_serves_a_replay(live, tmp_path):
    """`supcov view` joins a replay of the recording like a live run: the statuses it serves are the recorded ones."""
    from supcov.mcap_io import read_metadata
    from supcov.zenoh_io import open_router

    mcap = live["out"] / "run.mcap"
    run_id = read_metadata(mcap)["supcov"]["run_id"]
    recorded = {s.k: s for s in live["rec"].log.statuses["t0"]}
    port = free_tcp_port()
    view_log = tmp_path / "view.log"   # a file, not a pipe nobody reads while the view runs
    with open_router() as router, open(view_log, "wb") as log_fh:
        view = subprocess.Popen(CLI + ["view", str(live["out"] / "scenario.toml"), "--run-id", run_id, "--connect",
                                       router.endpoint, "--port", str(port), "--linger", "1", "--nice", "0"],
                                stdout=subprocess.DEVNULL, stderr=log_fh)
        replay = None
        try:
            async def watch():
                nonlocal replay
                task = asyncio.create_task(capture(f"ws://127.0.0.1:{port}", connect_timeout=90, run_timeout=200))
                # The replay waits --delay s after joining before its first message, the view's subscriptions
                # are declared within that; a few lost first ticks would only lower the count checked below.
                replay = subprocess.Popen(CLI + ["replay", str(mcap), "--rate", "4", "--delay", "3", "--quiet",
                                                 "--connect", router.endpoint], stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL)
                return await task
            cap = asyncio.run(watch())
            assert replay.wait(timeout=120) == 0
            # Its own priority (--nice 0): at the default nice 10, in a suite run beside 20–30 busy processes, a
            # view that had served the whole replay had not exited 60 s after it (its stderr went to a pipe
            # then and was lost with the kill; now it is kept).
            try:
                view.wait(timeout=120)
            except subprocess.TimeoutExpired:
                pytest.fail("the view did not exit 120 s after the replay ended; its log ends:\n"
                            + view_log.read_text(errors="replace")[-4000:])
        finally:
            for p in (view, replay):
                if p is not None and p.poll() is None:
                    p.kill()
                    p.wait(timeout=10)
    assert view.returncode == 0, view_log.read_text(errors="replace")[-4000:]
    statuses = [m for t, _, m in cap.messages if t == "/status/t0"]
    assert len(statuses) > 0.8 * len(recorded) and statuses[-1]["done"]
    for m in statuses:
        r = recorded[m["k"]]
        assert (m["covered_fraction"], m["e"]) == (r.covered_fraction, r.e)
    assert any(t == "/coverage" for t, _, _ in cap.messages) and cap.closed_by_server
