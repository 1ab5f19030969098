"""``supcov run``: the whole system as separate processes on this machine (architecture §6).

The launcher opens a Zenoh router on a free loopback port inside its own process,
then starts the recorder, one supervisor per team, one process per agent and the
world, all as clients of that router, in one process group of their own.  It
shows progress from the supervisors' status, and stops everything

* on completion (the world's last clock): children exit by themselves;
* on Ctrl-C / SIGTERM: SIGINT to every child, then SIGTERM after 5 s, SIGKILL after 5 s more;
* when a required child (router, world, supervisor, recorder) dies and may not be
  restarted (``--no-restart``, or its restarts used up): it says which and why, shows the
  end of its log, stops the rest and exits non-zero.

With ``--restart`` a dead child is started again with its own arguments
after a short backoff, at most ``--max-restarts`` times; it resumes from its checkpoint
in ``<run folder>/state/`` and every restart is listed in ``summary.json`` and
``run.json``.  An agent that dies for good is not fatal: the run goes on without it and
the summary names it.  Afterwards the recording is read back for ``summary.json``
and the figures, as ``supcov sim`` writes them.
"""

from __future__ import annotations

import asyncio
import json
import os
import secrets
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from supcov.analysis.recording import load_recording
from supcov.analysis.summary import summary_table
from supcov.app.forkserver import ForkServer
from supcov.app.progress import Progress
from supcov.app.rundir import make_run_dir, write_summary
from supcov.keys import Keys
from supcov.node import NODE_LEASE_MS, Alive, agent_name, stats_key_of, supervisor_name
from supcov.plausible import Clockwatch, tick_rate
from supcov.scenario import resolve_run
from supcov.security.acl import access_control, run_plan
from supcov.security.certs import identity, identity_of_node, run_identities, write_certs
from supcov.security.keyfds import KeyFds
from supcov.wire import WireContext, WireError, decode_sample
from supcov.zenoh_io import Inbox, ZenohArgs, ZenohNode, install_stop_signals, make_config, open_router

SILENT_AFTER = 2.5     # s without a stats report (sent every second) that the stall report flags
GRACE = 5.0            # s between SIGINT, SIGTERM and SIGKILL
COMPLETION_WAIT = 20.0  # s for children to exit by themselves after the run is over
# A token's disappearance is reported up to ~0.3 s after the fact (GONE_GRACE), and under load later:
# one reported within this long of a restart is the previous process's, not the new one's.
REINCARNATION_GRACE = 10.0  # s
# `supcov run` forks the processes of a plain (not --secure) run from a pre-imported server
# (supcov.app.forkserver) unless this environment variable is "0".
FORK_SERVER_ENV = "SUPCOV_FORK_SERVER"
FORK_SERVER_WAIT = 60.0  # s for the fork server's imports, after which processes start the ordinary way
BACKOFF = (0.5, 5.0)   # s before the n-th restart of a process: 0.5 · 2^(n−1), at most 5


def restart_delay(n: int) -> float:
    """Seconds to wait before the ``n``-th restart (n ≥ 1) of one process: short, growing, bounded."""
    return min(BACKOFF[0] * 2 ** (n - 1), BACKOFF[1])


@dataclass
class Child:
    name: str
    argv: list[str]
    required: bool
    log_path: Path
    proc: asyncio.subprocess.Process | None = None
    reported: bool = False
    restarts: int = 0
    restart_at: float | None = None   # monotonic time a pending restart is due
    started: float = 0.0              # monotonic time the current process was started
    fds: tuple[int, ...] = ()         # descriptors it inherits: its private key (supcov.security.keyfds)

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.returncode is None

    def describe_exit(self) -> str:
        rc = self.proc.returncode if self.proc else None
        if rc is None:
            return "still running"
        if rc < 0:
            try:
                return f"killed by {signal.Signals(-rc).name}"
            except ValueError:
                return f"killed by signal {-rc}"
        return f"exited with status {rc}"

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    | " + line for line in text[-lines:])


