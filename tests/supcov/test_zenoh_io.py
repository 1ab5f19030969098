"""supcov.zenoh_io against real Zenoh sessions on 127.0.0.1 (multicast scouting off).

Every test gets its own router on a port from free_tcp_port(), so parallel workers
cannot see each other.  Waits are bounded waits on events or conditions, never bare
sleeps used as synchronisation; timeouts are generous for a noisy 2-core machine.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from supcov import zenoh_io as zio
from supcov.zenoh_io import session as zio_session

CHILD = str(Path(__file__).with_name("zenoh_child.py"))
SPAWN_TIMEOUT = 60.0  # child start (interpreter + zenoh import + connect) on a busy machine (over 15 s seen
                      # beside CPU hogs); every wait on it ends when its event comes


def _get(conf, key):
    return json.loads(conf.get_json(key))


def _key(tag: str) -> str:
    return f"supcov/test-{uuid.uuid4().hex[:8]}/{tag}"


@pytest.fixture
def router():
    with zio.open_router() as r:
        yield r


def _spawn(mode: str, endpoint: str, key: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, CHILD, mode, endpoint, key],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _reap(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.communicate(timeout=SPAWN_TIMEOUT)


async def _next_event(alive: zio.LivelinessInbox, key: str, want: bool, timeout: float) -> zio.LivelinessEvent:
    """The next liveliness event for ``key`` with ``alive == want`` (bounded)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        for ev in alive.drain():
            if ev.key == key and ev.alive == want:
                return ev
        remaining = deadline - loop.time()
        if remaining <= 0 or not await alive.wait(remaining):
            raise AssertionError(f"no {'appeared' if want else 'gone'} event for {key} within {timeout} s")


# --------------------------------------------------------------------------- config


@pytest.mark.parametrize("mode", ["client", "peer", "router"])
def test_defaults_are_private(mode):
    conf = zio.make_config(zio.ZenohArgs(mode=mode))
    assert _get(conf, "mode") == mode
    assert _get(conf, "scouting/multicast/enabled") is False
    assert _get(conf, "transport/link/tx/lease") == zio.DEFAULT_LEASE_MS
    listen = _get(conf, "listen/endpoints")
    assert isinstance(listen, list)  # not Zenoh's per-mode default (tcp/[::]:7447)
    assert all(ep.startswith(f"tcp/{zio.LOOPBACK}:") for ep in listen)
    assert all(ep.startswith(f"tcp/{zio.LOOPBACK}:") for ep in _get(conf, "connect/endpoints"))
    expected_listen = {"client": [], "peer": ["tcp/127.0.0.1:0"], "router": ["tcp/127.0.0.1:7447"]}[mode]
    assert listen == expected_listen
    if mode == "client":
        assert _get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
        assert _get(conf, "connect/timeout_ms") == zio.DEFAULT_CONNECT_TIMEOUT_MS
    else:
        assert _get(conf, "scouting/gossip/enabled") is True


def test_default_mode_is_client():
    assert _get(zio.make_config(), "mode") == "client"


