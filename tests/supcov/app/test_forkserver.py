"""The launcher's fork server: one thread when it forks, real role processes, exits reported, no orphans."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from supcov.app.bench_distributed import _role_of
from supcov.app.forkserver import ForkServer
from supcov.zenoh_io import free_tcp_port, open_router

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_launch import TINY, process_gone  # noqa: E402

READY_S = 90.0   # the server's imports: under a second quiet, far more beside other users' runs


async def _until(cond, timeout: float, what: str, step: float = 0.05) -> None:
    """Bounded wait for an observable condition of another process (polls /proc; orders nothing)."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        await asyncio.sleep(step)


def _text(path: Path) -> str:
    """A child's log so far: the child opens it itself after the fork, so it may not exist yet."""
    try:
        return path.read_text()
    except FileNotFoundError:
        return ""


def _comm(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/comm") as fh:
            return fh.read().strip()
    except OSError:
        return ""


@pytest.mark.timeout(READY_S + 120)
def test_the_server_forks_with_one_thread_and_reports_each_childs_own_exit_status(tmp_path):
    async def main():
        server = await ForkServer.start(tmp_path / "server.log", dict(os.environ))
        try:
            assert await server.ready(READY_S), (server.threads, (tmp_path / "server.log").read_text())
            # Every preload imported (numpy, zenoh, msgpack, the roles) and still no thread but the main one:
            # no Zenoh runtime, no OpenBLAS pool, nothing a fork would copy half-way.
            assert server.threads == 1
            helped = await server.spawn(["agent", "--help"], tmp_path / "help.log", "wb", 0)
            bad = await server.spawn(["world", str(tmp_path / "missing.toml")], tmp_path / "bad.log", "wb", 0)
            assert helped is not None and bad is not None and helped.pid != bad.pid != server.pid
            assert await asyncio.wait_for(helped.wait(), 60) == 0
            assert await asyncio.wait_for(bad.wait(), 60) == 2        # bad input: status 2, as a fresh process
            assert (tmp_path / "help.log").read_text().startswith("usage: supcov agent")
            err = (tmp_path / "bad.log").read_text().strip().splitlines()
            assert len(err) == 1 and "missing.toml" in err[0], err   # one line, no traceback
            # A process waiting for a router that is not there, stopped by a signal: the signal's status.
            ep = f"tcp/127.0.0.1:{free_tcp_port()}"
            waiting = await server.spawn(["world", TINY, "--connect", ep, "--startup-timeout", "600"],
                                         tmp_path / "wait.log", "wb", 0)
            await _until(lambda: "waiting for the zenoh router" in _text(tmp_path / "wait.log"), 60,
                         "the world's waiting line")
            assert _comm(waiting.pid) == "supcov-world" and _role_of(waiting.pid) == "world"
            assert _role_of(server.pid) == "forkserver"
            assert os.getpgid(waiting.pid) == waiting.pid    # pgid 0: a group of its own, which it leads
            waiting.send_signal(signal.SIGKILL)
            assert await asyncio.wait_for(waiting.wait(), 60) == -signal.SIGKILL
        finally:
            await server.close()
        assert server.proc.returncode == 0

    asyncio.run(main())


@pytest.mark.timeout(READY_S + 120)
def test_a_forked_role_stops_by_itself_when_the_server_and_so_the_launcher_are_gone(tmp_path):
    async def main():
        with open_router() as router:
            server = await ForkServer.start(tmp_path / "server.log", dict(os.environ))
            try:
                assert await server.ready(READY_S)
                # An agent connected to a router, waiting for a world that never comes; told to stop when the
                # server is not its parent any more (what the launcher passes a forked child).
                agent = await server.spawn(["agent", TINY, "--team", "t0", "--agent", "0", "--connect",
                                            router.endpoint, "--startup-timeout", "600",
                                            "--parent-pid", str(server.pid)], tmp_path / "agent.log", "wb", 0)
                await _until(lambda: _comm(agent.pid) == "supcov-agent", 60, "the agent's name")
                pid = agent.pid
            finally:
                # As when the launcher dies: the server's stdin ends and it exits; nobody signals the agent.
                await server.close()
            await _until(lambda: process_gone(pid), 90, "the orphaned agent to stop")
            assert "is gone: stopping" in (tmp_path / "agent.log").read_text()

    asyncio.run(main())


def test_a_preloaded_scenario_is_parsed_once_and_only_for_the_same_text(tmp_path):
    from supcov import scenario as scn
    from supcov.scenario import loading

    path = tmp_path / "s.toml"
    path.write_text(Path(TINY).read_text())
    fresh = scn.load_scenario(str(path))
    assert scn.load_scenario(str(path)) is not fresh and not loading._PRELOADED   # no cache unless preloaded
    try:
        kept = scn.preload_scenario(str(path))
        assert kept == fresh and scn.load_scenario(str(path)) is kept
        path.write_text(Path(TINY).read_text() + "\n# changed\n")   # another text: parsed anew
        again = scn.load_scenario(str(path))
        assert again is not kept and again.source.endswith("# changed\n")
    finally:
        loading._PRELOADED.clear()
