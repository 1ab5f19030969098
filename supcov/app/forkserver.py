"""A fork server for ``supcov run``: role processes forked from one pre-imported interpreter.

Starting a role process the ordinary way (``python -m supcov.app.cli agent ...``) costs about
0.45 s of CPU before it does anything: the interpreter, numpy, msgpack, zenoh and supcov's own
modules.  With 100 agents that is 45 s of CPU, 20-odd seconds of a 2-core machine, spent a hundred
times on the same work.  The launcher therefore starts this server once (in parallel with opening
its router); the server imports everything a role needs and then forks one child per role process.
A child is an ordinary process of the run from then on: its own asyncio loop, its own Zenoh session
(opened after the fork), its own log, in the run's process group; the pages the imports filled are
shared copy-on-write between all of them.

Why forking is safe here: the server never opens a Zenoh session, never starts an event loop and runs
no thread of its own; numpy's OpenBLAS pool is kept to the main thread (``OPENBLAS_NUM_THREADS=1``,
set by the launcher before the server imports numpy).  Before every fork the server counts its
threads in ``/proc/self/task`` and refuses to fork (the launcher then starts that process the
ordinary way) if there is more than one.

Protocol, one JSON object per line: the launcher writes ``{"id", "argv", "log", "mode", "pgid"}`` on
the server's stdin (``argv``: the arguments of ``supcov.app.cli`` after ``-m supcov.app.cli``); the
server answers ``{"id", "pid"}`` or ``{"id", "error"}`` on its stdout, and ``{"exit": pid, "status":
code}`` when a child ends (``code`` as :attr:`subprocess.Popen.returncode`: negative for a signal).
The server is its children's parent, so it reaps them.  It ends at the end of its stdin: when the
launcher is gone, however it went; each child, told the server's pid as ``--parent-pid``, then stops
by itself as it does when the launcher of an ordinary start is gone.
"""

from __future__ import annotations

import gc
import json
import os
import select
import signal
import sys
import traceback

# What the role processes import; loaded once here, shared by every child.
PRELOAD = ("numpy", "msgpack", "zenoh", "supcov.app.cli", "supcov.node", "supcov.zenoh_io", "supcov.wire",
           "agent.node", "world.node", "supervisor.node", "recorder.node")


def thread_count() -> int:
    """Threads of this process now (every thread the kernel knows, Python's or a native library's)."""
    return len(os.listdir("/proc/self/task"))


def _set_name(role: str) -> None:
    """The child's name in /proc/<pid>/comm (``supcov-agent``, ...): its command line is the server's."""
    try:
        with open("/proc/self/comm", "w") as fh:
            fh.write(f"supcov-{role}"[:15])
    except OSError:
        pass


def _child(req: dict, close: tuple[int, ...]) -> int:
    """In the forked child: become the role process ``req`` describes; returns its exit status.

    Its stdin and stdout (the server's pipes) are replaced by /dev/null and the log; ``close``: the
    server's other descriptors."""
    argv = [str(a) for a in req["argv"]]
    _set_name(argv[0] if argv else "child")   # first: a reader of /proc tells the roles by it
    # The server's signal set-up is not the child's: a fresh interpreter's handlers, no wake-up fd.
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for fd in close:
        os.close(fd)
    pgid = int(req.get("pgid") or 0)
    os.setpgid(0, pgid)  # 0: a new group, led by this child (the run's first process)
    fd = os.open(req["log"], os.O_WRONLY | os.O_CREAT | (os.O_APPEND if req.get("mode") == "ab" else os.O_TRUNC),
                 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    # New stdio objects on the new descriptors, line-buffered text as PYTHONUNBUFFERED gives.
    sys.stdin = open(0, closefd=False)
    sys.stdout = open(1, "w", buffering=1, closefd=False, encoding="utf-8", errors="backslashreplace")
    sys.stderr = open(2, "w", buffering=1, closefd=False, encoding="utf-8", errors="backslashreplace")
    sys.argv = ["supcov"] + argv
    gc.enable()
    from supcov.app.cli import main

    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, int) and exc.code is not None:
            print(exc.code, file=sys.stderr)
    except KeyboardInterrupt:
        code = 130
    except BaseException:
        traceback.print_exc()
        code = 1
    return int(code or 0)