def test_config_file_loaded_first_then_flags_override(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text(
        """{
  // a user's file: peer, its own connect/listen and lease
  mode: "peer",
  connect: { endpoints: ["tcp/127.0.0.1:9001"] },
  listen: { endpoints: ["tcp/127.0.0.1:9002"] },
  transport: { link: { tx: { lease: 3000 } } },
}
"""
    )
    only_file = zio.make_config(zio.ZenohArgs(config_file=str(f)))
    assert _get(only_file, "mode") == "peer"
    assert _get(only_file, "connect/endpoints") == ["tcp/127.0.0.1:9001"]
    assert _get(only_file, "listen/endpoints") == ["tcp/127.0.0.1:9002"]
    assert _get(only_file, "transport/link/tx/lease") == 3000  # the file's value is kept
    assert _get(only_file, "scouting/multicast/enabled") is False  # a default the file left unset

    parser = argparse.ArgumentParser()
    zio.add_zenoh_arguments(parser)
    ns = parser.parse_args(
        ["--config", str(f), "--mode", "client", "--connect", "tcp/127.0.0.1:9100", "-e", "tcp/127.0.0.1:9101"]
    )
    args = zio.zenoh_args_from_namespace(ns)
    assert args == zio.ZenohArgs("client", ["tcp/127.0.0.1:9100", "tcp/127.0.0.1:9101"], [], str(f))
    merged = zio.make_config(args)
    assert _get(merged, "mode") == "client"
    assert _get(merged, "connect/endpoints") == ["tcp/127.0.0.1:9100", "tcp/127.0.0.1:9101"]
    assert _get(merged, "listen/endpoints") == ["tcp/127.0.0.1:9002"]  # not overridden: from the file
    assert _get(merged, "transport/link/tx/lease") == 3000


def test_file_may_enable_what_the_defaults_disable(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ scouting: { multicast: { enabled: true } } }')
    assert _get(zio.make_config(zio.ZenohArgs(config_file=str(f))), "scouting/multicast/enabled") is True


@pytest.mark.parametrize(
    "args, named",
    [
        (zio.ZenohArgs(connect=["tcp/127.0.0.1"]), "--connect 'tcp/127.0.0.1'"),
        (zio.ZenohArgs(connect=["127.0.0.1:7447"]), "--connect '127.0.0.1:7447'"),
        (zio.ZenohArgs(connect=["tcp/127.0.0.1:0"]), "--connect 'tcp/127.0.0.1:0'"),
        (zio.ZenohArgs(listen=["tcp/127.0.0.1:70000"]), "--listen 'tcp/127.0.0.1:70000'"),
        (zio.ZenohArgs(listen=["tpc/127.0.0.1:7447"]), "unknown protocol 'tpc'"),
        (zio.ZenohArgs(mode="server"), "--mode 'server'"),  # type: ignore[arg-type]
        (zio.ZenohArgs(config_file="/nonexistent/z.json5"), "--config '/nonexistent/z.json5'"),
    ],
)
def test_bad_input_gives_one_clear_error(args, named):
    with pytest.raises(zio.ZenohConfigError) as ei:
        zio.make_config(args)
    msg = str(ei.value)
    assert named in msg
    assert "\n" not in msg and ".rs:" not in msg  # no Rust source locations


def test_good_endpoints_pass():
    for ep in ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tls/router.example:7447", "udp/10.0.0.1:7447?rel=0",
               "tcp/localhost:7447#iface=lo", "unixsock-stream//tmp/z.sock"]:
        assert zio.check_endpoint(ep) == ep
    assert zio.check_endpoint("tcp/127.0.0.1:0", allow_port_zero=True)


def test_bad_endpoint_in_config_file_names_the_file(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ connect: { endpoints: ["tcp/127.0.0.1"] } }')
    with pytest.raises(zio.ZenohConfigError, match=r"--config .*z\.json5.* connect/endpoints 'tcp/127\.0\.0\.1'"):
        zio.make_config(zio.ZenohArgs(config_file=str(f)))
    f.write_text("{ mode: ")
    with pytest.raises(zio.ZenohConfigError, match=r"--config"):
        zio.make_config(zio.ZenohArgs(config_file=str(f)))


def test_argparse_rejects_bad_endpoint_naming_the_flag(capsys):
    parser = argparse.ArgumentParser()
    zio.add_zenoh_arguments(parser)
    with pytest.raises(SystemExit) as ei:
        parser.parse_args(["--connect", "tcp/127.0.0.1"])
    assert ei.value.code == 2
    err = capsys.readouterr().err
    assert "argument --connect/-e" in err and "'tcp/127.0.0.1'" in err and "<host>:<port>" in err
    help_text = parser.format_help()
    for flag in ("--mode", "--connect", "--listen", "--config"):
        assert flag in help_text


# --------------------------------------------------------------------------- ports, router


def test_free_tcp_port_is_bindable():
    port = zio.free_tcp_port()
    assert 1024 <= port <= 65535
    with socket.socket() as s:
        s.bind((zio.LOOPBACK, port))


