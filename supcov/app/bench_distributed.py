"""``supcov bench distributed``: the process-per-robot system against the in-process engine, side by side.

Two measurements in one run, on scenarios generated from ``default.toml`` for N
agents (the square domain grows with N so the density stays default's: side
40·√(N/4) m, cell 0.25 m, supervisor at the centre, r_p/R_p grown with it so the
feasibility rule holds, agents drawn in a disk of radius 2·√N m):

* **lockstep throughput** — ``supcov run --time-mode lockstep`` end to end, as a
  child process.  Ticks per second are taken from the recording: the recorder's
  log times of the world's clock messages, (k_last − k_first) / (t_last −
  t_first), so that process startup and shutdown are excluded; they are shown
  apart (launcher start → first clock, last clock → launcher exit).  Against
  ``Engine(sc).run(max_ticks=K)`` in this process, same scenario and the same K
  ticks (0 … round(t_max/dt)).  Also the median tick duration of each, which
  a few slow ticks (deployment planning) do not dominate.  Medians over
  ``--repeat`` repetitions.
* **realtime deadline misses** — ``supcov run --time-mode realtime --speed 1`` for
  ``--realtime-seconds`` simulated (= wall) seconds at dt = 0.05 s (20 Hz).
  The misses are the summary's ``deadline_misses`` (every process's counter,
  summed): the world counts, per tick, each live agent whose command for that
  tick had not arrived by the end of its period, plus one per period the world
  itself overran; a supervisor counts its own overruns.  The achieved tick rate
  comes from the clock messages' log times, as above.  One run per N.
* **secure against plain** — the same lockstep runs with and without ``--secure``
  (mutual TLS to the router and the generated access control), alternating, for
  ``--secure-agents``: ticks/s as above, and the CPU time of the whole run (the
  launcher and every process it started, startup and reading back included, from
  ``getrusage(RUSAGE_CHILDREN)``).  Medians over ``--repeat`` pairs.

Nothing runs concurrently with a measured run (the machine's cores are the
resource being measured); the load average is printed with the table.
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from supcov.flags import add_output_file
from supcov.scenario import ScenarioError, load_scenario, parse_scenario, resolve_scenario_path

DEFAULT_AGENTS = (4, 16, 64)
REALTIME_AGENTS = (16, 64, 100)
SECURE_AGENTS = (4, 16)
BASE_SIDE = 40.0      # m, default.toml's square
BASE_AGENTS = 4
DT = 0.05             # s, default.toml's step (20 Hz)


# --------------------------------------------------------------------------- scenarios

def _sub(text: str, pattern: str, repl: str) -> str:
    """Replace the one line matching ``pattern`` (anchored at a line start); fail loudly otherwise."""
    new, n = re.subn(rf"(?m)^{pattern}.*$", repl, text)
    if n != 1:
        raise ScenarioError(f"bench distributed: default.toml has {n} lines matching {pattern!r}, expected 1")
    return new


def scenario_text(n: int, ticks: int, *, dense: bool = False, base: str | None = None) -> str:
    """default.toml for ``n`` agents running ``ticks`` ticks (t_max = ticks·dt).

    ``dense``: keep the 40 m square (crowded) instead of growing it with N.
    """
    text = base if base is not None else resolve_scenario_path("default").read_text(encoding="utf-8")
    scale = 1.0 if dense else math.sqrt(n / BASE_AGENTS)
    side = BASE_SIDE * scale
    c = side / 2
    sensor_r = 4.0  # default.toml's [sensor] R
    # Feasibility (method §5): every cell centre within r_p + R/2 of the supervisor; the farthest cell centre
    # is a corner one, (side/2 − h/2)·√2 away.  Default: 26.5 for 40 m; keep its 3.5 m band up to R_p.
    r_p = max(26.5, round(c * math.sqrt(2) - sensor_r / 2 + 0.25, 2))
    radius = round(max(4.0, 2.0 * math.sqrt(n)), 2)
    text = _sub(text, r'name = "default"', f'name = "bench-n{n}"')
    text = _sub(text, r"description = ", f'description = "bench distributed: {n} unicycles, {side:g} m x {side:g} m, '
                f'fixed supervisor at the centre"')
    text = _sub(text, r"t_max = ", f"t_max = {ticks * DT:.6g}")
    text = _sub(text, r"bounds = ", f"bounds = [0.0, 0.0, {side:g}, {side:g}]")
    text = _sub(text, r"r_p = ", f"r_p = {r_p:g}")
    text = _sub(text, r"R_p = ", f"R_p = {r_p + 3.5:g}")
    text = _sub(text, r"path = ", f"path = [[{c:g}, {c:g}]]")
    text = _sub(text, r"count = ", f"count = {n}")
    text = _sub(text, r"center = ", f"center = [{c:g}, {c:g}]")
    text = _sub(text, r"radius = ", f"radius = {radius:g}")
    parse_scenario(text, origin=f"bench scenario for {n} agents")  # validates (feasibility, initial poses)
    return text


def write_scenario(folder: Path, n: int, ticks: int, *, dense: bool, tag: str) -> Path:
    path = folder / f"bench-n{n}-{tag}.toml"
    path.write_text(scenario_text(n, ticks, dense=dense), encoding="utf-8")
    sc = load_scenario(str(path))
    if sc.n_agents != n:
        raise ScenarioError(f"{path}: {sc.n_agents} agents, expected {n}")
    return path


# --------------------------------------------------------------------------- one distributed run

@dataclass
class RunResult:
    n: int
    mode: str
    status: int
    wall: float                      # launcher start → exit, s
    ticks: int = 0                   # ticks the world ran: k_last − k_first + 1 of the recorded clocks
    recorded: int = 0                # distinct clock ticks in the recording (fewer if the recorder missed some)
    span: float = 0.0                # first → last clock log time, s
    startup: float = math.nan        # launcher start → first clock, s
    shutdown: float = math.nan       # last clock → launcher exit, s (includes reading the recording back)
    deadline_misses: int = 0
    misses_by_role: dict = field(default_factory=dict)
    dropped: int = 0
    lost: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    run_dir: str = ""
    error: str = ""
    median_tick: float = math.nan    # s, median gap between consecutive clocks
    load: tuple = ()                 # load average (1, 5, 15 min) when the run started
    lost_at_end: int = 0             # agents reported lost at the final time (shutdown order, not a loss)
    readmitted: int = 0              # agents lost for a while and re-admitted (said, not counted in ``lost``)
    cpu: float = math.nan            # s of CPU (user + system) of the launcher and all it started
    per_role: dict = field(default_factory=dict)  # role → CPU ms per tick (median, max), peak RSS, private and PSS MB
    secure: bool = False
    messages: dict = field(default_factory=dict)  # messages per tick: published, and received per process kind

    @property
    def rate(self) -> float:
        return (self.ticks - 1) / self.span if self.ticks > 1 and self.span > 0 else math.nan

    @property
    def missing(self) -> int:
        return self.ticks - self.recorded


def message_counts(counts: dict[str, int], ticks: int, sc, keys) -> dict[str, float]:
    """Messages per tick of a run from its recording's count per key: ``published`` (every message of the
    run, which the recorder receives too) and, per process kind, what one process of it receives (the mean
    over the processes of the kind), from the exact keys each subscribes to (the ACL plan, which a test holds
    equal to the nodes' subscriptions)."""
    from supcov.security.acl import plan, team_sizes

    if ticks < 1:
        return {}
    out = {"published": sum(counts.values()) / ticks}
    by_kind: dict[str, list[float]] = {}
    for name, rights in plan(team_sizes(sc), keys).items():
        kind = name.split("-", 1)[0]
        if kind in ("agent", "world", "supervisor"):
            by_kind.setdefault(kind, []).append(sum(counts.get(k, 0) for k in rights.reads) / ticks)
    out.update({kind: statistics.fmean(v) for kind, v in by_kind.items()})
    return out


def _read_run(mcap: Path) -> tuple[list[tuple[int, int, bool]], dict, dict]:
    """(log_time_ns, k, done) of every clock message, the newest stats per process and messages per tick."""
    from supcov import wire
    from supcov.keys import DEFAULT_ROOT, Keys
    from supcov.mcap_io import read_metadata, read_records

    meta = read_metadata(mcap)
    info = meta.get("supcov", {})
    keys = Keys(run=info.get("run_id", "run"), root=info.get("root", DEFAULT_ROOT))
    sc = parse_scenario(meta["scenario"]["toml"], origin=str(mcap))
    ctx = wire.WireContext.from_scenario(sc)
    clock_key, stats_prefix = keys.clock(), keys.stats("")
    clocks, stats, counts = [], {}, {}
    for r in read_records(mcap):
        counts[r.key] = counts.get(r.key, 0) + 1
        if r.key == clock_key:
            _, obj, _ = wire.decode_sample(keys, r.key, r.payload, ctx)
            clocks.append((r.log_time_ns, obj.k, bool(obj.done)))
        elif r.key.startswith(stats_prefix):
            try:
                _, obj, _ = wire.decode_sample(keys, r.key, r.payload, ctx)
            except wire.WireError:
                continue
            stats[f"{obj.role}/{obj.name}" if obj.name else obj.role] = obj
    ticks = len({k for _, k, done in clocks if not done})
    return clocks, stats, message_counts(counts, ticks, sc, keys)


# --------------------------------------------------------------------------- CPU and memory per process

_TICKS_PER_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
# The role of a process of a run, from its command line (`python -m supcov.app.cli <role> ...`).
_ROLE_WORDS = {"agent": "agent", "world": "world", "supervisor": "supervisor", "record": "recorder", "view": "view"}
SAMPLE_PERIOD = 0.25  # s between two readings of /proc


def _proc_stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, CPU s = user + system) of ``pid`` from /proc, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            raw = fh.read().decode(errors="replace")
    except OSError:
        return None
    fields = raw[raw.rfind(")") + 2:].split()  # after "pid (comm) ": state ppid ... utime(12) stime(13)
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / _TICKS_PER_S