@dataclass
class LaunchResult:
    completed: bool = False
    interrupted: bool = False
    failed: list[str] = field(default_factory=list)
    lost: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    pgid: int | None = None
    restarts: list[dict] = field(default_factory=list)


def _public(restarts: list[dict]) -> list[dict]:
    """The restarts as summary.json and run.json list them (without the launcher's own bookkeeping)."""
    return [{k: v for k, v in r.items() if k != "started"} for r in restarts]


def build_children(scenario_path: Path, run_dir: Path, *, run_id: str, endpoint: str, mode: str, speed: float,
                   seed: int, strategy: str, planner: str | None, sc, certs: Path | None = None,
                   lost_timeout: float = 30.0, view_port: int | None = None, restart: bool = False,
                   keys: KeyFds | None = None) -> list[Child]:
    # Starting a process costs ~0.6 s of CPU (~0.05 s forked): the wait for everyone grows with their number.
    startup = 60.0 + 2.0 * (sc.n_agents + len(sc.teams))
    common = [str(scenario_path), "--run-id", run_id, "--seed", str(seed), "--strategy", strategy,
              "--time-mode", mode, "--speed", repr(speed), "--connect", endpoint, "--expect-recorder",
              "--parent-pid", str(os.getpid()), "--startup-timeout", repr(startup),
              "--lost-timeout", repr(lost_timeout)]
    if planner:
        common += ["--planner", planner]
    if certs is not None:
        common += ["--certs", str(certs)]  # each child presents the certificate of its own role
    if restart:
        # Checkpoints to resume from; a killed process is waited for (lockstep) while it is restarted.
        common += ["--state-dir", str(run_dir / "state"), "--rejoin-grace", repr(lost_timeout)]
    logs = run_dir / "logs"
    logs.mkdir(exist_ok=True)
    cli = [sys.executable, "-m", "supcov.app.cli"]
    children = [Child("recorder", cli + ["record", *common, "--output", str(run_dir / "run.mcap")], True,
                      logs / "recorder.log")]
    for t in sc.teams:
        children.append(Child(supervisor_name(t.name), cli + ["supervisor", *common, "--team", t.name], True,
                              logs / f"supervisor-{t.name}.log"))
    if view_port is not None:
        # Optional (its death does not stop the run); before the world, to see the first ticks.  It serves
        # a few seconds after the last tick, so a client gets the final frame.
        children.append(Child("view", cli + ["view", *common, "--port", str(view_port), "--linger", "3"], False,
                              logs / "view.log"))
    for team, i in sc.agent_ids():
        children.append(Child(agent_name(team, i), cli + ["agent", *common, "--team", team, "--agent", str(i)],
                              False, logs / f"agent-{team}-{i}.log"))
    children.append(Child("world", cli + ["world", *common], True, logs / "world.log"))
    if keys is not None:
        # Each child reads its own key from the descriptor it inherits, never from the run folder.
        for c in children:
            name = _identity_of_child(c.name)
            c.argv += ["--key", keys.path(name)]
            c.fds = keys.pass_fds(name)
    return children


def _identity_of_child(child: str) -> str:
    """The certificate identity of a child named as the launcher names it (``agent/t0/1`` → ``agent-t0-1``)."""
    role, _, rest = child.partition("/")
    return identity_of_node(role, rest) if rest else identity(role)


async def _spawn(c: Child, pgid: int, argv: list[str] | None = None, mode: str = "wb",
                 server: ForkServer | None = None) -> None:
    argv = argv or c.argv
    c.proc = None
    # A child that inherits descriptors (its private key) is never forked: the server does not hold them.
    if server is not None and not c.fds and argv[1:3] == ["-m", "supcov.app.cli"]:
        # Forked from the pre-imported server; the server is its parent, so that is whose loss stops it.
        args = list(argv[3:])
        if "--parent-pid" in args:
            args[args.index("--parent-pid") + 1] = str(server.pid)
        c.proc = await server.spawn(args, c.log_path, mode, pgid)
    if c.proc is None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(c.log_path, mode) as fh:
            c.proc = await asyncio.create_subprocess_exec(*argv, stdin=asyncio.subprocess.DEVNULL, stdout=fh,
                                                          stderr=asyncio.subprocess.STDOUT, env=env,
                                                          process_group=pgid, pass_fds=c.fds)
    c.started = time.monotonic()