def test_free_tcp_port_takes_its_range_in_turn_and_skips_a_bound_port(monkeypatch):
    # Eight ports, one of them bound here, between the workers' ranges (tests/conftest.py: up to 29999) and
    # the ephemeral ones (32768 on), where nothing of the suite's picks; eight of this process's own.
    lo = 30_000 + (os.getpid() % 340) * 8
    hi = lo + 7
    monkeypatch.setenv(zio_session.PORTS_ENV, f"{lo}-{hi}")
    monkeypatch.setattr(zio_session, "_range_next", {})
    with socket.socket() as held:
        held.bind((zio.LOOPBACK, lo + 3))
        held.listen()
        got = [zio.free_tcp_port() for _ in range(7)]
        again = zio.free_tcp_port()
    # Every free port of the range once before any twice, never the bound one, and then round again.
    assert sorted(got) == [p for p in range(lo, hi + 1) if p != lo + 3], got
    assert again == got[0]


@pytest.mark.parametrize("raw", ["10000", "a-b", "0-10", "20-10", "1-70000"])
def test_a_bad_port_range_gives_one_clear_error(monkeypatch, raw):
    monkeypatch.setenv(zio_session.PORTS_ENV, raw)
    with pytest.raises(zio.ZenohIOError, match=f"{zio_session.PORTS_ENV}="):
        zio.free_tcp_port()


def test_each_xdist_worker_picks_ports_of_its_own_below_the_ephemeral_range():
    # tests/conftest.py as pytest loaded it (--import-mode=importlib: not importable by name)
    worker_port_range = next(m.worker_port_range for m in list(sys.modules.values())
                             if getattr(m, "__file__", None) == str(Path(__file__).parents[1] / "conftest.py"))
    with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
        ephemeral_lo = int(f.read().split()[0])
    ranges = [worker_port_range(w) for w in (None, "gw0", "gw1", "gw2", "gw3")]
    spans = sorted(tuple(int(x) for x in r.split("-")) for r in ranges)
    assert all(lo <= hi < ephemeral_lo for lo, hi in spans), spans
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:])), spans   # disjoint
    assert worker_port_range("gw99") is None
    # The range this process got is the one for its worker.
    assert os.environ[zio_session.PORTS_ENV] == worker_port_range(os.environ.get("PYTEST_XDIST_WORKER"))


def test_open_router_retries_when_its_port_was_taken(monkeypatch):
    squatter = socket.socket()
    squatter.bind((zio.LOOPBACK, 0))
    squatter.listen()
    taken = squatter.getsockname()[1]
    real = zio_session._ephemeral_port
    ports = iter([taken])
    # open_router picks with the kernel (it binds at once), looked up in the module that defines it
    monkeypatch.setattr(zio_session, "_ephemeral_port", lambda host=zio.LOOPBACK: next(ports, None) or real(host))
    try:
        with zio.open_router() as r:
            assert r.port != taken
            assert r.endpoint == f"tcp/127.0.0.1:{r.port}"
        # An explicit port is tried once, with an error naming it.
        with pytest.raises(zio.ZenohIOError, match=f"127.0.0.1:{taken}.*in use"):
            zio.open_router(taken)
    finally:
        squatter.close()


def test_wait_for_router(router):
    t = time.monotonic()
    zio.wait_for_router(router.endpoint, timeout=10)
    assert time.monotonic() - t < 5
    nobody = f"tcp/127.0.0.1:{zio.free_tcp_port()}"
    t = time.monotonic()
    with pytest.raises(TimeoutError, match=nobody):
        zio.wait_for_router(nobody, timeout=0.3)
    assert time.monotonic() - t < 5


def test_client_without_router_fails_with_readable_error():
    nobody = f"tcp/127.0.0.1:{zio.free_tcp_port()}"
    node = zio.ZenohNode(zio.ZenohArgs(connect=[nobody], connect_timeout_ms=0))
    with pytest.raises(zio.ZenohIOError, match=f"client session.*{nobody}"):
        node.start()
    node.close()  # harmless on a node that never opened


