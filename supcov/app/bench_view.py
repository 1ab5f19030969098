"""``supcov bench view``: the same lockstep run with and without the live view, side by side.

Each round runs one generated scenario (``supcov bench distributed``'s, N agents, a fixed
number of ticks) twice with ``supcov run``: once plain, once with ``--view PORT`` and a
Foxglove protocol client subscribed to every channel for the whole run (so the view
decodes, integrates and encodes everything it would for a user).  The rate is ticks per
second of the recorded clocks (first to last tick: startup and shutdown excluded).  Rounds
alternate the order; medians are printed.
"""

from __future__ import annotations

import asyncio
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from supcov.app.bench_distributed import _read_run, write_scenario


def _watch(port: int, result: dict, timeout: float) -> None:
    from supcov.app.foxglove_ws import capture

    try:
        cap = asyncio.run(capture(f"ws://127.0.0.1:{port}", connect_timeout=timeout, run_timeout=timeout))
        result["messages"] = len(cap.messages)
    except Exception as exc:  # noqa: BLE001 - reported in the table
        result["error"] = str(exc)


def run_once(scenario: Path, out: Path, view: bool, timeout: float) -> dict:
    from supcov.zenoh_io import free_tcp_port

    argv = [sys.executable, "-m", "supcov.app.cli", "run", str(scenario), "--quiet", "--no-figures", "--out",
            str(out), "--timeout", f"{timeout:g}"]
    watched: dict = {}
    client = None
    if view:
        port = free_tcp_port()
        argv += ["--view", str(port)]
        client = threading.Thread(target=_watch, args=(port, watched, timeout + 60), daemon=True)
        client.start()
    t0 = time.time()
    with open(out.parent / f"{out.name}.log", "wb") as log:
        status = subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                timeout=timeout + 120).returncode
    if client is not None:
        client.join(timeout=30)
    res = {"status": status, "wall": time.time() - t0, "rate": float("nan"), **watched}
    if (out / "run.mcap").exists():
        clocks, _, _ = _read_run(out / "run.mcap")
        ticks: dict[int, int] = {}
        for t_ns, k, done in clocks:
            if not done:
                ticks.setdefault(k, t_ns)
        if len(ticks) > 1:
            ks = sorted(ticks)
            res["rate"] = (ks[-1] - ks[0]) / ((ticks[ks[-1]] - ticks[ks[0]]) / 1e9)
    return res


def run_view_bench(agents: list[int], ticks: int, repeat: int, timeout: float = 900.0) -> int:
    print(f"supcov bench view: lockstep `supcov run` of {ticks} ticks, without and with --view (a client "
          f"subscribed to every channel), {repeat} rounds, medians")
    print(f"{'agents':>6} {'ticks/s plain':>14} {'ticks/s view':>13} {'ratio':>6} {'view msgs':>10}")
    bad = 0
    with tempfile.TemporaryDirectory(prefix="supcov-bench-view-") as tmp:
        work = Path(tmp)
        for n in agents:
            sc = write_scenario(work, n, ticks, dense=False, tag="view")
            plain, viewed, msgs = [], [], []
            for r in range(repeat):
                for view in ((False, True) if r % 2 == 0 else (True, False)):
                    res = run_once(sc, work / f"n{n}-r{r}-{'view' if view else 'plain'}", view, timeout)
                    if res["status"] not in (0, 1) or res["rate"] != res["rate"] or res.get("error"):
                        bad += 1
                        print(f"  run failed: {res}", file=sys.stderr)
                        continue
                    (viewed if view else plain).append(res["rate"])
                    if view:
                        msgs.append(res.get("messages", 0))
            if plain and viewed:
                p, v = statistics.median(plain), statistics.median(viewed)
                print(f"{n:>6} {p:>14.1f} {v:>13.1f} {v / p:>6.2f} {int(statistics.median(msgs)):>10}")
    return 1 if bad else 0