def _peak_rss_mb(pid: int) -> float:
    """Peak resident memory (VmHWM) of ``pid``, MB (10^6 bytes); NaN if unreadable."""
    try:
        with open(f"/proc/{pid}/status", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024 / 1e6
    except OSError:
        pass
    return math.nan


def _threads(pid: int) -> int:
    """Threads of ``pid`` now (Python's and Zenoh's alike), 0 if it is gone."""
    try:
        return len(os.listdir(f"/proc/{pid}/task"))
    except OSError:
        return 0


def _smaps_mb(pid: int) -> tuple[float, float]:
    """(private, PSS) of ``pid`` from smaps_rollup, MB (10^6 bytes); NaN, NaN if unreadable.

    Private (Private_Clean + Private_Dirty) is the memory only this process holds: what one more
    process of the run costs.  PSS (proportional set size) adds each shared page divided by the
    number of processes sharing it, so the PSS of all the processes of a run sum to what they use
    together; RSS counts the shared libraries, and the pages a fork server's children share
    copy-on-write, in full in every process.
    """
    private = pss = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith(("Private_Clean:", "Private_Dirty:")):
                    private += int(line.split()[1])
                elif line.startswith("Pss:"):
                    pss += int(line.split()[1])
    except OSError:
        return math.nan, math.nan
    return private * 1024 / 1e6, pss * 1024 / 1e6


def _private_mb(pid: int) -> float:
    """Memory only this process holds, MB (see :func:`_smaps_mb`); NaN if unreadable."""
    return _smaps_mb(pid)[0]


def _role_of(pid: int) -> str | None:
    """The role of a process of a run, from its command line; a process forked by the launcher's fork
    server keeps the server's command line, and is told by its name ``supcov-<role>`` instead."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            argv = fh.read().decode(errors="replace").split("\0")
    except OSError:
        return None
    if "supcov.app.forkserver" in argv:
        try:
            with open(f"/proc/{pid}/comm", encoding="utf-8", errors="replace") as fh:
                comm = fh.read().strip()
        except OSError:
            return None
        for word, role in _ROLE_WORDS.items():
            if comm == f"supcov-{word}"[:15]:   # the kernel keeps 15 characters of a name
                return role
        # Not renamed: the server itself, or one of its children just forked (named on the next reading).
        parent = _proc_stat(pid)
        if parent is None:
            return None
        try:
            with open(f"/proc/{parent[0]}/cmdline", "rb") as fh:
                forked = b"supcov.app.forkserver" in fh.read()
        except OSError:
            return None
        return None if forked else "forkserver"
    for a, b in zip(argv, argv[1:]):
        if a == "supcov.app.cli" and b in _ROLE_WORDS:
            return _ROLE_WORDS[b]
    return None


class ProcSampler:
    """Reads CPU time and peak memory of a launcher and everything it started, every ``period`` s, from /proc.

    Runs in a thread of the bench (it only reads files).  :attr:`samples` maps pid → (role,
    [(wall time s, CPU s)], peak RSS MB); the launcher's role is ``launcher`` (it also hosts the
    router).  A process is seen from its first reading after it started until its last before it
    exited, so per-tick CPU is taken between two readings inside the run (:meth:`per_tick`).
    """

    def __init__(self, root_pid: int, period: float = SAMPLE_PERIOD):
        import threading

        self.root, self.period = root_pid, period
        self.samples: dict[int, tuple[str, list[tuple[float, float]], float]] = {}
        self.private: dict[int, float] = {}  # pid → largest private memory seen, MB
        self.pss: dict[int, float] = {}      # pid → largest PSS seen, MB
        self.threads: dict[int, int] = {}    # pid → most threads seen at once
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="proc-sampler", daemon=True)

    def __enter__(self) -> "ProcSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _descendants(self) -> dict[int, float]:
        parent: dict[int, int] = {}
        cpu: dict[int, float] = {}
        for name in os.listdir("/proc"):
            if name.isdigit():
                st = _proc_stat(int(name))
                if st is not None:
                    parent[int(name)], cpu[int(name)] = st
        keep = {self.root}
        grew = True
        while grew:  # children, grandchildren, ...
            new = {p for p, pp in parent.items() if pp in keep and p not in keep}
            keep |= new
            grew = bool(new)
        return {p: cpu[p] for p in keep if p in cpu}

    def _loop(self) -> None:
        n = 0
        while not self._stop.is_set():
            now = time.time()
            n += 1
            for pid, c in self._descendants().items():
                entry = self.samples.get(pid)
                if entry is None:
                    role = "launcher" if pid == self.root else _role_of(pid)
                    if role is None:
                        continue  # e.g. a helper process of the launcher: not a role of the run
                    entry = self.samples[pid] = (role, [], math.nan)
                role, series, peak = entry
                series.append((now, c))
                rss = _peak_rss_mb(pid)  # NaN once the process is exiting: keep the last good reading
                self.samples[pid] = (role, series, peak if math.isnan(rss) else rss)
                self.threads[pid] = max(_threads(pid), self.threads.get(pid, 0))
                # smaps_rollup walks the page tables: once a second is enough, but at least once for
                # every process (a forked world of a short run lives less than a second of samples).
                if n % 4 == 1 or pid not in self.private:
                    priv, pss = _smaps_mb(pid)
                    if not math.isnan(priv):
                        self.private[pid] = max(priv, self.private.get(pid, 0.0))
                        self.pss[pid] = max(pss, self.pss.get(pid, 0.0))
            self._stop.wait(self.period)

    def per_tick(self, tick_times: dict[int, float]) -> dict[str, dict[str, float]]:
        """Per role: median and max over its processes of CPU ms per tick, and the largest peak RSS (MB).

        ``tick_times``: k → wall time (s) of tick k's first clock.  For each process, the CPU used
        between its first reading after the first tick and its last reading before the last tick,
        over the ticks that began in that window: startup and shutdown are left out.
        """
        if len(tick_times) < 2:
            return {}
        times = sorted(tick_times.values())
        first, last = times[0], times[-1]
        by_role: dict[str, tuple[list[float], list[float], list[float]]] = {}
        for pid, (role, series, rss) in self.samples.items():
            inside = [(t, c) for t, c in series if first <= t <= last]
            per = math.nan
            if len(inside) >= 2:
                (ta, ca), (tb, cb) = inside[0], inside[-1]
                ticks = sum(1 for t in times if ta < t <= tb)
                if ticks > 0:
                    per = (cb - ca) / ticks * 1e3
            cpus, rsss, privs, psss, threads = by_role.setdefault(role, ([], [], [], [], []))
            cpus.append(per)
            rsss.append(rss)
            privs.append(self.private.get(pid, math.nan))
            psss.append(self.pss.get(pid, math.nan))
            threads.append(self.threads.get(pid, 0))
        out = {}
        for role, (cpus, rsss, privs, psss, threads) in by_role.items():
            ok = [c for c in cpus if not math.isnan(c)]
            out[role] = {"processes": len(cpus), "cpu_ms_per_tick": statistics.median(ok) if ok else math.nan,
                         "cpu_ms_per_tick_max": max(ok) if ok else math.nan,
                         "rss_mb_max": max((r for r in rsss if not math.isnan(r)), default=math.nan),
                         "private_mb_max": max((r for r in privs if not math.isnan(r)), default=math.nan),
                         "pss_mb_max": max((r for r in psss if not math.isnan(r)), default=math.nan),
                         "threads_max": max(threads, default=0)}
        return out


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)  # every waited-for descendant, grandchildren included
    return ru.ru_utime + ru.ru_stime


def run_sampled(argv: list[str], log_path: Path, timeout: float) -> tuple[int, ProcSampler]:
    """Run a launcher (``argv``) to its end, its output to ``log_path``, while a ProcSampler reads it and its
    descendants from /proc; killed after ``timeout`` s (a benchmark never hangs). Its exit status and the
    sampler."""
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        with ProcSampler(proc.pid) as sampler:
            try:
                status = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                status = proc.wait()
    return status, sampler


def run_distributed_once(scenario: Path, n: int, mode: str, out: Path, timeout: float,
                         secure: bool = False) -> RunResult:
    argv = [sys.executable, "-m", "supcov.app.cli", "run", str(scenario), "--time-mode", mode, "--speed", "1",
            "--quiet", "--no-figures", "--out", str(out), "--timeout", f"{timeout:g}"] + (["--secure"] if secure else [])
    load = os.getloadavg()
    cpu0 = _children_cpu()
    t0 = time.time()
    status, sampler = run_sampled(argv, out.parent / f"{out.name}.log", timeout + 120)
    t1 = time.time()
    res = RunResult(n=n, mode=mode, status=status, wall=t1 - t0, run_dir=str(out), load=load,
                    cpu=_children_cpu() - cpu0, secure=secure)
    mcap = out / "run.mcap"
    if not mcap.exists():
        res.error = f"no recording (see {out.parent / (out.name + '.log')} and {out / 'logs'})"
        return res
    try:
        clocks, stats, res.messages = _read_run(mcap)
    except Exception as exc:  # a benchmark reports, it does not crash on one bad run
        res.error = f"cannot read {mcap}: {exc}"
        return res
    ticks = {}
    for t_ns, k, done in clocks:
        if not done:
            ticks.setdefault(k, t_ns)  # first clock of each tick
    if ticks:
        ks = sorted(ticks)
        res.ticks, res.recorded = ks[-1] - ks[0] + 1, len(ks)
        res.span = (ticks[ks[-1]] - ticks[ks[0]]) / 1e9
        res.startup = ticks[ks[0]] / 1e9 - t0
        res.shutdown = t1 - ticks[ks[-1]] / 1e9
        gaps = [(ticks[b] - ticks[a]) / 1e9 / (b - a) for a, b in zip(ks, ks[1:])]
        res.median_tick = statistics.median(gaps) if gaps else math.nan
        res.per_role = sampler.per_tick({k: t_ns / 1e9 for k, t_ns in ticks.items()})
    by_role: dict[str, int] = {}
    for s in stats.values():
        by_role[s.role] = by_role.get(s.role, 0) + s.deadline_misses
    res.misses_by_role = by_role
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
        res.deadline_misses = int(summary.get("deadline_misses", 0))
        res.dropped = int(summary.get("dropped_messages", 0))
        # A supervisor still busy when the run ends sees its agents' tokens go as they exit and reports them
        # lost at the final time: that is shutdown, not a loss during the run.
        t_end = (max(ticks) if ticks else 0) * DT - DT / 2
        lost, res.readmitted, res.lost_at_end = losses_of(summary.get("lost_agents", []), t_end)
        res.lost = list(summary.get("launcher_lost", [])) + lost
        res.failed = list(summary.get("failed", []))
    else:
        res.deadline_misses = sum(by_role.values())
        res.error = "no summary.json"
    return res


# --------------------------------------------------------------------------- in-process

def run_inprocess_once(scenario: Path, ticks: int) -> dict:
    """Ticks per second, ticks, median tick (s) and construction time (s) of ``Engine(sc).run(max_ticks=ticks)``."""
    from supcov.app.engine import Engine

    sc = load_scenario(str(scenario))
    t0 = time.perf_counter()
    engine = Engine(sc)
    build = time.perf_counter() - t0
    stamps: list[float] = []
    result = engine.run(progress=lambda t, status: stamps.append(time.perf_counter()), max_ticks=ticks)
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    return {"rate": result.ticks / result.wall_time, "ticks": result.ticks, "wall": result.wall_time,
            "median_tick": statistics.median(gaps) if gaps else math.nan, "construct": build}


# --------------------------------------------------------------------------- the bench

def _med(xs) -> float:
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    return statistics.median(xs) if xs else math.nan


def _f(x: float, spec: str) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def _lost_text(r: RunResult) -> str:
    return (f"lost {len(r.lost)}" + (f" (+{r.readmitted} re-admitted)" if r.readmitted else "")
            + (f" (+{r.lost_at_end} reported at the end)" if r.lost_at_end else ""))


def losses_of(lost_agents: list, t_end: float) -> tuple[list[str], int, int]:
    """A summary's ``lost_agents`` as (lost for good during the run, re-admitted, reported lost only at ``t_end``).

    An agent that came back is no loss of the run; one listed lost from ``t_end`` (s) on is a supervisor
    seeing its agents leave at the end.  Entries without ``spells`` (older summaries) count as never back.
    """
    lost, readmitted, at_end = [], 0, 0
    for a in lost_agents:
        spells = a.get("spells") or [{"lost": a["t"], "back": None}]
        if any(sp.get("back") is not None for sp in spells):
            readmitted += 1
        last = spells[-1]
        if last.get("back") is None:
            if last["lost"] < t_end:
                lost.append(a["agent"])
            else:
                at_end += 1
    return lost, readmitted, at_end


def default_ticks(n: int) -> int:
    """Lockstep ticks per run: 300 up to 16 agents, fewer beyond (64 agents on 2 cores are slow)."""
    return 300 if n <= 16 else max(60, 300 * 16 // n)


def _load() -> str:
    try:
        one, five, fifteen = os.getloadavg()
        return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"
    except OSError:
        return f"{os.cpu_count()} cores"


def format_tables(lock: dict[int, dict], real: dict[int, dict], repeat: int, realtime_seconds: float,
                  dense: bool, secure: dict[int, dict] | None = None,
                  per_role: dict[tuple[str, int], dict] | None = None, host_us: float | None = None) -> str:
    lines = []
    if lock:
        lines.append(f"lockstep throughput (median of {repeat} runs each; distributed: from the recording's clock log "
                     "times, startup and shutdown excluded)")
        lines.append(f"{'':>22} {'------- ticks/s (mean) -------':^33}  {'------ median tick ms ------':^30}")
        lines.append(f"{'agents':>6} {'domain':>8} {'ticks':>6} {'distributed':>12} {'in-process':>10} "
                     f"{'ratio':>9}  {'distributed':>12} {'in-process':>10} {'ratio':>6}  {'startup s':>9} "
                     f"{'shutdown s':>10} {'end-to-end s':>12} {'misses':>6} {'lost':>4}")
        for n, r in sorted(lock.items()):
            lines.append(f"{n:>6} {r['side']:>6g} m {r['ticks']:>6} {_f(r['dist_rate'], '.1f'):>12} "
                         f"{_f(r['inproc_rate'], '.1f'):>10} {_f(r['ratio'], '.3f'):>9}  "
                         f"{_f(r['dist_median_ms'], '.1f'):>12} {_f(r['inproc_median_ms'], '.2f'):>10} "
                         f"{_f(r['median_ratio'], '.1f'):>6}  {_f(r['startup'], '.1f'):>9} "
                         f"{_f(r['shutdown'], '.1f'):>10} {_f(r['wall'], '.1f'):>12} {r['misses']:>6} {r['lost']:>4}")
        lines.append("  ratio (ticks/s) = distributed / in-process; ratio (median tick) = distributed / in-process "
                     "time; misses, lost: worst run")
    if real:
        lines.append("")
        lines.append(f"realtime at 20 Hz (dt = {DT} s, --speed 1), {realtime_seconds:g} s simulated, one run each; "
                     "misses = summary deadline_misses")
        lines.append(f"{'agents':>6} {'ticks':>6} {'achieved Hz':>11} {'of 20 Hz':>8} {'wall s':>7} {'misses':>7} "
                     f"{'misses/s':>8} {'late cmd %':>10}  {'misses by role':<28} {'startup s':>9} {'lost':>4} "
                     f"{'unrecorded':>10}")
        for n, r in sorted(real.items()):
            roles = " ".join(f"{k}={v}" for k, v in sorted(r["by_role"].items()) if v) or "—"
            lines.append(f"{n:>6} {r['ticks']:>6} {_f(r['rate'], '.2f'):>11} {_f(r['fraction'], '.1%'):>8} "
                         f"{_f(r['span'], '.1f'):>7} {r['misses']:>7} {_f(r['per_second'], '.1f'):>8} "
                         f"{_f(r['late_pct'], '.1%'):>10}  {roles:<28} {_f(r['startup'], '.1f'):>9} {r['lost']:>4} "
                         f"{r['unrecorded']:>10}")
        lines.append("  world: one miss per live agent whose cmd(k) had not arrived when period k ended, plus one per "
                     "period the world overran; supervisor: its own overruns; late cmd % = world misses / (ticks·N);\n"
                     "  unrecorded = clock ticks absent from the recording (the recorder missed them)")
    counted = [(mode, n, r["messages"]) for mode, rows in (("lockstep", lock), ("realtime", real))
               for n, r in sorted(rows.items()) if r.get("messages")]
    if counted:
        lines.append("")
        lines.append("messages per tick, from the recording: published = every message of the run (the recorder "
                     "receives each); per kind = what one process of it receives (mean over the kind)")
        lines.append(f"{'mode':<8} {'agents':>6} {'published':>9} {'agent':>6} {'world':>6} {'supervisor':>10}")
        for mode, n, m in counted:
            lines.append(f"{mode:<8} {n:>6} {_f(m.get('published', math.nan), '.1f'):>9} "
                         f"{_f(m.get('agent', math.nan), '.2f'):>6} {_f(m.get('world', math.nan), '.1f'):>6} "
                         f"{_f(m.get('supervisor', math.nan), '.1f'):>10}")
    if per_role:
        lines.append("")
        lines.append("CPU and memory per process kind (read from /proc every 0.25 s; CPU = user + system of all its "
                     "threads between the first and the last tick, per tick; lockstep: median over the runs)")
        lines.append(f"{'run':>14} {'kind':<10} {'count':>5} {'CPU ms/tick':>11} {'max':>6} {'CPU % of a core':>15} "
                     f"{'peak RSS MB':>11} {'private MB':>10} {'PSS MB':>6} {'threads':>7}")
        for (mode, n), roles in sorted(per_role.items(), key=lambda x: (x[0][0], x[0][1])):
            rate = roles.get("_rate", math.nan)
            for role in ("agent", "world", "supervisor", "recorder", "launcher", "forkserver", "view"):
                v = roles.get(role)
                if not v:
                    continue
                core = v["cpu_ms_per_tick"] * rate / 1e3 if rate == rate else math.nan
                lines.append(f"{f'{mode} N={n}':>14} {role:<10} {v['processes']:>5} "
                             f"{_f(v['cpu_ms_per_tick'], '.2f'):>11} {_f(v['cpu_ms_per_tick_max'], '.2f'):>6} "
                             f"{_f(core, '.0%'):>15} {_f(v['rss_mb_max'], '.0f'):>11} "
                             f"{_f(v['private_mb_max'], '.0f'):>10} {_f(v.get('pss_mb_max', math.nan), '.0f'):>6} "
                             f"{v.get('threads_max', 0):>7}")
        lines.append("  launcher = `supcov run` with the Zenoh router it hosts; CPU % of a core at the run's tick rate; "
                     "private = memory no other process shares (RSS counts the shared libraries in every process); PSS = private plus "
                     "each shared page divided by the processes sharing it (a kind's: its largest process); forkserver = "
                     "the process the launcher forks the others from (idle after startup); threads = the most "
                     "one process of the kind had at once")
    if secure:
        lines.append("")
        lines.append(f"secure (--secure: mutual TLS + ACL) against plain TCP, lockstep, median of {repeat} pairs each; "
                     "CPU = whole run, every process")
        lines.append(f"{'agents':>6} {'ticks':>6} {'plain ticks/s':>13} {'secure ticks/s':>14} {'ratio':>6}  "
                     f"{'plain CPU s':>11} {'secure CPU s':>12} {'ratio':>6}  {'plain startup s':>15} "
                     f"{'secure startup s':>16}")
        for n, r in sorted(secure.items()):
            lines.append(f"{n:>6} {r['ticks']:>6} {_f(r['plain_rate'], '.1f'):>13} {_f(r['secure_rate'], '.1f'):>14} "
                         f"{_f(r['rate_ratio'], '.3f'):>6}  {_f(r['plain_cpu'], '.1f'):>11} "
                         f"{_f(r['secure_cpu'], '.1f'):>12} {_f(r['cpu_ratio'], '.3f'):>6}  "
                         f"{_f(r['plain_startup'], '.1f'):>15} {_f(r['secure_startup'], '.1f'):>16}")
        lines.append("  ratio = secure / plain")
    host = f"host reference (np.exp, 33×33) {host_us:.2f} µs; " if host_us else ""
    lines.append(f"(domain {'kept at 40 m (dense)' if dense else 'side 40·√(N/4) m'}, cell 0.25 m; {host}{_load()})")
    return "\n".join(lines)


def _lockstep_row(n: int, k: int, dist: list[RunResult], inproc: list[dict], dense: bool) -> dict:
    d, i = _med(r.rate for r in dist), _med(x["rate"] for x in inproc)
    dm, im = _med(r.median_tick for r in dist) * 1e3, _med(x["median_tick"] for x in inproc) * 1e3
    return {"side": BASE_SIDE * (1.0 if dense else math.sqrt(n / BASE_AGENTS)), "ticks": k + 1, "dist_rate": d,
            "inproc_rate": i, "ratio": d / i if i else math.nan, "dist_median_ms": dm, "inproc_median_ms": im,
            "median_ratio": dm / im if im else math.nan, "startup": _med(r.startup for r in dist),
            "shutdown": _med(r.shutdown for r in dist), "wall": _med(r.wall for r in dist),
            "misses": max(r.deadline_misses for r in dist), "lost": max(len(r.lost) for r in dist),
            "unrecorded": max(r.missing for r in dist), "messages": _med_messages(dist)}


def _med_messages(runs: list[RunResult]) -> dict:
    """Messages per tick (see :func:`message_counts`), median over the runs that have them."""
    names = {name for r in runs for name in r.messages}
    return {name: _med(r.messages[name] for r in runs if name in r.messages) for name in sorted(names)}


def _merge_roles(runs: list[RunResult]) -> dict:
    """Per process kind over several runs: median CPU ms per tick, the largest max and memory; ``_rate``: median ticks/s."""
    out: dict = {"_rate": _med(r.rate for r in runs)}
    for role in {role for r in runs for role in r.per_role}:
        vs = [r.per_role[role] for r in runs if role in r.per_role]
        out[role] = {"processes": max(v["processes"] for v in vs),
                     "cpu_ms_per_tick": _med(v["cpu_ms_per_tick"] for v in vs),
                     "cpu_ms_per_tick_max": max((v["cpu_ms_per_tick_max"] for v in vs
                                                 if not math.isnan(v["cpu_ms_per_tick_max"])), default=math.nan),
                     "rss_mb_max": max((v["rss_mb_max"] for v in vs if not math.isnan(v["rss_mb_max"])),
                                       default=math.nan),
                     "private_mb_max": max((v["private_mb_max"] for v in vs if not math.isnan(v["private_mb_max"])),
                                           default=math.nan),
                     "pss_mb_max": max((v.get("pss_mb_max", math.nan) for v in vs
                                        if not math.isnan(v.get("pss_mb_max", math.nan))), default=math.nan),
                     "threads_max": max((v.get("threads_max", 0) for v in vs), default=0)}
    return out


def run_distributed_bench(agents: list[int] | None = None, repeat: int = 2, realtime_seconds: float = 20.0,
                          realtime_agents: list[int] | None = None, ticks: int | None = None,
                          out: str | None = None, dense: bool = False, timeout: float = 1800.0,
                          keep: str | None = None, lockstep: bool = True, realtime: bool = True,
                          secure_agents: list[int] | None = None, secure: bool = True) -> int:
    """Run the bench and print its tables; returns 0, or 1 when a run failed (the table still shows it)."""
    agents = list(agents or DEFAULT_AGENTS) if lockstep else []
    realtime_agents = list(realtime_agents or REALTIME_AGENTS) if realtime else []
    secure_agents = list(secure_agents or SECURE_AGENTS) if secure else []
    if repeat < 1 or not realtime_seconds > 0 or any(n < 1 for n in agents + realtime_agents + secure_agents) \
            or (ticks is not None and ticks < 2):
        raise SystemExit("supcov bench distributed: need --repeat ≥ 1, --realtime-seconds > 0, --agents ≥ 1, "
                         "--ticks ≥ 2")
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="supcov-bench-distributed-"))
    work.mkdir(parents=True, exist_ok=True)
    lock_plan = {n: ticks or default_ticks(n) for n in agents}
    secure_plan = {n: ticks or default_ticks(n) for n in secure_agents}
    real_ticks = int(round(realtime_seconds / DT))
    paths = {("lockstep", n): write_scenario(work, n, k, dense=dense, tag="lockstep") for n, k in lock_plan.items()}
    paths |= {("realtime", n): write_scenario(work, n, real_ticks, dense=dense, tag="realtime")
              for n in realtime_agents}
    paths |= {("secure", n): write_scenario(work, n, k, dense=dense, tag="secure") for n, k in secure_plan.items()}
    print(f"bench distributed: lockstep {lock_plan or 'skipped'} (agents: ticks) × {repeat} repetitions, realtime "
          f"{realtime_agents or 'skipped'} agents × {realtime_seconds:g} s; scenarios and runs in {work}; {_load()}",
          file=sys.stderr)
    from supcov.app.bench_speed import host_reference_us

    host_us = host_reference_us()
    start = time.perf_counter()
    raw: list[dict] = []
    lock: dict[int, dict] = {}
    per_role: dict[tuple[str, int], dict] = {}
    bad = False
    for n, k in lock_plan.items():
        path = paths[("lockstep", n)]
        dist: list[RunResult] = []
        inproc: list[dict] = []
        for rep in range(repeat):
            r = run_distributed_once(path, n, "lockstep", work / f"lockstep-n{n}-r{rep}", timeout)
            dist.append(r)
            raw.append({"kind": "lockstep-distributed", **asdict(r), "rate": r.rate})
            ok = r.status in (0, 1) and not r.failed and not r.error and r.ticks == k + 1
            bad |= not ok
            print(f"  lockstep N={n:<3} rep {rep}: distributed {_f(r.rate, '.1f')} ticks/s over {r.ticks} ticks "
                  f"(median tick {_f(r.median_tick * 1e3, '.1f')} ms), startup {_f(r.startup, '.1f')} s, wall "
                  f"{r.wall:.1f} s, {_lost_text(r)}, status {r.status}, load {r.load[0]:.1f}"
                  f"{f', {r.missing} clocks missing from the recording' if r.missing else ''}"
                  f"{'' if ok else ' FAILED ' + (r.error or str(r.failed or '') or f'{r.ticks} ticks')}",
                  file=sys.stderr)
            load = os.getloadavg()
            x = run_inprocess_once(path, k + 1)  # the world runs ticks 0 … k
            inproc.append(x)
            raw.append({"kind": "lockstep-inprocess", "n": n, **x, "load": load})
            print(f"  lockstep N={n:<3} rep {rep}: in-process  {x['rate']:.1f} ticks/s over {x['ticks']} ticks "
                  f"(median tick {x['median_tick'] * 1e3:.2f} ms), load {load[0]:.1f}", file=sys.stderr)
        lock[n] = _lockstep_row(n, k, dist, inproc, dense)
        per_role[("lockstep", n)] = _merge_roles(dist)
    real: dict[int, dict] = {}
    for n in realtime_agents:
        path = paths[("realtime", n)]
        r = run_distributed_once(path, n, "realtime", work / f"realtime-n{n}", timeout)
        raw.append({"kind": "realtime", **asdict(r), "rate": r.rate})
        ok = r.status in (0, 1) and not r.failed and not r.error and r.ticks > 1
        bad |= not ok
        print(f"  realtime N={n:<3}: {_f(r.rate, '.2f')} Hz over {r.ticks} ticks, {r.deadline_misses} misses, "
              f"startup {_f(r.startup, '.1f')} s, {_lost_text(r)}, status {r.status}, load {r.load[0]:.1f}"
              f"{f', {r.missing} clocks missing from the recording' if r.missing else ''}"
              f"{'' if ok else ' FAILED ' + (r.error or str(r.failed or ''))}", file=sys.stderr)
        per_role[("realtime", n)] = _merge_roles([r])
        world_misses = r.misses_by_role.get("world", 0)
        real[n] = {"ticks": r.ticks, "rate": r.rate, "fraction": r.rate * DT, "span": r.span,
                   "misses": r.deadline_misses, "per_second": r.deadline_misses / r.span if r.span > 0 else math.nan,
                   "late_pct": world_misses / (r.ticks * n) if r.ticks else math.nan, "by_role": r.misses_by_role,
                   "startup": r.startup, "lost": len(r.lost), "unrecorded": r.missing, "messages": r.messages}
    sec: dict[int, dict] = {}
    for n, k in secure_plan.items():
        runs: dict[bool, list[RunResult]] = {False: [], True: []}
        for rep in range(repeat):
            for is_secure in (False, True):  # alternating, so a change of machine load hits both alike
                tag = "secure" if is_secure else "plain"
                r = run_distributed_once(paths[("secure", n)], n, "lockstep", work / f"{tag}-n{n}-r{rep}", timeout,
                                         secure=is_secure)
                runs[is_secure].append(r)
                raw.append({"kind": f"lockstep-{tag}", **asdict(r), "rate": r.rate})
                ok = r.status in (0, 1) and not r.failed and not r.error and r.ticks == k + 1
                bad |= not ok
                print(f"  {tag:<6} N={n:<3} rep {rep}: {_f(r.rate, '.1f')} ticks/s over {r.ticks} ticks, CPU "
                      f"{r.cpu:.1f} s, startup {_f(r.startup, '.1f')} s, wall {r.wall:.1f} s, status {r.status}, "
                      f"load {r.load[0]:.1f}{'' if ok else ' FAILED ' + (r.error or str(r.failed or ''))}",
                      file=sys.stderr)
        p_rate, s_rate = _med(r.rate for r in runs[False]), _med(r.rate for r in runs[True])
        p_cpu, s_cpu = _med(r.cpu for r in runs[False]), _med(r.cpu for r in runs[True])
        sec[n] = {"ticks": k + 1, "plain_rate": p_rate, "secure_rate": s_rate,
                  "rate_ratio": s_rate / p_rate if p_rate else math.nan, "plain_cpu": p_cpu, "secure_cpu": s_cpu,
                  "cpu_ratio": s_cpu / p_cpu if p_cpu else math.nan,
                  "plain_startup": _med(r.startup for r in runs[False]),
                  "secure_startup": _med(r.startup for r in runs[True])}
    print(format_tables(lock, real, repeat, realtime_seconds, dense, sec, per_role, host_us))
    if keep or bad:
        print(f"({time.perf_counter() - start:.0f} s wall; run folders in {work})")
    else:
        shutil.rmtree(work, ignore_errors=True)
        print(f"({time.perf_counter() - start:.0f} s wall)")
    if out:
        Path(out).write_text(json.dumps({"lockstep": {str(n): v for n, v in lock.items()},
                                         "per_role": {f"{m}-{n}": v for (m, n), v in per_role.items()},
                                         "host_reference_us": host_us,
                                         "realtime": {str(n): v for n, v in real.items()},
                                         "secure": {str(n): v for n, v in sec.items()},
                                         "runs": raw, "repeat": repeat, "realtime_seconds": realtime_seconds,
                                         "dense": dense, "load_at_end": _load()}, indent=2, default=str) + "\n",
                             encoding="utf-8")
    return 1 if bad else 0


# --------------------------------------------------------------------------- CLI hook

def add_arguments(p, *, skip: tuple[str, ...] = ()) -> None:
    """Options of ``supcov bench distributed``.

    ``skip``: options the parser already has and that mean the same here (cli.py's ``bench`` parser has
    ``--output`` and ``--repeat``); they are then shared with the other benchmarks.
    """
    def add(flag: str, **kw) -> None:
        if flag not in skip:
            p.add_argument(flag, **kw)

    # Defaults None: `supcov bench ceiling` shares these options with its own defaults (run_from_args resolves them).
    add("--agents", type=int, nargs="+", default=None,
        help="distributed, ceiling: lockstep agent counts (default: 4 16 64)")
    add("--realtime-agents", type=int, nargs="+", default=None,
        help="distributed: realtime agent counts (default: 16 64 100); ceiling: (default: 64 100)")
    add("--repeat", type=int, default=2, help="lockstep repetitions, medians reported (default 2)")
    add("--ticks", type=int, default=None,
        help="distributed: lockstep ticks per run (default: 300 up to 16 agents, 4800/N beyond, ≥ 60)")
    add("--realtime-seconds", type=float, default=None,
        help="distributed: realtime run length, simulated = wall s (default 20); ceiling: (default 5)")
    add("--dense", action="store_true", help="distributed: keep the 40 m square for every N (crowded)")
    add("--no-lockstep", dest="lockstep", action="store_false", help="distributed, ceiling: skip the lockstep part")
    add("--no-realtime", dest="realtime", action="store_false", help="distributed, ceiling: skip the realtime part")
    add("--secure-agents", type=int, nargs="+", default=list(SECURE_AGENTS),
        help="distributed: agent counts of the secure-against-plain lockstep comparison (default: 4 16)")
    add("--no-secure", dest="secure", action="store_false", help="distributed: skip the secure-against-plain part")
    add("--keep", default=None,
        help="distributed, ceiling: keep scenarios and run folders here (default: a temp folder, removed unless a "
        "run failed)")
    add("--run-timeout", type=float, default=1800.0,
        help="distributed: --timeout of each `supcov run`, s (default 1800); ceiling: of each run, at most 600")
    if "--output" not in skip:
        add_output_file(p, help="also write the results as JSON to FILE")


def run_from_args(ns) -> int:
    rt_seconds = 20.0 if ns.realtime_seconds is None else ns.realtime_seconds
    return run_distributed_bench(agents=ns.agents, repeat=2 if ns.repeat is None else ns.repeat,
                                 realtime_seconds=rt_seconds,
                                 realtime_agents=ns.realtime_agents, ticks=ns.ticks, out=ns.output, dense=ns.dense,
                                 timeout=ns.run_timeout, keep=ns.keep, lockstep=ns.lockstep, realtime=ns.realtime,
                                 secure_agents=ns.secure_agents, secure=ns.secure)


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m supcov.app.bench_distributed",
                                description="distributed (processes over Zenoh) vs in-process lockstep throughput, "
                                "and realtime deadline misses, side by side")
    add_arguments(p)
    try:
        return run_from_args(p.parse_args(argv))
    except ScenarioError as exc:
        print(f"supcov: bad scenario: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