def test_router_cli_serves_until_signal():
    for _ in range(3):  # the port may be taken between free_tcp_port() and the child's bind
        ep = f"tcp/127.0.0.1:{zio.free_tcp_port()}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "supcov.zenoh_io", "--listen", ep],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            zio.wait_for_router(ep, timeout=SPAWN_TIMEOUT)
        except TimeoutError:
            _reap(proc)
            continue
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=SPAWN_TIMEOUT)
        assert proc.returncode == 0, err
        assert "zenoh router" in out and ep in out
        return
    pytest.fail("router CLI never came up")


# --------------------------------------------------------------------------- messaging


def test_two_clients_exchange_in_order_through_router(router):
    """N messages each way, two interleaved publishers: all delivered, order kept per publisher."""
    n = 2000
    base = _key("order")

    async def run():
        async with zio.ZenohNode(router.client_args()) as a, zio.ZenohNode(router.client_args()) as b:
            to_b, to_a = zio.Inbox(), zio.Inbox()
            b.subscribe(f"{base}/a/*", to_b.on_sample)
            a.subscribe(f"{base}/b", to_a.on_sample)
            pubs = [a.publisher(f"{base}/a/1"), a.publisher(f"{base}/a/2")]
            back = b.publisher(f"{base}/b")
            for p in (*pubs, back):
                assert await p.wait_matched(10), p.key
            for i in range(n):
                for p in pubs:
                    p.put(i.to_bytes(4, "little"))
                back.put(i.to_bytes(4, "little"))

            async def collect(inbox, want):
                got: list[zio.Message] = []
                while len(got) < want:
                    assert await inbox.wait(10), f"stalled after {len(got)} of {want}"
                    got += inbox.drain()
                return got

            got_b, got_a = await asyncio.gather(collect(to_b, 2 * n), collect(to_a, n))
            assert len(got_b) == 2 * n and len(got_a) == n
            for key in (f"{base}/a/1", f"{base}/a/2"):
                seq = [int.from_bytes(m.payload, "little") for m in got_b if m.key == key]
                assert seq == list(range(n)), key
            assert [int.from_bytes(m.payload, "little") for m in got_a] == list(range(n))
            times = [m.t for m in got_b]
            assert times == sorted(times)  # arrival stamps are monotonic
            assert to_b.stats() == {"received": 2 * n, "dropped_messages": 0, "callback_errors": 0, "queued": 0}
            assert pubs[0].sent == n

    asyncio.run(run())


def _threads() -> int:
    """Threads of this process that Zenoh's runtime did not make (its pools are named rx-0, tx-0, app-0, ...):
    the interpreter's, and an indirect callback's thread each (named after the process, ``python``)."""
    n = 0
    for t in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{t}/comm") as fh:
                n += fh.read().strip().startswith("python")
        except OSError:  # a thread that ended meanwhile
            pass
    return n


@pytest.mark.timeout(60)
def test_samples_of_many_keys_arrive_in_put_order_without_a_thread_per_subscription(router):
    """One sender puts round-robin on 16 keys; the receiver's inbox sees exactly the put order.

    The nodes' callbacks are direct: they run on the link's receiving thread, so samples of
    different keys keep the order they came in (a tick's guidance before its patch), and 16
    subscriptions add no thread (zenoh-python's default gave each callback a thread of its own,
    which reordered a burst across keys and cost a thread hand-over per sample).
    """
    keys, rounds = [_key(f"many/{i}") for i in range(16)], 100

    async def run():
        # direct=True: this test process hosts the router, where nodes default to indirect callbacks.
        async with zio.ZenohNode(router.client_args()) as a, \
                zio.ZenohNode(router.client_args(), direct=True) as b:
            inbox = zio.Inbox()
            pubs = [a.publisher(k) for k in keys]
            before = _threads()
            for k in keys:
                b.subscribe(k, inbox.on_sample)
            for p in pubs:
                assert await p.wait_matched(10), p.key
            got, sent = await _burst(pubs, inbox, rounds)
            # Threads are read while every subscription has delivered (an indirect callback's
            # thread would be alive now).
            grew = _threads() - before
            assert got == sent
            assert grew < len(keys) // 2, f"{grew} threads more for {len(keys)} subscriptions"

    asyncio.run(run())


