"""``supcov replay`` (architecture §6): selection, pacing and delivery, checked by recording the replay.

Recordings come from the in-process engine (its bus tapped, every message encoded as on the
wire) with log times laid out like a live run's: TICK_NS between ticks, MSG_NS between the
messages of one tick.  Each networked test has its own router on a free loopback port;
waits are bounded and wait on events (messages received, a process gone), never on sleeps.
"""

from __future__ import annotations

import itertools
import signal
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from contextlib import contextmanager
from pathlib import Path

import msgpack
import pytest
import zenoh

from supcov import wire
from supcov import zenoh_io as zio
from supcov.app import replay as rp
from supcov.app.engine import Engine
from supcov.keys import Keys
from supcov.mcap_io import McapRecorder, read_metadata, read_records, run_metadata
from supcov.messages import Clock
from supcov.scenario import load_scenario

pytestmark = pytest.mark.xdist_group("replay")  # one worker: the recording is made once (tests/conftest.py)

RUN = "rec"
TICKS = 80
TICK_NS = 50_000_000     # 50 ms of log time per tick: the recording spans ~4 s
MSG_NS = 100_000         # 0.1 ms between the messages of one tick
BASE_NS = 1_700_000_000 * 10**9
WAIT = 60.0              # s, bound on every wait for network events (each ends when its event comes; a
                         # replay process took over 20 s to start publishing beside CPU hogs)


def make_recording(path: Path, scenario: str = "default", ticks: int = TICKS, run_id: str = RUN) -> list:
    """An engine run written as the recorder would; returns its records in file order."""
    sc = load_scenario(scenario)
    eng = Engine(sc, run_id=run_id)
    msgs: list[tuple[str, bytes, int]] = []
    seq: Counter = Counter()
    tick = [0, 0]   # ticks seen, messages in this tick

    on_wire = wire.OnTheWire(eng.keys)

    def tap(key: str, msg) -> None:
        if isinstance(msg, Clock):
            tick[0], tick[1] = tick[0] + 1, 0
        for key, msg in on_wire(key, msg):
            msgs.append((key, wire.encode(msg, seq[key]), BASE_NS + tick[0] * TICK_NS + tick[1] * MSG_NS))
            seq[key] += 1
            tick[1] += 1

    eng.bus.tap(tap)
    eng.run(max_ticks=ticks)
    # The world's last message of a run, so a real recorder knows the run is over.
    keys = Keys(run=run_id)
    last = Clock(t=eng.world.t, k=eng.world.k, dt=sc.run.dt, done=True)
    tap(keys.clock(), last)
    meta = run_metadata(scenario_name=sc.name, run_id=run_id, mode="lockstep", seed=eng.seed, scenario_toml=sc.source,
                        extra={"strategy": "supervised", "planner": sc.policy.planner, "root": "supcov"})
    with McapRecorder(path, meta, fsync=False) as rec:
        for key, payload, t in msgs:
            rec.write(key, payload, t)
    return list(read_records(path))


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    return path, make_recording(path)


# The test router lives in the pytest process: it announces a long lease so that a starved pytest process
# does not make its clients (a recorder or replay child) drop the link and lose what was in flight, which a
# router frozen past a 1 s lease does (tests/supcov/test_crosskey.py); every delivery test here counts all.
ROUTER_LEASE_MS = 60_000


@pytest.fixture
def router():
    with zio.open_router(args=zio.ZenohArgs(lease_ms=ROUTER_LEASE_MS)) as r:
        yield r


class Capture:
    """A recorder-like subscriber on ``<pattern>``: (key, payload, arrival ns) in arrival order."""

    def __init__(self, router: zio.Router, pattern: str = "supcov/**"):
        self.items: list[tuple[str, bytes, int]] = []
        self.data = 0                       # messages other than the replay clock
        self.clock_marks: list[int] = []    # self.data when each replay-clock tick arrived
        self._cond = threading.Condition()
        self.node = zio.ZenohNode(router.client_args()).start()
        self.node.subscribe(pattern, self._on_sample)

    def _on_sample(self, key: str, payload: bytes) -> None:   # Zenoh thread: store and notify only
        with self._cond:
            self.items.append((key, payload, time.monotonic_ns()))
            if key.endswith(rp.CLOCK_LEAF):
                self.clock_marks.append(self.data)
            else:
                self.data += 1
            self._cond.notify_all()

    def wait_for(self, pred, timeout: float = WAIT) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: pred(self.items), timeout)

    def close(self) -> None:
        self.node.close()


