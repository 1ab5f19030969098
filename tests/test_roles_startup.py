"""Roles start in any order and every expected failure is one line: `supcov router` and its options,
roles waiting for their router (bounded by --startup-timeout), unwritable outputs, bad config files.

Everything runs on 127.0.0.1 with ports from free_tcp_port; waits are bounded waits on a process's
output or exit.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from supcov.node import EXIT_NO_ROUTER
from supcov.zenoh_io import free_tcp_port, open_router, wait_for_router

sys.path.insert(0, str(Path(__file__).resolve().parent / "supcov" / "app"))
from test_launch import assert_bit_for_bit  # noqa: E402  (the one bit-for-bit check of a lockstep recording)

CLI = [sys.executable, "-m", "supcov.app.cli"]
# Bound on one CLI start (Python, imports, a Zenoh session): a second on a quiet machine, over 30 s beside
# 20–30 busy processes (seen). Where a test shows that a process did *not* wait for something, that
# something is made far longer than this bound, so the bound itself is the check.
START_S = 90
TINY = Path(__file__).resolve().parent / "data" / "tiny.toml"


def spawn(*args: str, log: Path | None = None) -> subprocess.Popen:
    out = open(log, "wb") if log else subprocess.PIPE
    try:
        return subprocess.Popen([*CLI, *args], stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT if log else subprocess.PIPE)
    finally:
        if log:
            out.close()


def run(*args: str, timeout: float) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    res = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
    return res, time.monotonic() - t0


def wait_text(read, text: str, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in read():
            return
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} from {what} within {timeout} s:\n{read()[-2000:]}")


def lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


# --------------------------------------------------------------------------- supcov router

@pytest.mark.timeout(START_S + 30)
def test_router_help_names_its_zenoh_options():
    res, _ = run("router", "--help", timeout=START_S)
    assert res.returncode == 0, res.stderr
    for opt in ("--listen", "--connect", "--config", "--mode", "--lease-ms"):
        assert opt in res.stdout


@pytest.mark.timeout(2 * START_S + 30)
@pytest.mark.parametrize("how", ["listen", "config"])
def test_router_listens_where_told_and_stops_on_sigint(tmp_path, how):
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    if how == "listen":
        args = ["--listen", ep]
    else:
        conf = tmp_path / "router.json5"
        conf.write_text('{ mode: "router", listen: { endpoints: ["%s"] }, '
                        'scouting: { multicast: { enabled: false } } }' % ep)
        args = ["--config", str(conf)]
    proc = spawn("router", *args)
    try:
        wait_for_router(ep, timeout=START_S)  # a real Zenoh handshake with it
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=START_S)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert f"listening on {ep}" in out.decode()


@pytest.mark.timeout(3 * START_S + 30)
def test_router_failures_are_one_line(tmp_path):
    res, _ = run("router", "--config", str(tmp_path / "missing.json5"), timeout=START_S)
    assert res.returncode == 2 and len(lines(res.stderr)) == 1 and "missing.json5" in res.stderr, res.stderr
    with open_router() as taken:
        res, _ = run("router", "--listen", taken.endpoint, timeout=START_S)
    assert res.returncode == 1, res.stderr
    assert len(lines(res.stderr)) == 1 and "Address already in use" in res.stderr, res.stderr
    res, _ = run("router", "--listen", "tcp/127.0.0.1", timeout=START_S)
    assert res.returncode == 2 and "--listen" in res.stderr and "Traceback" not in res.stderr


# --------------------------------------------------------------------------- waiting for the router

@pytest.mark.timeout(START_S + 30)
def test_a_role_without_router_waits_then_fails_in_one_line():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    res, took = run("agent", str(TINY), "--team", "t0", "--agent", "0", "--connect", ep, "--startup-timeout", "2",
                    timeout=START_S)
    assert res.returncode == EXIT_NO_ROUTER, res.stderr
    err = lines(res.stderr)
    assert len(err) == 2, res.stderr  # one line while waiting, one at the end, no traceback
    assert "waiting for the zenoh router at " + ep in err[0]
    assert "no zenoh router answered at " + ep in err[1] and "--startup-timeout" in err[1]
    assert took >= 2.0, took


@pytest.mark.timeout(2 * START_S + 30)
def test_a_role_stopped_while_waiting_for_its_router_exits_at_once():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = spawn("world", str(TINY), "--connect", ep, "--startup-timeout", "600")
    try:
        buf = []

        def read() -> str:  # the waiting line is the first line of stderr
            if not buf:
                buf.append(proc.stderr.readline().decode())
            return buf[0]

        wait_text(read, "waiting for the zenoh router", START_S, "the world")
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=START_S)  # not the 600 s of its --startup-timeout
    finally:
        proc.kill()
        proc.communicate()
    assert proc.returncode == 0


@pytest.mark.timeout(START_S + 30)
def test_an_agent_that_never_hears_from_the_world_gives_up_in_one_line():
    with open_router() as router:
        res, _ = run("agent", str(TINY), "--team", "t0", "--agent", "0", "--connect", router.endpoint,
                     "--startup-timeout", "1", timeout=START_S)
    assert res.returncode == 3, res.stderr
    err = lines(res.stderr)
    assert len(err) == 1 and "no clock or state from the world" in err[0], res.stderr


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_roles_started_before_their_router_join_the_run_and_equal_the_engine(tmp_path):
    scenario = tmp_path / "short.toml"
    scenario.write_text(TINY.read_text().replace("t_max = 600.0", "t_max = 3.0"))
    port = free_tcp_port()
    common = [str(scenario), "--run-id", "late-router", "--connect", f"tcp/127.0.0.1:{port}",
              "--startup-timeout", "90", "--expect-recorder"]
    roles = {"world": ["world"], "recorder": ["record", "--output", str(tmp_path / "run.mcap")],
             "supervisor": ["supervisor", "--team", "t0"],
             **{f"agent{i}": ["agent", "--team", "t0", "--agent", str(i)] for i in range(3)}}
    procs = {name: spawn(argv[0], *common, *argv[1:], log=tmp_path / f"{name}.log") for name, argv in roles.items()}
    router = None
    try:
        for name in procs:  # every role is up and waiting for the router before there is one
            wait_text(lambda: (tmp_path / f"{name}.log").read_text(), "waiting for the zenoh router", 60, name)
        router = spawn("router", "--listen", f"tcp/127.0.0.1:{port}", log=tmp_path / "router.log")
        codes = {name: p.wait(timeout=120) for name, p in procs.items()}
    finally:
        for p in [*procs.values(), *([router] if router else [])]:
            p.send_signal(signal.SIGINT)
        for p in [*procs.values(), *([router] if router else [])]:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    logs = {name: (tmp_path / f"{name}.log").read_text() for name in procs}
    assert codes == {name: 0 for name in procs}, logs
    assert not any("Traceback" in t for t in logs.values()), logs
    assert_bit_for_bit(tmp_path / "run.mcap")


# --------------------------------------------------------------------------- other expected failures

@pytest.mark.timeout(START_S + 30)
@pytest.mark.parametrize("out", ["/proc/x.mcap", "{tmp}", "{tmp}/no/such/folder/run.mcap"])
def test_an_unwritable_recording_is_one_line_before_any_wait(tmp_path, out):
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"  # nobody there: the check must come first
    res, _ = run("record", str(TINY), "--connect", ep, "--startup-timeout", "600",   # not waited for:
                 "--output", out.format(tmp=tmp_path), timeout=START_S)
    assert res.returncode == 2, res.stderr
    assert len(lines(res.stderr)) == 1 and "cannot write" in res.stderr, res.stderr
    assert list(tmp_path.iterdir()) == []  # and left nothing behind


@pytest.mark.timeout(2 * START_S + 30)
def test_a_bad_zenoh_config_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    for conf in (tmp_path / "missing.json5", bad):
        res, _ = run("agent", str(TINY), "--team", "t0", "--agent", "0", "--config", str(conf), timeout=START_S)
        assert res.returncode == 2, res.stderr
        # One message naming the file (a syntax error goes on with Zenoh's caret under the spot).
        assert res.stderr.startswith(f"supcov agent: --config '{conf}'"), res.stderr
        assert "Traceback" not in res.stderr


@pytest.mark.timeout(START_S + 30)
def test_an_unwritable_benchmark_output_is_one_line_before_the_benchmark():
    res, _ = run("bench", "coverage", "--scenarios", "default", "--seeds", "0", "--output", "/proc/x/bench.json",
                 timeout=START_S)
    assert res.returncode == 2 and len(lines(res.stderr)) == 1 and "cannot write /proc/x/bench.json" in res.stderr
    assert res.stdout == ""  # nothing was benchmarked (a benchmark prints its table)