async def _burst(pubs, inbox, rounds: int) -> tuple[list, list]:
    """Put ``rounds`` rounds of one sample per publisher, in publisher order; (key, payload) as received and
    as sent."""
    sent = []
    for r in range(rounds):
        for i, p in enumerate(pubs):
            p.put(bytes([i, r]))
            sent.append((p.key, bytes([i, r])))
    got: list[zio.Message] = []
    while len(got) < len(sent):
        assert await inbox.wait(10), f"stalled after {len(got)} samples"
        got += inbox.drain()
    return [(m.key, m.payload) for m in got], sent


@pytest.mark.timeout(60)
def test_nodes_call_back_directly_unless_their_process_hosts_a_router(router):
    """Zenoh's receiving threads serve every session of a process: beside a router, no direct callbacks."""
    assert zio.ZenohNode(router.client_args()).direct is False   # this process opened `router`
    assert zio.ZenohNode(router.client_args(), direct=True).direct is True
    probe = ("from supcov.zenoh_io import ZenohArgs, ZenohNode\n"
             "print(ZenohNode(ZenohArgs(mode='client', connect=['tcp/127.0.0.1:9'])).direct,\n"
             "      ZenohNode(ZenohArgs(mode='router', listen=['tcp/127.0.0.1:9'])).direct,\n"
             "      ZenohNode(ZenohArgs(mode='client', connect=['tcp/127.0.0.1:9'])).direct)\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split() == ["True", "False", "False"]  # a node process; then one that hosts a router


@pytest.mark.timeout(60)
def test_one_wildcard_subscription_on_its_own_thread_keeps_the_order_across_keys(router):
    """The plain recorder's subscription (direct=False, one wildcard): a burst on 16 keys in put order."""
    base, rounds = _key("wild"), 100

    async def run():
        async with zio.ZenohNode(router.client_args()) as a, zio.ZenohNode(router.client_args()) as b:
            inbox = zio.Inbox()
            b.subscribe(f"{base}/**", inbox.on_sample, direct=False)
            pubs = [a.publisher(f"{base}/{i}") for i in range(16)]
            for p in pubs:
                assert await p.wait_matched(10), p.key
            got, sent = await _burst(pubs, inbox, rounds)
            assert got == sent

    asyncio.run(run())


def test_bounded_inbox_keeps_newest_and_counts_drops(router):
    n, cap = 500, 10
    key = _key("bounded")

    async def run():
        async with zio.ZenohNode(router.client_args()) as a, zio.ZenohNode(router.client_args()) as b:
            inbox = zio.Inbox(maxlen=cap)
            b.subscribe(key, inbox.on_sample)
            pub = a.publisher(key)
            assert await pub.wait_matched(10)
            for i in range(n):
                pub.put(i.to_bytes(4, "little"))
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 10
            while inbox.received < n:  # nobody drains: the queue stays at cap
                assert loop.time() < deadline, inbox.stats()
                await asyncio.sleep(0.01)
            kept = [int.from_bytes(m.payload, "little") for m in inbox.drain()]
            assert kept == list(range(n - cap, n))
            assert inbox.stats()["dropped_messages"] == n - cap

    asyncio.run(run())


def test_bridge_from_many_threads_loses_no_wakeup():
    threads_n, per_thread = 4, 20000

    async def run():
        bridge: zio.Bridge[tuple[int, int]] = zio.Bridge()
        await bridge.wait(0)  # bind the loop before producers start

        def produce(tid):
            for i in range(per_thread):
                bridge.push((tid, i))

        threads = [threading.Thread(target=produce, args=(t,)) for t in range(threads_n)]
        for t in threads:
            t.start()
        got = []
        while len(got) < threads_n * per_thread:
            assert await bridge.wait(10), f"lost wake-up after {len(got)} items"
            got += bridge.drain()
        for t in threads:
            t.join(10)
        for tid in range(threads_n):
            assert [i for t, i in got if t == tid] == list(range(per_thread))
        assert bridge.errors == 0 and bridge.dropped == 0

    asyncio.run(run())


async def _turns(n: int = 5) -> None:
    """Let the loop run n iterations: a wake-up handed over with call_soon_threadsafe has run by then."""
    for _ in range(n):
        await asyncio.sleep(0)


def _from_thread(fn) -> None:
    t = threading.Thread(target=fn)
    t.start()
    t.join(10)


@pytest.mark.timeout(30)
def test_bridge_wakes_a_consumer_only_once_wake_at_waking_items_are_queued():
    async def run():
        b: zio.Bridge[int] = zio.Bridge()
        b.wake_at = 3
        waiter = asyncio.ensure_future(b.wait(timeout=20))
        await _turns()
        _from_thread(lambda: [b.push(i) for i in range(2)])
        _from_thread(lambda: b.push(99, wakes=False))  # queued, but it never wakes anyone
        await _turns()
        assert not waiter.done(), "woken before the third waking item"
        _from_thread(lambda: b.push(2))
        assert await asyncio.wait_for(waiter, 10) is True
        assert b.drain() == [0, 1, 99, 2]  # arrival order, the quiet item in its place
        # A wait that times out with only non-waking items queued still says something is there.
        b.push(7, wakes=False)
        assert await b.wait(timeout=0.05) is True and b.drain() == [7]
        assert await b.wait(timeout=0.01) is False
        # The count starts afresh after a drain: 3 more waking items are needed again.
        b.push(5)
        assert await b.wait(timeout=0.01) is True  # nothing waited meanwhile: the timeout found one queued
        assert not b._enough()

    asyncio.run(run())


@pytest.mark.timeout(30)
def test_inbox_quiet_keys_are_handed_over_with_the_next_waking_sample():
    async def run():
        inbox = zio.Inbox()
        inbox.set_quiet(frozenset({"clock"}))
        waiter = asyncio.ensure_future(inbox.wait(timeout=20))
        await _turns()
        _from_thread(lambda: inbox.on_sample("clock", b"1"))
        await _turns()
        assert not waiter.done(), "a quiet key woke the consumer"
        _from_thread(lambda: inbox.on_sample("state", b"2"))
        assert await asyncio.wait_for(waiter, 10) is True
        assert [(m.key, m.payload) for m in inbox.drain()] == [("clock", b"1"), ("state", b"2")]
        # A sample that came quiet and whose key is then made loud wakes the next wait at once.
        inbox.set_quiet(frozenset({"clock", "guidance"}))
        inbox.on_sample("guidance", b"3")
        inbox.set_quiet(frozenset({"clock"}))
        assert await asyncio.wait_for(inbox.wait(timeout=20), 10) is True   # not after its 20 s timeout
        assert [m.payload for m in inbox.drain()] == [b"3"]

    asyncio.run(run())


def test_bridge_get_and_timeout():
    async def run():
        b: zio.Bridge[int] = zio.Bridge(maxlen=2)
        assert await b.wait(0.01) is False
        with pytest.raises(TimeoutError):
            await b.get(timeout=0.01)
        producer = threading.Thread(target=lambda: [b.push(i) for i in range(3)])
        producer.start()
        assert await b.get(timeout=10) in (0, 1)  # 0 unless it was already dropped
        producer.join(10)
        assert b.received == 3 and b.dropped + len(b) == 2

    asyncio.run(run())
    with pytest.raises(ValueError):
        zio.Bridge(maxlen=0)


def test_callback_exceptions_are_counted_not_raised(router):
    key = _key("boom")

    async def run():
        async with zio.ZenohNode(router.client_args()) as a, zio.ZenohNode(router.client_args()) as b:
            inbox = zio.Inbox()

            def bad(k, p):
                raise ValueError("bad callback")

            b.subscribe(key, bad)
            b.subscribe(key, inbox.on_sample)
            pub = a.publisher(key)
            assert await pub.wait_matched(10)
            for i in range(5):
                pub.put(b"x")
            got = []
            while len(got) < 5:
                assert await inbox.wait(10)
                got += inbox.drain()
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 10
            while b.callback_errors < 5:  # the two subscribers run on different threads
                assert loop.time() < deadline, b.callback_errors
                await asyncio.sleep(0.01)
            assert b.callback_errors == 5

    asyncio.run(run())


def test_close_is_idempotent_and_put_after_close_is_clear(router):
    node = zio.ZenohNode(router.client_args()).start()
    pub = node.publisher(_key("closed"))
    node.subscribe(_key("closed"), lambda k, p: None)
    node.declare_token(_key("alive"))
    node.close()
    node.close()
    assert not node.is_open
    with pytest.raises(zio.ZenohIOError):
        pub.put(b"x")
    with pytest.raises(zio.ZenohIOError, match="not open"):
        node.subscribe("a", lambda k, p: None)


def test_publisher_options_validated(router):
    with zio.ZenohNode(router.client_args()) as node:
        node.publisher(_key("drop"), congestion="drop", priority="data_high", express=True).put(b"x")
        node.put(_key("oneoff"), b"x")
        with pytest.raises(ValueError, match="congestion"):
            node.publisher("a/b", congestion="wait")  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="priority"):
            node.publisher("a/b", priority="urgent")