async def _start(children: list[Child], server: ForkServer | None = None) -> int:
    """Start every child in one new process group; returns its id."""
    if server is not None and children:
        # The first child founds the group; the others' requests then go to the fork server all at once
        # (it forks them in this order): on a loaded host a round trip per child cost 0.15 s (64 agents: 10 s).
        await _spawn(children[0], 0, server=server)
        pgid = children[0].proc.pid
        await asyncio.gather(*(_spawn(c, pgid, server=server) for c in children[1:]))
        return pgid
    pgid = 0
    for c in children:
        await _spawn(c, pgid, server=server)
        pgid = pgid or c.proc.pid
    return pgid


def _restart_argv(c: Child) -> list[str]:
    """A restarted child's arguments: its own, and for the recorder the next segment of the same recording."""
    return [*c.argv, "--continue"] if c.name == "recorder" else c.argv


async def stop_children(children: list[Child], grace: float = GRACE) -> None:
    """SIGINT → (grace) → SIGTERM → (grace) → SIGKILL, waiting for each stage."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        running = [c for c in children if c.running]
        if not running:
            return
        for c in running:
            try:
                c.proc.send_signal(sig)
            except ProcessLookupError:
                pass
        await _wait_exit(running, grace)


async def _wait_exit(children: list[Child], timeout: float) -> bool:
    waits = [asyncio.ensure_future(c.proc.wait()) for c in children if c.running]
    if not waits:
        return True
    done, pending = await asyncio.wait(waits, timeout=timeout)
    for p in pending:
        p.cancel()
    return not pending


def write_run_info(run_dir: Path, keys: Keys, endpoint: str, pgid: int, children: list[Child], **info) -> None:
    """run.json: where the run's processes and router are, for tools and for joining from elsewhere."""
    data = {"run_id": keys.run, "root": keys.root, "router": endpoint, "launcher_pid": os.getpid(),
            "process_group": pgid, "children": {c.name: c.proc.pid for c in children if c.proc}, **info}
    # Replaced atomically: it is rewritten on every restart while tools may be reading it.
    tmp = run_dir / "run.json.tmp"
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, run_dir / "run.json")


@dataclass
class Watch:
    """What the launcher knows of each process: its newest stats (tick, counters) and when it last spoke."""

    names: list[str]
    stats: dict[str, object] = field(default_factory=dict)
    heard: dict[str, float] = field(default_factory=dict)

    def waiting_report(self, k: int, now: float) -> str:
        """One line per process: its last tick and silence; those behind tick ``k`` are who the run waits for."""
        rows = []
        for n in self.names:
            st = self.stats.get(n)
            if st is None:
                rows.append(f"    {n}: never reported  <- silent")
                continue
            silent = now - self.heard[n]
            behind = "  <- behind" if st.k < k else "  <- silent" if silent > SILENT_AFTER else ""
            rows.append(f"    {n}: at tick {st.k} (t={st.t:.2f} s), last heard {silent:.1f} s ago{behind}")
        return "\n".join(rows)


def _world_waits(children: list[Child]) -> str:
    """The world's newest "waiting for: ..." log line, if any (it names the missing messages)."""
    world = next((c for c in children if c.name == "world"), None)
    if world is None:
        return ""
    try:
        lines = world.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return ""
    waits = [ln for ln in lines if "waiting for:" in ln]
    return f"\n  the world says: {waits[-1].split(': ', 1)[-1]}" if waits else ""