def _status(raw: int) -> int:
    return -os.WTERMSIG(raw) if os.WIFSIGNALED(raw) else os.WEXITSTATUS(raw)


def serve() -> int:
    """The server's loop: fork on request, report exits, end with stdin."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the launcher's to handle, not the server's
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # a handler, so SIGCHLD writes to the wake-up fd
    failed = []
    for mod in PRELOAD:
        try:
            __import__(mod)
        except Exception as exc:   # a role that cannot import fails in its own child, with its own message
            failed.append(f"{mod}: {exc}")
    if len(sys.argv) == 3 and sys.argv[1] == "--scenario":
        # The run's scenario, parsed once here instead of once per process (see supcov.scenario).
        try:
            from supcov.scenario import preload_scenario

            preload_scenario(sys.argv[2])
        except Exception as exc:   # a bad scenario is each child's to report, in its own words
            failed.append(f"{sys.argv[2]}: {exc}")
    gc.collect()
    gc.freeze()   # the imported objects stay out of the children's collections: fewer pages copied
    out = sys.stdout

    def say(obj: dict) -> None:
        out.write(json.dumps(obj) + "\n")
        out.flush()

    say({"ready": os.getpid(), "threads": thread_count(), "preload_failed": failed})
    stdin_fd = sys.stdin.fileno()
    buf = b""
    while True:
        try:
            ready, _, _ = select.select([stdin_fd, wake_r], [], [])
        except InterruptedError:
            ready = []
        if wake_r in ready:
            try:
                while os.read(wake_r, 4096):
                    pass
            except BlockingIOError:
                pass
        while True:   # reap every child that has ended
            try:
                pid, raw = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            say({"exit": pid, "status": _status(raw)})
        if stdin_fd in ready:
            chunk = os.read(stdin_fd, 65536)
            if not chunk:
                return 0   # the launcher is gone: the children see their parent change and stop
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if not line.strip():
                    continue
                req = json.loads(line)
                threads = thread_count()
                if threads != 1:
                    say({"id": req["id"], "error": f"the fork server has {threads} threads; not forking"})
                    continue
                out.flush()
                pid = os.fork()
                if pid == 0:
                    # Returning ends the child as any Python process ends (threads joined, atexit run).
                    return _child(req, (wake_r, wake_w))
                try:
                    # The child joins its group itself too; doing it here as well means the group exists
                    # before the launcher asks for the next child of it (the usual race of setpgid).
                    os.setpgid(pid, int(req.get("pgid") or 0) or pid)
                except OSError:
                    pass   # the child has already done it, or already ended: its exit is reported
                say({"id": req["id"], "pid": pid})


class ForkedProcess:
    """A child of the fork server, as the launcher sees it: what it uses of :class:`asyncio.subprocess.Process`."""

    def __init__(self, pid: int):
        self.pid = pid
        self.returncode: int | None = None
        self._ended = None   # asyncio.Event, made on the launcher's loop

    def _event(self):
        import asyncio

        if self._ended is None:
            self._ended = asyncio.Event()
        return self._ended

    def _set_exit(self, status: int) -> None:
        if self.returncode is None:
            self.returncode = status
            self._event().set()

    async def wait(self) -> int:
        await self._event().wait()
        return self.returncode

    def send_signal(self, sig: int) -> None:
        # Only while its exit is not reported: the server reaps it, after which the pid may be reused.
        if self.returncode is None:
            os.kill(self.pid, sig)


class ForkServer:
    """The launcher's end of a fork server: :meth:`start`, :meth:`spawn` per process, :meth:`close`."""

    def __init__(self, proc, log_path):
        self.proc, self.log_path = proc, log_path
        self.pid = proc.pid
        self.threads: int | None = None
        self.children: dict[int, ForkedProcess] = {}
        self._replies: dict[int, object] = {}   # request id → future of the reply
        self._ready = None
        self._next = 0
        self._reader = None
        self._closing = False

    @classmethod
    async def start(cls, log_path, env: dict[str, str], scenario: str | None = None) -> "ForkServer":
        """Start the server (it imports in the background while the caller goes on); see :meth:`ready`.

        ``scenario``: the run's scenario file, parsed once by the server for all its children."""
        import asyncio

        env = dict(env, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
        extra = ["--scenario", str(scenario)] if scenario is not None else []
        with open(log_path, "wb") as log:
            proc = await asyncio.create_subprocess_exec(sys.executable, "-m", "supcov.app.forkserver", *extra,
                                                        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
                                                        stderr=log, env=env)
        self = cls(proc, log_path)
        self._ready = asyncio.get_running_loop().create_future()
        self._reader = asyncio.ensure_future(self._read())
        return self

    async def ready(self, timeout: float) -> bool:
        """Whether the server has imported everything and may fork (one thread only), within ``timeout`` s."""
        import asyncio

        try:
            await asyncio.wait_for(asyncio.shield(self._ready), timeout)
        except asyncio.TimeoutError:
            return False
        return bool(self._ready.result())

    async def _read(self) -> None:
        while True:
            line = await self.proc.stdout.readline()
            if not line:
                break
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if "ready" in msg:
                self.threads = msg.get("threads")
                if not self._ready.done():
                    self._ready.set_result(self.threads == 1)
            elif "exit" in msg:
                child = self.children.get(msg["exit"])
                if child is not None:
                    child._set_exit(int(msg["status"]))
            elif "id" in msg:
                fut = self._replies.pop(msg["id"], None)
                if "pid" in msg:
                    child = self.children[msg["pid"]] = ForkedProcess(msg["pid"])
                    child._event()
                    if fut is not None and not fut.done():
                        fut.set_result(child)
                elif fut is not None and not fut.done():
                    fut.set_result(None)
        # The server is gone.  Closed by the launcher: any child still running stops by itself (its parent
        # changed).  Died on its own: its children can no longer be reaped or reported, so they are ended
        # here, and said to have been killed.
        if not self._ready.done():
            self._ready.set_result(False)
        for fut in self._replies.values():
            if not fut.done():
                fut.set_result(None)
        for child in self.children.values():
            if child.returncode is None and not self._closing:
                try:
                    os.kill(child.pid, signal.SIGKILL)
                except OSError:
                    pass
                child._set_exit(-signal.SIGKILL)

    async def spawn(self, argv: list[str], log_path, mode: str, pgid: int) -> ForkedProcess | None:
        """Fork one role process (``argv``: the arguments of ``supcov.app.cli``); None if the server would not."""
        import asyncio

        if self._reader.done():
            return None
        self._next += 1
        fut = asyncio.get_running_loop().create_future()
        self._replies[self._next] = fut
        req = {"id": self._next, "argv": argv, "log": str(log_path), "mode": mode, "pgid": pgid}
        try:
            self.proc.stdin.write((json.dumps(req) + "\n").encode())
            await self.proc.stdin.drain()
        except (BrokenPipeError, ConnectionResetError):
            self._replies.pop(self._next, None)
            return None
        return await fut

    async def close(self, timeout: float = 5.0) -> None:
        """End the server (its stdin closed); its children, if any still run, then stop by themselves."""
        import asyncio

        self._closing = True
        if self.proc.returncode is None:
            try:
                self.proc.stdin.close()
            except (BrokenPipeError, ConnectionResetError):
                pass
            try:
                await asyncio.wait_for(self.proc.wait(), timeout)
            except asyncio.TimeoutError:
                self.proc.kill()
                await self.proc.wait()
        if self._reader is not None:
            await asyncio.wait([self._reader], timeout=timeout)


if __name__ == "__main__":
    sys.exit(serve())