# --------------------------------------------------------------------------- liveliness


def test_liveliness_history_and_undeclare(router):
    key = _key("alive/holder")

    async def run():
        async with zio.ZenohNode(router.client_args()) as holder, zio.ZenohNode(router.client_args()) as watcher:
            token = holder.declare_token(key)
            alive = zio.LivelinessInbox()
            # declared after the token: history=True reports it anyway
            watcher.watch_liveliness(key.rsplit("/", 1)[0] + "/**", alive.on_appeared, alive.on_gone)
            await _next_event(alive, key, True, 10)
            token.undeclare()
            await _next_event(alive, key, False, 10)

    asyncio.run(run())


def test_sigkilled_token_holder_is_seen_gone_within_1s(router):
    key = _key("alive/child")

    async def run():
        async with zio.ZenohNode(router.client_args()) as watcher:
            alive = zio.LivelinessInbox()
            watcher.watch_liveliness(key, alive.on_appeared, alive.on_gone)
            proc = _spawn("hold", router.endpoint, key)
            try:
                await _next_event(alive, key, True, SPAWN_TIMEOUT)
                os.kill(proc.pid, signal.SIGKILL)
                # Read after the kill: a test thread descheduled between the two lines would otherwise
                # add its own stall to the time the watcher took.
                t_kill = time.monotonic()
                gone = await _next_event(alive, key, False, 5)
                assert gone.t - t_kill < 1.0
            finally:
                _reap(proc)

    asyncio.run(run())