async def supervise(children: list[Child], keys: Keys, ctx: WireContext, endpoint: str, progress: Progress,
                    stop: asyncio.Event, timeout: float | None, run_dir: Path, info: dict,
                    certs: Path | None = None, stall_timeout: float | None = None,
                    lost_timeout: float = 30.0, max_restarts: int = 0, launcher_key: str | None = None,
                    server: ForkServer | None = None) -> LaunchResult:
    """Watch the run until it completes, fails, stalls, times out or is interrupted; leaves every child stopped.

    Stall detector: once the run has started, a tick must complete every ``stall_timeout``
    wall seconds; otherwise the run fails at once with each process's last tick and
    silence (the processes behind are those the others wait for).  A required process
    (world, supervisor, recorder) whose session closed, or that stayed silent past
    ``lost_timeout``, fails the run at once, even while its process still exists.

    With ``max_restarts`` > 0 a child that exits before the run is over (or a required one
    judged gone while its process lingers, which is then killed) is started again after
    :func:`restart_delay`, up to that many times each; :attr:`LaunchResult.restarts` lists them.
    """
    result = LaunchResult()
    start = time.monotonic()
    statuses: dict = {}
    inbox = Inbox()
    clock = Clockwatch(dt=info["dt"], rate=tick_rate(info["mode"], info["dt"], info["speed"]))
    required = [c.name for c in children if c.required]
    watch = Watch([c.name for c in children if c.name != "view"])  # the view reports nothing: it only listens
    zargs = ZenohArgs(mode="client", connect=[endpoint], lease_ms=NODE_LEASE_MS, certs=str(certs) if certs else None,
                      identity=identity("launcher") if certs else None, key=launcher_key)
    # Not direct: this process hosts the router, whose receiving threads the callbacks would share.
    with ZenohNode(make_config(zargs), direct=False) as z:
        for team in ctx.teams:
            z.subscribe(keys.status(team), inbox.on_sample)
        z.subscribe(keys.clock(), inbox.on_sample)
        stats_names = {stats_key_of(keys, c.name): c.name for c in children if c.name != "view"}
        for key in stats_names:
            z.subscribe(key, inbox.on_sample)

        def heartbeat(key: str, payload: bytes, now: float):
            """The report, if a valid one of the process the stats key names, not too far ahead of the clock
            when it arrived (``now``, s monotonic)."""
            try:
                _, obj, _ = decode_sample(keys, key, payload, ctx)
            except WireError:
                return None
            return obj if clock.judge(obj.k, obj.t, now, behind=False) is None else None

        alive = Alive(z, keys, required, lost_timeout=lost_timeout, judge=heartbeat)
        result.pgid = await _start(children, server)
        write_run_info(run_dir, keys, endpoint, result.pgid, children, **info)
        by_name = {c.name: c for c in children}

        world = by_name.get("world")
        done_at = None   # monotonic time of the first clock with done, until the world has ended the run
        departed: set[str] = set()   # processes gone while waiting for the world to end the run

        def ending() -> bool:
            """A clock said done and the world may still be on its way out: exits and departures wait."""
            return done_at is not None and not result.completed and time.monotonic() - done_at < COMPLETION_WAIT

        def may_restart(c: Child) -> bool:
            return c.restarts < max_restarts and c.name != "view" and not result.completed and not ending() \
                and not stop.is_set()

        def schedule_restart(c: Child, reason: str) -> None:
            c.restarts += 1
            delay = restart_delay(c.restarts)
            c.restart_at = time.monotonic() + delay
            result.restarts.append({"process": c.name, "time": round(time.monotonic() - start, 3), "t": t_sim,
                                    "reason": reason, "old_pid": c.proc.pid if c.proc else None, "pid": None,
                                    "tick_resumed": None})
            print(f"\nsupcov run: {c.name} {reason} at t={t_sim:.2f} s; restarting it in {delay:.1f} s "
                  f"(restart {c.restarts} of {max_restarts})", file=sys.stderr)
        t_sim, k_sim = 0.0, -1
        last_tick = None  # wall time of the newest tick (None: not started)
        while True:
            if await inbox.wait(timeout=0.2):
                for m in inbox.drain():
                    try:
                        kind, obj, _ = decode_sample(keys, m.key, m.payload, ctx)
                    except WireError:
                        continue
                    # A forged clock with done and a far-off tick must not end the run (a frozen
                    # process's stats are old but true: judged only for being too far ahead).
                    # Judged at the time each sample arrived (m.t), as the nodes do (Runtime.take).
                    if clock.judge(obj.k, obj.t, m.t, behind=kind != "stats") is not None:
                        continue
                    if kind == "clock":
                        clock.saw_clock(obj.k, m.t)
                    if kind == "status":
                        statuses[obj.team] = obj
                    elif kind == "clock":
                        if obj.k > k_sim:
                            k_sim, last_tick = obj.k, m.t
                        t_sim = obj.t
                        if obj.done and done_at is None:
                            # Not renewed by later ones: a stranger streaming done clocks must not keep the
                            # launcher waiting (and every exit unjudged) for ever.
                            done_at = time.monotonic()
                    elif kind == "stats" and m.key in stats_names:
                        name = stats_names[m.key]
                        watch.stats[name], watch.heard[name] = obj, m.t
                        mine = [r for r in result.restarts if r["process"] == name]
                        for r in mine[-1:]:
                            # The first report of the newest process says the tick it resumed at (an
                            # earlier one killed before it ever reported keeps null).
                            if r["pid"] is not None and r["tick_resumed"] is None and m.t > r["started"]:
                                r["tick_resumed"] = obj.k
                                write_run_info(run_dir, keys, endpoint, result.pgid, children,
                                               restarts=_public(result.restarts), **info)
                progress(t_sim, statuses)
            # The run is over when the world, having said so, has ended: on an insecure bus anyone can
            # put a clock with done on the world's key, but only the world's own process can exit.
            if done_at is not None and not result.completed:
                if world is None or (not world.running and world.restart_at is None and world.proc.returncode == 0):
                    result.completed = True
                elif not ending():
                    print(f"\nsupcov run: a clock with done was seen but the world runs on {COMPLETION_WAIT:g} s "
                          "later: it was not the world's (forged?); ignored", file=sys.stderr)
                    done_at = None
            # A required process that sent its final report is judged against the newest clock handled here
            # (supcov.node.Alive): one leaving on the world's last clock is no loss while that clock waits.
            gone = alive.update(k_sim)
            if ending():
                departed.update(gone)   # judged once the wait for the world is over, unless the run ended
                gone = []
            elif departed:
                gone = [] if result.completed else sorted(departed) + [n for n in gone if n not in departed]
                departed.clear()
            for name in gone:
                c = by_name.get(name) if name in required else None
                if c is not None and c.running and c.restart_at is None and may_restart(c) and not result.failed \
                        and time.monotonic() - c.started > REINCARNATION_GRACE:
                    # Gone but its process lingers (frozen, starved past --lost-timeout, or cut off): end it
                    # for good, and the exit below restarts it.
                    print(f"\nsupcov run: {name} is gone at t={t_sim:.2f} s (its session closed or it was silent "
                          f"for {lost_timeout:g} s); killing it to restart it", file=sys.stderr)
                    c.proc.send_signal(signal.SIGKILL)
                    continue
                if c is not None and (not c.running or c.restart_at is not None) and may_restart(c):
                    continue  # its exit is handled (and it restarted) below
                if name in required and not result.completed and not ending() and not result.failed:
                    result.failed.append(name)
                    print(f"\nsupcov run: {name} is gone at t={t_sim:.2f} s (its session closed or it was silent "
                          f"for {lost_timeout:g} s) although its process may still exist; stopping the run",
                          file=sys.stderr)
            for c in children:
                if not c.running and not c.reported:
                    if c.proc.returncode == 0 and ending():
                        continue   # judged once the world has ended the run, or once the wait for that ran out
                    c.reported = True
                    if result.completed and c.proc.returncode == 0:
                        continue
                    # Status 2 is bad input (a foreign checkpoint, a bad argument): it would only fail again.
                    if may_restart(c) and not result.failed and c.proc.returncode != 2:
                        schedule_restart(c, c.describe_exit())
                        continue
                    if c.required:
                        result.failed.append(c.name)
                        print(f"\nsupcov run: {c.name} {c.describe_exit()}; stopping the run. "
                              f"End of {c.log_path}:\n{c.log_tail()}", file=sys.stderr)
                    else:
                        result.lost.append(c.name)
                        print(f"\nsupcov run: {c.name} {c.describe_exit()} at t={t_sim:.2f} s; "
                              "the run goes on without it", file=sys.stderr)
            now = time.monotonic()
            for c in children:
                if c.restart_at is not None and now >= c.restart_at and not result.completed and not result.failed \
                        and not stop.is_set():
                    c.restart_at, c.reported = None, False
                    await _spawn(c, result.pgid, _restart_argv(c), mode="ab", server=server)
                    r = next(r for r in reversed(result.restarts) if r["process"] == c.name)
                    r["pid"], r["started"] = c.proc.pid, time.monotonic()
                    write_run_info(run_dir, keys, endpoint, result.pgid, children, restarts=_public(result.restarts),
                                   **info)
                    if last_tick is not None:
                        last_tick = max(last_tick, now)  # the stall clock counts from the restart
            if (stall_timeout is not None and last_tick is not None and not result.completed and not result.failed
                    and now - last_tick > stall_timeout):
                print(f"\nsupcov run: no tick completed for {now - last_tick:.0f} s (--stall-timeout "
                      f"{stall_timeout:g}); the run is stuck at tick {k_sim + 1} (t={t_sim:.2f} s). "
                      f"Last word of each process:\n{watch.waiting_report(k_sim, now)}{_world_waits(children)}",
                      file=sys.stderr)
                result.failed.append("stalled")
            if result.completed:
                await _wait_exit([c for c in children if c.running], COMPLETION_WAIT)
                break
            if result.failed or stop.is_set():
                result.interrupted = stop.is_set()
                break
            if timeout is not None and now - start > timeout:
                print(f"\nsupcov run: no completion within --timeout {timeout:g} s; stopping", file=sys.stderr)
                result.failed.append("timeout")
                break
        await stop_children(children)
    result.wall_time = time.monotonic() - start
    return result