@contextmanager
def playing(router: zio.Router, path: Path, opts: rp.ReplayOptions):
    """Replay on a session that stays open until the test has checked delivery.

    ``rp.replay`` closes its session as soon as the router has taken the last message; messages
    the router still queues for a slow subscriber were seen lost when their source closed
    (3 sessions in one busy test process), so delivery tests keep the source open while they wait.
    ``rp.replay`` itself is exercised through the CLI below.
    """
    with zio.ZenohNode(router.client_args()) as node:
        yield rp.Player(node, rp.Source.open(path), opts).run()


def _remapped(key: str, new: str) -> str:
    return key.replace(f"supcov/{RUN}/", f"supcov/{new}/", 1)


# --------------------------------------------------------------------------- selection (no network)


def test_key_globs_match_like_zenoh_key_expressions():
    keys = ["/".join(t) for n in (1, 2, 3) for t in itertools.product(["a", "b", "ab"], repeat=n)]
    patterns = ["/".join(t) for n in (1, 2, 3) for t in itertools.product(["a", "*", "**", "$*b"], repeat=n)]
    for pat in patterns:
        ke = zenoh.KeyExpr.autocanonize(pat)
        rx = rp.keyexpr_regex(pat)
        for key in keys:
            assert bool(rx.fullmatch(key)) == ke.includes(zenoh.KeyExpr(key)), (pat, key)
    for bad in ("", "a//b", "a/b*", "/a"):
        with pytest.raises(ValueError):
            rp.keyexpr_regex(bad)


def test_key_filter_rules():
    prefix = "supcov/r1/"
    pose, state = prefix + "agent/t0/1/pose", prefix + "world/t0/1/state"
    f = rp.KeyFilter(topics=("agent/**",), prefix=prefix)              # relative to <root>/<run>/
    assert f(pose) and not f(state)
    assert rp.KeyFilter(topics=("supcov/*/agent/*/*/pose",), prefix=prefix)(pose)   # absolute
    f = rp.KeyFilter(topics=(prefix + "world/t0/1/state",), regex=r"/pose$", prefix=prefix)   # union
    assert f(pose) and f(state) and not f(prefix + "world/clock")
    f = rp.KeyFilter(exclude=("**/state", "world/clock"), prefix=prefix)   # everything else
    assert f(pose) and not f(state) and not f(prefix + "world/clock")
    f = rp.KeyFilter(topics=("**",), exclude=("agent/t0/1/**",), prefix=prefix)   # exclude wins
    assert f(state) and not f(pose)
    with pytest.raises(ValueError, match="--regex"):
        rp.KeyFilter(regex="(")
    with pytest.raises(ValueError, match="--exclude"):
        rp.KeyFilter(exclude=("a//b",))


def test_select_applies_filters_start_offset_and_remap(recording):
    path, records = recording
    src = rp.Source.open(path)
    assert (src.root, src.run_id) == ("supcov", RUN)

    def picked(**kw):
        stats = rp.SelectStats()
        out = [(s.record, s.key) for s in rp.select(src, rp.ReplayOptions(**kw), stats)]
        assert stats.seen == len(records) and stats.selected == len(out)
        return out, stats

    allof, _ = picked()
    assert [r for r, _ in allof] == records                    # everything, in log-time order
    got, st = picked(topics=("agent/*/*/pose",), exclude=("agent/t0/3/**",))
    want = [r for r in records if r.key.endswith("/pose") and "/agent/" in r.key and "/agent/t0/3/" not in r.key]
    ticks = sum(r.key.endswith("/world/clock") for r in records) - 1   # the last is clock(done)
    assert [r for r, _ in got] == want and len(want) == 3 * ticks
    assert st.filtered == len(records) - len(want)
    got, _ = picked(regex=r"/(status|clock)$")
    assert {r.key for r, _ in got} == {f"supcov/{RUN}/supervisor/t0/status", f"supcov/{RUN}/world/clock"}

    offset = 1.234
    got, st = picked(start_offset=offset)
    start = records[0].log_time_ns
    want = [r for r in records if r.log_time_ns - start >= offset * 1e9]
    assert [r for r, _ in got] == want and st.before_offset == len(records) - len(want) > 0

    got, _ = picked(run_id="other")
    assert [k for _, k in got] == [_remapped(r.key, "other") for r in records]
    assert [r.payload for r, _ in got] == [r.payload for r in records]   # payloads untouched