def test_frozen_token_holder_is_seen_gone_after_its_short_lease(router):
    """SIGSTOP: no TCP reset, so only the lease the holder announced (1 s) can expire."""
    key = _key("alive/frozen")

    async def run():
        async with zio.ZenohNode(router.client_args()) as watcher:
            alive = zio.LivelinessInbox()
            watcher.watch_liveliness(key, alive.on_appeared, alive.on_gone)
            proc = _spawn("hold", router.endpoint, key)
            try:
                await _next_event(alive, key, True, SPAWN_TIMEOUT)
                # The stop happened between these two readings: the lower bound is judged from the first,
                # the upper from the second, so a stall of this thread around the kill moves neither.
                before = time.monotonic()
                os.kill(proc.pid, signal.SIGSTOP)
                after = time.monotonic()
                gone = await _next_event(alive, key, False, 8)
                assert gone.t - before > 0.5 and gone.t - after < 4.0, (gone.t - before, gone.t - after)  # default lease: 10 s
            finally:
                _reap(proc)  # SIGKILL works on a stopped process

    asyncio.run(run())


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_stops_node_cleanly_and_token_goes(router, sig):
    key = _key("alive/graceful")

    async def run():
        async with zio.ZenohNode(router.client_args()) as watcher:
            alive = zio.LivelinessInbox()
            watcher.watch_liveliness(key, alive.on_appeared, alive.on_gone)
            proc = _spawn("hold", router.endpoint, key)
            try:
                await _next_event(alive, key, True, SPAWN_TIMEOUT)
                proc.send_signal(sig)
                await _next_event(alive, key, False, 10)
                out, err = await asyncio.to_thread(proc.communicate, timeout=SPAWN_TIMEOUT)
                assert proc.returncode == 0, err
                assert out.split() == ["ready", "closed"]
            finally:
                _reap(proc)

    asyncio.run(run())