async def _launch(sc, scenario_path: Path, run_dir: Path, *, mode: str, speed: float, seed: int, strategy: str,
                  planner: str | None, quiet: bool, timeout: float | None, secure: bool = False,
                  stall_timeout: float | None = None, lost_timeout: float = 30.0,
                  view_port: int | None = None, restart: bool = False, max_restarts: int = 5) -> LaunchResult:
    run_id = f"{sc.name}-{secrets.token_hex(3)}"
    keys = Keys(run=run_id)
    # The router announces the nodes' lease: with a shorter one, a starved client gives up on its
    # router first and reconnects while the router still holds its old transport (docs/choices.md).
    router_args, certs, key_fds = ZenohArgs(lease_ms=NODE_LEASE_MS), None, None
    if secure:
        # A fresh CA per run: its key is not kept, so no identity can be added to this run later.  The private
        # keys stay in memory (supcov.security.keyfds): the run folder holds certificates only.
        certs = run_dir / "certs"
        pems: dict[str, bytes] = {}
        write_certs(certs, run_identities(sc), keys_in=pems)
        key_fds = KeyFds(pems, certs)
        pems.clear()
        router_args = ZenohArgs(lease_ms=NODE_LEASE_MS, certs=str(certs), key=key_fds.path("router"),
                                access_control=access_control(run_plan(sc, run_id, keys.root)))
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = install_stop_signals(loop, stop, escalate=False)
    progress = Progress(sc.run.t_max, sc.run.goal, enabled=not quiet)
    server = None
    try:
        if not secure and os.environ.get(FORK_SERVER_ENV, "1") != "0":
            # Started first: it imports while the router opens (docs/performance.md, startup).  Not for a
            # secure run: its processes are started the ordinary way, each handed what is its own alone.
            (run_dir / "logs").mkdir(exist_ok=True)
            server = await ForkServer.start(run_dir / "logs" / "forkserver.log", dict(os.environ), scenario_path)
        with open_router(args=router_args) as router:
            if server is not None and not await server.ready(FORK_SERVER_WAIT):
                print(f"supcov run: the fork server did not get ready (threads: {server.threads}; "
                      f"{server.log_path}); starting every process the ordinary way", file=sys.stderr)
                await server.close()
                server = None
            children = build_children(scenario_path, run_dir, run_id=run_id, endpoint=router.endpoint, mode=mode,
                                      speed=speed, seed=seed, strategy=strategy, planner=planner, sc=sc, certs=certs,
                                      lost_timeout=lost_timeout, view_port=view_port, restart=restart,
                                      keys=key_fds)
            try:
                info = {"scenario": sc.name, "mode": mode, "speed": speed, "seed": seed, "strategy": strategy,
                        "dt": sc.run.dt, "secure": secure, **({"certs": str(certs)} if certs else {})}
                return await supervise(children, keys, WireContext.from_scenario(sc), router.endpoint, progress,
                                       stop, timeout, run_dir, info, certs=certs, stall_timeout=stall_timeout,
                                       lost_timeout=lost_timeout, max_restarts=max_restarts if restart else 0,
                                       launcher_key=key_fds.path("launcher") if key_fds else None,
                                       server=server)
            finally:
                await stop_children(children)
    finally:
        if server is not None:
            await server.close()
        if key_fds is not None:
            key_fds.close()
        progress.close()
        signals.remove()