def test_announce_names_the_processes_whose_traffic_is_replayed(recording):
    src = rp.Source.open(recording[0])
    everyone = rp.announced(src, rp.ReplayOptions())
    assert everyone == [("world",), ("supervisor", "t0")] + [("agent", "t0", str(i)) for i in range(4)]
    # To run a new supervisor against the replay: everything but the supervisor's own traffic.
    assert rp.announced(src, rp.ReplayOptions(exclude=("supervisor/**",))) == [e for e in everyone
                                                                               if e[0] != "supervisor"]
    assert rp.announced(src, rp.ReplayOptions(topics=("agent/t0/2/**",))) == [("agent", "t0", "2")]


class _FakeNode:
    """Stands in for a ZenohNode: records (fake time, key, payload) of every put."""

    def __init__(self, clock):
        self.clock, self.puts = clock, []

    def put(self, key, payload):
        self.puts.append((self.clock.t, key, payload))


class _FakeClock:
    def __init__(self):
        self.t, self.sleeps = 100.0, []

    def now(self):
        return self.t

    def sleep(self, dt):
        assert dt >= 0
        self.sleeps.append(dt)
        self.t += dt


def test_schedule_is_anchored_loops_and_ticks_the_clock(recording):
    """Message i at t0 + (log_i − log_0)/rate; a loop continues the schedule; the clock ticks at HZ."""
    path, records = recording
    clock = _FakeClock()
    node = _FakeNode(clock)
    opts = rp.ReplayOptions(rate=4.0, loop=True, max_loops=2, clock_hz=10.0, delay=0.5)
    res = rp.Player(node, rp.Source.open(path), opts, now=clock.now, sleep=clock.sleep).run()
    assert clock.sleeps[0] == 0.5                                  # --delay first
    msgs = [p for p in node.puts if not p[1].endswith(rp.CLOCK_LEAF)]
    ticks = [p for p in node.puts if p[1].endswith(rp.CLOCK_LEAF)]
    assert res.published == len(msgs) == 2 * len(records) and res.loops == 2
    t0, log0 = msgs[0][0], records[0].log_time_ns
    span = (records[-1].log_time_ns - log0) / 1e9 / 4.0
    for n, (t, key, payload) in enumerate(msgs):
        rec = records[n % len(records)]
        assert (key, payload) == (rec.key, rec.payload)
        due = t0 + (n // len(records)) * span + (rec.log_time_ns - log0) / 1e9 / 4.0
        assert t == pytest.approx(due, abs=1e-9)
    assert ticks[0][1] == f"supcov/{RUN}/{rp.CLOCK_LEAF}"
    body = [msgpack.unpackb(p) for _, _, p in ticks]
    assert [b["seq"] for b in body] == list(range(len(ticks))) and len(ticks) == int(2 * span * 10) + 1
    assert all(b["type"] == rp.CLOCK_TYPE and b["rate"] == 4.0 for b in body)
    assert [t for t, _, _ in ticks] == pytest.approx([t0 + j / 10.0 for j in range(len(ticks))])
    # The clock tells which instant of the recording plays: 0.1 s of wall time = 0.4 s of recording.
    assert body[3]["offset_s"] == pytest.approx(1.2) and body[3]["log_time_ns"] == log0 + 1_200_000_000


# --------------------------------------------------------------------------- through a router


def test_replay_delivers_every_message_in_order_with_remapped_keys(recording, router):
    path, records = recording
    cap = Capture(router)
    try:
        with playing(router, path, rp.ReplayOptions(rate=8.0, run_id="copy")) as res:
            delivered = cap.wait_for(lambda items: len(items) >= len(records))
        assert delivered, f"got {len(cap.items)} of {len(records)} messages"
    finally:
        cap.close()
    assert res.published == len(records) and not res.interrupted
    got = [(k, p) for k, p, _ in cap.items]
    assert len(got) == len(records)
    want = [(_remapped(r.key, "copy"), r.payload) for r in records]
    per_key = defaultdict(list)
    for k, p in got:
        per_key[k].append(p)
    assert per_key == {k: [p for kk, p in want if kk == k] for k in {k for k, _ in want}}   # order per key
    assert got == want   # one session, one link: the global order survives too


def test_filtered_replay_with_start_offset_sends_exactly_the_selection(recording, router):
    path, records = recording
    # The supervisor's pose is selected, then excluded (since wire schema 3 there is no command key to exclude).
    opts = rp.ReplayOptions(rate=50.0, topics=("agent/**", "supervisor/*/status", "supervisor/*/pose"),
                            exclude=("supervisor/*/pose",), start_offset=2.0)
    want = [(s.key, s.record.payload) for s in rp.select(rp.Source.open(path), opts)]
    assert 0 < len(want) < len(records) / 3
    cap = Capture(router)
    try:
        with playing(router, path, opts):
            assert cap.wait_for(lambda items: len(items) >= len(want))
    finally:
        cap.close()
    assert [(k, p) for k, p, _ in cap.items] == want
    assert {k.rsplit("/", 1)[1] for k, _ in want} == {"pose", "status"}
    assert all("/agent/" in k for k, _ in want if k.endswith("/pose")), "an excluded supervisor pose was sent"


def _in_order(got: list, want: list) -> bool:
    """``got`` is ``want`` with possibly some items missing, in the same order."""
    it = iter(want)
    return all(any(g == w for w in it) for g in got)


def _recorder_cmd(scenario_toml: Path, run_id: str, endpoint: str, out: Path) -> list[str]:
    return [sys.executable, "-m", "supcov.app.cli", "record", str(scenario_toml), "--run-id", run_id,
            "--connect", endpoint, "--output", str(out)]


def test_real_recorder_records_the_replay_at_a_quarter_of_the_duration(recording, router, tmp_path):
    """`supcov record` against `replay --rate 4 --run-id`: the same messages, sent over a quarter of the
    recording's duration ± 10 % (judged where they are sent; see below)."""
    path, records = recording
    toml = tmp_path / "scenario.toml"
    toml.write_text(read_metadata(path)["scenario"]["toml"], encoding="utf-8")
    out = tmp_path / "replayed.mcap"
    up = threading.Event()
    with zio.ZenohNode(router.client_args()) as watcher:
        watcher.watch_liveliness("supcov/again/alive/recorder", lambda k: up.set(), lambda k: None)
        proc = subprocess.Popen(_recorder_cmd(toml, "again", router.endpoint, out), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        try:
            assert up.wait(WAIT), "the recorder never announced itself"
            with zio.ZenohNode(router.client_args()) as node:
                sent: list[int] = []   # time.monotonic_ns() once each put of the replay returned
                put = node.put

                def timed_put(key: str, payload: bytes, **kw) -> None:
                    put(key, payload, **kw)
                    sent.append(time.monotonic_ns())

                node.put = timed_put
                res = rp.Player(node, rp.Source.open(path), rp.ReplayOptions(rate=4.0, run_id="again")).run()
                # The replayed clock(done) ends the recording, as in a live run (the source stays open meanwhile,
                # see playing()).
                output, _ = proc.communicate(timeout=WAIT)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, output
    assert res.published == len(records)
    got = list(read_records(out))
    own_stats = "supcov/again/stats/recorder"
    replayed = [r for r in got if r.key != own_stats]
    assert {r.key for r in got} - {r.key for r in replayed} <= {own_stats}
    assert [(r.key, r.payload) for r in replayed] == [(_remapped(r.key, "again"), r.payload) for r in records]
    duration = (records[-1].log_time_ns - records[0].log_time_ns) / 1e9
    # The pace is judged at the sender. The recorder's log times are arrival times: beside 6-8 CPU hogs the
    # recorder fell behind for the whole last tenth of the replay (its span 1.12-1.96 s for 1.01 s, 4 of 8
    # runs, while the player was at most 0.23 s late), and no envelope of arrivals sees through that. A
    # starved player sends late and then catches up (lateness never accumulates, supcov.app.replay), so the
    # earliest send against the schedule at each end marks where the schedule was; the worst lateness the
    # player saw is allowed on top, for a player starved through the whole last tenth. Each message's exact
    # time on the schedule is test_schedule_is_anchored_loops_and_ticks_the_clock's (a fake clock).
    assert len(sent) == len(records)
    lag = [(t - sent[0]) / 1e9 - (r.log_time_ns - records[0].log_time_ns) / 1e9 / 4.0
           for t, r in zip(sent, records, strict=True)]
    tenth = max(1, len(lag) // 10)
    span = duration / 4.0 + (min(lag[-tenth:]) - min(lag[:tenth]))
    raw = (sent[-1] - sent[0]) / 1e9
    assert abs(span - duration / 4.0) <= 0.10 * duration / 4.0 + res.max_late_s, (span, raw, duration, res.max_late_s)


def test_cli_loops_ticks_the_clock_and_stops_cleanly_on_ctrl_c(recording, router):
    path, records = recording
    cap = Capture(router, "supcov/live/**")
    proc = subprocess.Popen([sys.executable, "-m", "supcov.app.cli", "replay", str(path), "--rate", "20", "--loop",
                             "--clock", "50", "--run-id", "live", "--connect", router.endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # The second pass under way and the clock ticking in it: then Ctrl-C.
        n = len(records)
        assert cap.wait_for(lambda _: cap.data > n + 10 and cap.clock_marks and cap.clock_marks[-1] > n), \
            f"{cap.data} messages, clock ticks after {cap.clock_marks[-3:]}"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        cap.close()
    assert proc.returncode == 130, err
    assert "interrupted after" in out and "replay clock ticks" in out, out
    assert "Traceback" not in err, err
    data = [(k, p) for k, p, _ in cap.items if not k.endswith(rp.CLOCK_LEAF)]
    want = [(_remapped(r.key, "live"), r.payload) for r in records]
    # Two passes of the recording, in order (every message is checked by the tests above; a
    # subscriber starved by a loaded machine has been seen to miss large messages here, see
    # the report, so only order and repetition are asserted).
    second = next(i for i, m in enumerate(data) if i and m == want[0])
    assert _in_order(data[:second], want) and _in_order(data[second:], want)
    assert len(data[:second]) >= 0.9 * n and data[second:second + 5] == want[:5]
    clocks = [msgpack.unpackb(p) for k, p, _ in cap.items if k == f"supcov/live/{rp.CLOCK_LEAF}"]
    assert len(clocks) >= 3 and [c["seq"] for c in clocks] == list(range(len(clocks)))
    assert clocks[0]["loop"] == 0 and clocks[-1]["loop"] == 1


def test_cli_prints_the_final_count(recording, router, capsys):
    path, records = recording
    n = sum(r.key.endswith("/status") for r in records)
    from supcov.app.cli import main as cli_main

    rc = cli_main(["replay", str(path), "--rate", "50", "--topics", "**/status", "--quiet", "--connect", router.endpoint])
    out = capsys.readouterr().out
    assert rc == 0 and f"replayed {n} messages on 1 keys" in out and f"{len(records) - n} filtered out" in out, out


def test_bad_input_is_one_clear_error(recording, tmp_path, capsys):
    path, _ = recording
    parser = _parser()
    for argv, words in ((["replay", str(tmp_path / "missing.mcap")], "no such file"),
                        (["replay", str(path), "--regex", "("], "--regex"),
                        (["replay", str(path), "--topics", "a//b"], "--topics")):
        ns = parser.parse_args(argv)
        assert ns.func(ns) == 2
        assert words in capsys.readouterr().err
    for argv in (["replay", str(path), "--rate", "0"], ["replay", str(path), "--run-id", "a/b"],
                 ["replay", str(path), "--start-offset", "-1"]):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 2
    port = zio.free_tcp_port()
    nobody = zio.ZenohArgs(mode="client", connect=[f"tcp/127.0.0.1:{port}"], connect_timeout_ms=100)
    with pytest.raises(rp.NoRouter, match=f"no Zenoh router answered at tcp/127.0.0.1:{port}"):   # exit status 1
        rp.replay(path, rp.ReplayOptions(), nobody, quiet=True)


@pytest.mark.timeout(60)
def test_without_a_router_the_cli_says_in_one_line_how_to_get_one(recording, tmp_path, capsys):
    path, _ = recording
    ep = f"tcp/127.0.0.1:{zio.free_tcp_port()}"   # nobody listens there
    short = tmp_path / "short.json5"
    short.write_text("{ connect: { timeout_ms: 300 } }\n")   # give up on the router after 0.3 s, not 5 s
    from supcov.app.cli import main as cli_main

    rc = cli_main(["replay", str(path), "--connect", ep, "--config", str(short)])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"supcov replay: no Zenoh router answered at {ep}: ")
    assert f"`supcov router --listen {ep}`" in err and f"`supcov replay FILE --listen {ep}`" in err


@pytest.mark.timeout(300)
def test_replay_with_listen_is_the_router_the_others_connect_to(recording):
    """`replay --listen EP` with no router anywhere: a client of EP receives the replay, every key of it."""
    path, records = recording
    ep = f"tcp/127.0.0.1:{zio.free_tcp_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "supcov.app.cli", "replay", str(path), "--listen", ep, "--loop",
                             "--rate", "20", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    got: dict[str, bytes] = {}
    cond = threading.Condition()

    def on_sample(key: str, payload: bytes) -> None:   # Zenoh thread: store and notify only
        with cond:
            got[key] = payload
            cond.notify_all()

    want = {r.key for r in records}
    try:
        # The client retries until the replay's router is up (bounded by the connect timeout).
        with zio.ZenohNode(zio.ZenohArgs(mode="client", connect=[ep], connect_timeout_ms=60_000)) as node:
            node.subscribe("supcov/**", on_sample)
            with cond:   # looping: every key comes round again however late the client joined
                assert cond.wait_for(lambda: want <= set(got), 60), sorted(want - set(got))[:5]
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=WAIT)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted after" in out
    # What arrived is what was recorded, byte for byte (the newest message of each key is one of its records).
    by_key: dict[str, set[bytes]] = defaultdict(set)
    for r in records:
        by_key[r.key].add(r.payload)
    assert all(got[k] in by_key[k] for k in want)


def _parser():
    import argparse

    parser = argparse.ArgumentParser(prog="supcov")
    rp.register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_announce_holds_the_replayed_processes_tokens_for_the_replay(recording, router):
    """`replay --announce`, as the README's "a live supervisor against the replay" use: the tokens of exactly
    the processes whose traffic is replayed appear before their first message and go when the replay ends."""
    path, records = recording
    lock = threading.Condition()
    data: list[str] = []
    appeared: list[tuple[str, int]] = []   # (token key, data messages received before it)
    gone: list[str] = []

    def on_data(key: str, payload: bytes) -> None:    # Zenoh thread: store and notify only
        with lock:
            data.append(key)
            lock.notify_all()

    def on_appeared(key: str) -> None:
        with lock:
            appeared.append((key, len(data)))
            lock.notify_all()

    def on_gone(key: str) -> None:
        with lock:
            gone.append(key)
            lock.notify_all()

    want = {"supcov/ann/alive/" + "/".join(n)
            for n in rp.announced(rp.Source.open(path), rp.ReplayOptions(exclude=("supervisor/**",)))}
    assert len(want) == 5                      # the world and four agents; not the supervisor
    # One session for data and tokens: both come over its one link from the router, in order.
    with zio.ZenohNode(router.client_args()) as node:
        node.subscribe("supcov/ann/**", on_data)
        node.watch_liveliness("supcov/ann/alive/**", on_appeared, on_gone)
        res = subprocess.run([sys.executable, "-m", "supcov.app.cli", "replay", str(path), "--rate", "8",
                              "--run-id", "ann", "--exclude", "supervisor/**", "--announce",
                              "--connect", router.endpoint], capture_output=True, text=True, timeout=WAIT * 3)
        assert res.returncode == 0, res.stderr
        with lock:
            assert lock.wait_for(lambda: set(gone) >= want, WAIT), (gone, appeared)
    assert {k for k, _ in appeared} == want
    assert all(before == 0 for _, before in appeared), appeared
    assert data and not any("/supervisor/" in k for k in data)