# --------------------------------------------------------------------------- exit


@pytest.mark.parametrize("mode, rc", [("return", 0), ("sync", 0), ("raise", 1)])
def test_process_with_open_subscribers_exits_after_main(router, mode, rc):
    """A raw session with a callback subscriber would keep the interpreter alive forever."""
    proc = _spawn(mode, router.endpoint, _key("exit"))
    try:
        out, err = proc.communicate(timeout=SPAWN_TIMEOUT)
    except subprocess.TimeoutExpired:
        _reap(proc)
        pytest.fail(f"child ({mode}) did not exit: the session was left open")
    assert proc.returncode == rc, err
    assert out.split()[0] == "ready"
    if rc == 0:
        assert out.split() == ["ready", "closed"]
    else:
        assert "deliberate failure" in err


def test_install_stop_signals_sets_event_in_process():
    async def run():
        stop = asyncio.Event()
        # SIGUSR1 keeps the test away from pytest's own SIGINT/SIGTERM handling.
        sigs = zio.install_stop_signals(asyncio.get_running_loop(), stop, (signal.SIGUSR1,))
        try:
            os.kill(os.getpid(), signal.SIGUSR1)
            async with asyncio.timeout(10):
                await stop.wait()
            assert sigs.signum == signal.SIGUSR1
        finally:
            sigs.remove()

    asyncio.run(run())


def _lines(proc: subprocess.Popen):
    """The child's stdout lines, on a queue filled by a reader thread (so every read has a timeout)."""
    import queue

    q: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [q.put(line) for line in proc.stdout], daemon=True).start()
    return q


@pytest.mark.timeout(120)
def test_a_report_at_the_stats_priority_overtakes_a_data_backlog_as_a_token_delete_does(router):
    """Why stats reports (heartbeats, final reports) travel at STATS_PRIORITY (supcov.node): Zenoh queues
    each priority apart and sends a token's DELETE ahead of all data, so on a link backlogged with data a
    final report at the default priority reaches its receiver long after the DELETE it preceded (seen at a
    starved supervisor, docs/performance.md). The receiver is stopped while data piles up for it at the
    router; then a token goes, a report at the stats priority is put, the receiver resumes: both arrive
    ahead of data put before them, and a data-priority sample put last still arrives last."""
    from supcov.node import STATS_PRIORITY

    key = _key("prio")
    proc = _spawn("order", router.endpoint, key)
    out = _lines(proc)
    try:
        assert out.get(timeout=SPAWN_TIMEOUT).strip() == "ready"

        async def run():
            async with zio.ZenohNode(router.client_args()) as a:
                data = a.publisher(f"{key}/data", congestion="drop")
                hi = a.publisher(f"{key}/hi", priority=STATS_PRIORITY)
                end = a.publisher(f"{key}/end")
                for p in (data, hi, end):
                    assert await p.wait_matched(SPAWN_TIMEOUT), p.key
                tok = a.declare_token(f"{key}/tok")
                os.kill(proc.pid, signal.SIGSTOP)
                try:
                    filler = bytes(4096)
                    for i in range(6000):   # 24 MB: far more than the socket buffers and the router's queue
                        data.put(i.to_bytes(4, "little") + filler)
                    tok.undeclare()
                    hi.put(b"hi")
                finally:
                    os.kill(proc.pid, signal.SIGCONT)
                end.put(b"end")
                return json.loads(await asyncio.to_thread(out.get, True, SPAWN_TIMEOUT))

        order = asyncio.run(run())
    finally:
        _reap(proc)
    assert "hi" in order and "gone" in order and order[-1] == "end", order[-5:]
    seqs = [int(w[5:]) for w in order if w.startswith("data:")]
    assert seqs == sorted(seqs) and seqs, "data at one priority keeps its order"
    for what in ("gone", "hi"):
        behind = sum(1 for w in order[order.index(what):] if w.startswith("data:"))
        assert behind > 0, f"{what!r} did not overtake any of the data put before it ({len(seqs)} data arrived)"