def run_distributed(scenario: str, *, mode: str = "lockstep", speed: float = 1.0, seed: int | None = None,
                    strategy: str = "supervised", planner: str | None = None, out: str | None = None,
                    figures: bool = True, quiet: bool = False, timeout: float | None = None,
                    secure: bool = False, stall_timeout: float | None = None, lost_timeout: float = 30.0,
                    view_port: int | None = None, restart: bool = False, max_restarts: int = 5) -> int:
    if not (speed > 0):
        raise SystemExit(f"supcov run: --speed must be > 0, got {speed}")
    if not (lost_timeout > 0):
        raise SystemExit(f"supcov run: --lost-timeout must be > 0, got {lost_timeout}")
    if stall_timeout is None:
        stall_timeout = lost_timeout + 30.0  # a lost agent is declared before the run counts as stuck
    if not (stall_timeout > 0):
        raise SystemExit(f"supcov run: --stall-timeout must be > 0, got {stall_timeout}")
    if not max_restarts >= 0:
        raise SystemExit(f"supcov run: --max-restarts must be >= 0, got {max_restarts}")
    if view_port is not None and not 0 < view_port <= 65535:
        raise SystemExit(f"supcov run: --view must be a port 1…65535, got {view_port}")
    if view_port is not None and secure:
        raise SystemExit("supcov run: --view with --secure is not supported (the generated ACL has no view identity)")
    spec = resolve_run(scenario, seed=seed, strategy=strategy, planner=planner)
    sc, seed = spec.scenario, spec.seed
    run_dir = make_run_dir(out, sc.name, strategy, seed)
    scenario_path = run_dir / "scenario.toml"
    scenario_path.write_text(sc.source, encoding="utf-8")  # every process reads this very file
    result = asyncio.run(_launch(sc, scenario_path, run_dir, mode=mode, speed=speed, seed=seed, strategy=strategy,
                                 planner=planner, quiet=quiet, timeout=timeout, secure=secure,
                                 stall_timeout=stall_timeout, lost_timeout=lost_timeout, view_port=view_port,
                                 restart=restart, max_restarts=max_restarts))
    if secure:
        forget_private_keys(run_dir / "certs")
    mcap = run_dir / "run.mcap"
    if not mcap.exists():
        print(f"supcov run: no recording was written ({run_dir / 'logs'} has the processes' logs)", file=sys.stderr)
        return 1
    summary = write_run_outputs(mcap, run_dir, wall_time=result.wall_time, figures=figures,
                                extra={"launcher_lost": result.lost, "failed": result.failed,
                                       "interrupted": result.interrupted, "restarts": _public(result.restarts)})
    print(summary_table(summary))
    print(f"  run folder                     {run_dir}")
    bad_signature = False
    if secure:
        from supcov.security.signing import BAD as BAD_SIGNATURES, verify_segments, worst

        status, message = worst(verify_segments(mcap))
        print(f"  recording signature            {status}: {message}")
        # A segment whose recorder was killed has none ("missing"): said, not failed; a wrong one fails the run.
        bad_signature = status in BAD_SIGNATURES
        if status != "valid":
            print(f"supcov run: the recording's signature is {status}: {message}", file=sys.stderr)
    warn_on_misses(summary, sc, mode, speed)
    for line in summary["impossible"]:
        print(f"supcov run: IMPOSSIBLE: {line}", file=sys.stderr)
    if result.failed or summary["impossible"] or bad_signature:
        return 1
    if result.interrupted:
        return 130
    if not summary["goal_reached"]:
        print(f"supcov run: goal {sc.run.goal} not reached", file=sys.stderr)
        return 1
    return 0


