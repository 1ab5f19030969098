"""``supcov bench restart``: what the durable state for restarts costs.

The same lockstep ``supcov run`` of a scenario (``default`` by default, cut to ``--ticks``)
with ``--restart`` (every process keeps its checkpoint) and ``--no-restart`` (none),
alternating, ``--repeat`` rounds.  Printed side by side: the lockstep rate, from the
recording's clock log times (startup excluded), and what each role's own log says it wrote
(checkpoint size, time per write, journal bytes, time per tick), as medians.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import msgpack

from supcov.keys import Keys
from supcov.mcap_io import read_records
from supcov.scenario import load_scenario, resolve_scenario_path

_COST = re.compile(r"checkpoints: (\d+) checkpoints, last (\d+) bytes, ([0-9.]+) ms per write, ([0-9.]+) ms in all"
                   r"(?:; journal (\d+) records, (\d+) bytes, ([0-9.]+) ms in all)?"
                   r"(?:; ([0-9.]+) ms per tick over (\d+) ticks)?")


def cut_scenario(name: str, ticks: int, folder: Path) -> Path:
    """The scenario with t_max = ticks · dt (and a goal it cannot reach first), written to ``folder``."""
    path = resolve_scenario_path(name)
    sc = load_scenario(str(path))
    text = path.read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^t_max = .*$", f"t_max = {ticks * sc.run.dt:.6g}", text)
    text, m = re.subn(r"(?m)^goal = .*$", "goal = 1.0", text)
    if n != 1 or m != 1:
        raise SystemExit(f"supcov bench restart: cannot set t_max and goal in {path}")
    out = folder / f"{sc.name}-{ticks}.toml"
    out.write_text(text, encoding="utf-8")
    return out


def _rate(run_dir: Path) -> float:
    """Lockstep ticks per second from the first to the last clock's log time."""
    info = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    keys = Keys(run=info["run_id"], root=info["root"])
    first: dict[int, int] = {}
    for r in read_records(run_dir / "run.mcap", keys=[keys.clock()]):
        k = msgpack.unpackb(r.payload, raw=False).get("k")
        if isinstance(k, int):
            first.setdefault(k, r.log_time_ns)
    ks = sorted(first)
    if len(ks) < 2:
        return float("nan")
    return (ks[-1] - ks[0]) / ((first[ks[-1]] - first[ks[0]]) / 1e9)


def _costs(run_dir: Path) -> dict[str, list[dict]]:
    """role → what each of its processes' logs says it wrote."""
    out: dict[str, list[dict]] = {}
    for log in sorted((run_dir / "logs").glob("*.log")):
        role = log.stem.split("-")[0]
        for line in log.read_text(encoding="utf-8", errors="replace").splitlines():
            m = _COST.search(line)
            if m:
                g = m.groups()
                out.setdefault(role, []).append({
                    "writes": int(g[0]), "size": int(g[1]), "ms_write": float(g[2]),
                    "journal_bytes": int(g[5]) if g[5] else 0,
                    "ms_tick": float(g[7]) if g[7] else float("nan"), "ticks": int(g[8]) if g[8] else 0})
    return out


def _one(scenario: Path, out: Path, restart: bool, timeout: float) -> tuple[float, dict]:
    argv = [sys.executable, "-m", "supcov.app.cli", "run", str(scenario), "--quiet", "--no-figures", "--out", str(out),
            "--timeout", f"{timeout:g}"] + (["--restart"] if restart else ["--no-restart"])
    with open(out.parent / f"{out.name}.log", "wb") as fh:
        subprocess.run(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, timeout=timeout + 120)
    mcap = out / "run.mcap"
    return (_rate(out) if mcap.exists() else float("nan")), _costs(out)


def _med(xs) -> float:
    xs = [x for x in xs if x == x]
    return statistics.median(xs) if xs else float("nan")


def run_restart_bench(scenario: str = "default", ticks: int = 600, repeat: int = 3, timeout: float = 600) -> int:
    with tempfile.TemporaryDirectory(prefix="supcov-bench-restart-") as tmp:
        folder = Path(tmp)
        path = cut_scenario(scenario, ticks, folder)
        rates: dict[bool, list[float]] = {True: [], False: []}
        costs: dict[str, list[dict]] = {}
        for i in range(repeat):
            for restart in ((True, False) if i % 2 == 0 else (False, True)):
                rate, c = _one(path, folder / f"run-{i}-{'restart' if restart else 'plain'}", restart, timeout)
                rates[restart].append(rate)
                if restart:
                    for role, rows in c.items():
                        costs.setdefault(role, []).extend(rows)
        load = os.getloadavg()
    print(f"supcov bench restart: {scenario} cut to {ticks} ticks, lockstep, {repeat} rounds alternating "
          f"(load average {load[0]:.1f} at the end)")
    plain, kept = _med(rates[False]), _med(rates[True])
    print(f"  ticks/s  --no-restart {plain:8.1f}   --restart {kept:8.1f}   ratio {kept / plain:.3f}")
    print("  role        checkpoints  size (bytes)  ms per write  journal bytes/tick  ms per tick (writes + journal)")
    for role in ("world", "supervisor", "agent"):
        rows = costs.get(role, [])
        if not rows:
            continue
        jb = _med([r["journal_bytes"] / r["ticks"] for r in rows if r["ticks"]])
        print(f"  {role:<11} {_med([r['writes'] for r in rows]):11.0f}  {_med([r['size'] for r in rows]):12.0f}  "
              f"{_med([r['ms_write'] for r in rows]):12.3f}  {jb:18.0f}  {_med([r['ms_tick'] for r in rows]):12.4f}")
    return 0