def forget_private_keys(certs: Path) -> list[Path]:
    """Delete every private key of a finished secure run (the certificates stay); returns those deleted.

    Every process of the run is gone: no key is needed any more, and one left behind would let whoever
    reads it act as that process, or sign a rewritten recording as the recorder (supcov.security.signing).
    Keys are files only where ``memfd_create`` is missing (supcov.security.keyfds); elsewhere none is found.
    """
    gone = []
    for key in sorted(certs.glob("*.key")):
        try:
            key.unlink()
            gone.append(key)
        except OSError as exc:
            print(f"supcov run: could not delete {key}: {exc}", file=sys.stderr)
    return gone


MISS_WARNING = 0.03  # share of agent-ticks that missed their deadline above which a realtime run is flagged


def warn_on_misses(summary: dict, sc, mode: str, speed: float) -> float:
    """Realtime: warn (stderr) when deadline misses exceed a few percent of agent-ticks; returns the share."""
    n_ticks = max(1, int(round(float(summary.get("sim_time") or 0.0) / sc.run.dt)))
    share = summary.get("deadline_misses", 0) / (n_ticks * max(1, sc.n_agents))
    if mode == "realtime" and share > MISS_WARNING:
        print(f"supcov run: warning: {summary['deadline_misses']} deadline misses, {100 * share:.0f} % of agent-ticks "
              f"(more than {100 * MISS_WARNING:.0f} %): the processes could not keep up with --speed {speed:g}; "
              f"try --speed {max(speed / 2, 0.1):g} or lower", file=sys.stderr)
    return share


def write_run_outputs(mcap: Path, run_dir: Path, *, wall_time: float | None = None, figures: bool = True,
                      extra: dict | None = None) -> dict:
    """summary.json (and figures) from a recording, with the distributed run's extra fields."""
    from supcov.app.report import run_summary

    rec = load_recording(mcap)
    arr = rec.log.arrays()
    # Every team's done is checked against the coverage its agents' poses explain (a supervisor's own
    # certificate lets it say done at any time): a refuted one is impossible, and the run exits 1.
    summary = run_summary(rec, arr, wall_time=wall_time, extra=extra)
    write_summary(run_dir, summary)
    if figures and len(arr.t):
        from supcov.analysis.figures import accumulate, write_figures

        a_final = None
        for _, a in accumulate(rec.scenario, arr):
            a_final = a
        write_figures(rec.scenario, arr, a_final, run_dir)
    return summary
