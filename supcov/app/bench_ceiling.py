"""``supcov bench ceiling``: a real run beside the same processes doing nothing but its message pattern.

For each agent count N, on ``supcov bench distributed``'s scenarios (the 40·√(N/4) m square), one
measurement is three kinds of run, in this order, on the same scenario file:

* **real**: ``supcov run`` as ``supcov bench distributed`` runs it (its figures the same way: ticks/s
  from the recording's clock log times, CPU per tick and memory of every process from /proc);
* **null** and **codec** (:mod:`supcov.app.ceiling`): a launcher hosting the router, a fork server,
  recorder, supervisor, N agents and world with the real run's keys, subscriptions, publishers,
  wake-ups and payloads (taken from the real run's recording), whose roles only exchange the real
  run's messages per tick; ``codec`` decodes and validates every message received and encodes every
  one sent with the real codec.  Ticks/s from the clocks' arrival times at the recorder; CPU per
  tick measured by each process itself (``time.process_time``, every thread, between its first and
  last tick); memory from /proc as for the real run.

Each ceiling run's message pattern is checked against the real run's recording: in lockstep, every
process must have sent and received exactly as many messages on every key (stats reports aside: one a
wall second) as the real run's processes did — the distinct messages the recording holds on the keys
that process reads in the run's access plan; in realtime, the world's clocks and states must match
exactly and nobody may have missed a message the recorder got.  A run that fails the check is
printed FAILED and the bench exits 1.

Nothing runs concurrently with a measured run; the load average is printed with each run.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import msgpack

from supcov.app.bench_distributed import (DT, _f, _load, _med, run_distributed_once, run_sampled, write_scenario)
from supcov.app.ceiling import VARIANTS, templates_from_recording

LOCKSTEP_AGENTS = (4, 16, 64)
REALTIME_AGENTS = (64, 100)
REALTIME_SECONDS = 5.0
KINDS = ("agent", "world", "supervisor", "recorder", "launcher")


def default_ticks(n: int) -> int:
    """Lockstep ticks per run: 300 up to 4 agents, fewer beyond (at least 60), so the default bench stays short."""
    return 300 if n <= 4 else max(60, 3200 // n)


# --------------------------------------------------------------------------- the plan of a ceiling run

def ceiling_plan(sc, run_dir: Path, scenario: Path, templates: Path, mode: str, variant: str, ticks: int) -> dict:
    """What every process of a ceiling run is told: run id, keys, variant, and per process (by its identity in
    the run's access plan) the keys it puts and reads, as the real processes do."""
    from supcov.keys import DEFAULT_ROOT, Keys
    from supcov.node import NODE_LEASE_MS, agent_name, supervisor_name
    from supcov.security.acl import plan, team_sizes

    if len(sc.teams) != 1:
        raise SystemExit("supcov bench ceiling: scenarios of one team only")
    run_id = f"ceiling-{secrets.token_hex(3)}"
    keys = Keys(run=run_id, root=DEFAULT_ROOT)
    rights = plan(team_sizes(sc), keys)
    procs: dict[str, dict] = {}
    # The real launcher's start order: recorder, supervisors, agents, world (the launcher's own session last).
    team = sc.teams[0].name
    order = ["recorder", f"supervisor-{team}", *(f"agent-{team}-{i}" for i in range(sc.teams[0].size)), "world"]
    nodes = {"recorder": "recorder", f"supervisor-{team}": supervisor_name(team), "world": "world",
             **{f"agent-{team}-{i}": agent_name(team, i) for i in range(sc.teams[0].size)}}
    for ident in order:
        r = rights[ident]
        node = nodes[ident]
        role, _, name = node.partition("/")
        procs[ident] = {"node": node, "publishes": list(r.publishes), "reads": list(r.reads),
                        "stats": keys.stats(role, name)}
    procs["launcher"] = {"node": "launcher", "publishes": [], "reads": list(rights["launcher"].reads), "stats": ""}
    alive = ["recorder", supervisor_name(team), *(agent_name(team, i) for i in range(sc.teams[0].size))]
    return {"run_id": run_id, "root": keys.root, "mode": mode, "variant": variant, "dt": sc.run.dt, "speed": 1.0,
            "ticks": ticks, "scenario": str(scenario), "templates": str(templates), "run_dir": str(run_dir),
            "lease_ms": NODE_LEASE_MS, "startup_timeout": 60.0 + 2.0 * (sc.n_agents + 1), "processes": procs,
            "alive": alive, "supervisor_waits": {f"supervisor-{team}": alive[:1] + alive[2:]}}


# --------------------------------------------------------------------------- one ceiling run

def run_ceiling_once(scenario: Path, sc, mode: str, variant: str, ticks: int, templates: Path, run_dir: Path,
                     timeout: float) -> dict:
    """One ceiling run; its figures, the counts of every process and any error."""
    run_dir.mkdir(parents=True, exist_ok=True)
    plan = ceiling_plan(sc, run_dir, scenario, templates, mode, variant, ticks)
    plan_path = run_dir / "plan.json"
    plan_path.write_text(json.dumps(plan), encoding="utf-8")
    argv = [sys.executable, "-m", "supcov.app.ceiling", str(plan_path), f"{timeout:g}"]
    load = os.getloadavg()
    t0 = time.time()
    status, sampler = run_sampled(argv, run_dir / "launcher.log", timeout + 60)
    res = {"mode": mode, "variant": variant, "n": sc.n_agents, "ticks_planned": ticks, "status": status,
           "wall": time.time() - t0, "load": load, "run_dir": str(run_dir), "error": ""}
    counts = {}
    for path in sorted((run_dir / "counts").glob("*.json")) if (run_dir / "counts").is_dir() else []:
        counts[path.stem] = json.loads(path.read_text(encoding="utf-8"))
    res["counts"] = counts
    if status != 0 or set(counts) != set(plan["processes"]):
        missing = sorted(set(plan["processes"]) - set(counts))
        res["error"] = (f"status {status}" + (f", no counts from {', '.join(missing[:4])}"
                                              f"{' …' if len(missing) > 4 else ''}" if missing else "")
                        + f" (logs in {run_dir / 'logs'})")
        return res
    times = counts["recorder"].get("clock_times", [])[:ticks]   # the last clock (done) left out
    res["ticks"] = len(times)
    res["span"] = times[-1] - times[0] if len(times) > 1 else math.nan
    res["rate"] = (len(times) - 1) / res["span"] if len(times) > 1 and res["span"] > 0 else math.nan
    res["startup"] = times[0] - t0 if times else math.nan
    res["misses"] = sum(c.get("misses", 0) for c in counts.values())
    res["decode_errors"] = sum(c.get("decode_errors", 0) for c in counts.values())
    world_misses = counts["world"].get("misses", 0)
    res["late_pct"] = world_misses / (len(times) * sc.n_agents) if times else math.nan
    sampled = sampler.per_tick({k: t for k, t in enumerate(times)})
    res["per_role"] = ceiling_per_role(counts, sampled)
    return res


def _kind(ident: str) -> str:
    return ident.split("-", 1)[0]


def ceiling_per_role(counts: dict[str, dict], sampled: dict[str, dict]) -> dict[str, dict]:
    """Per process kind: median and max CPU ms per tick as the processes measured it, and the memory sampled."""
    by: dict[str, list[float]] = {}
    for ident, c in counts.items():
        v = c.get("cpu_ms_per_tick")
        by.setdefault(_kind(ident), []).append(math.nan if v is None else float(v))
    out = {}
    for kind, vs in by.items():
        ok = [v for v in vs if not math.isnan(v)]
        mem = sampled.get(kind, {})
        out[kind] = {"processes": len(vs), "cpu_ms_per_tick": statistics.median(ok) if ok else math.nan,
                     "cpu_ms_per_tick_max": max(ok) if ok else math.nan,
                     "rss_mb_max": mem.get("rss_mb_max", math.nan), "private_mb_max": mem.get("private_mb_max", math.nan),
                     "pss_mb_max": mem.get("pss_mb_max", math.nan)}
    return out


# --------------------------------------------------------------------------- the message pattern against the real run

def _is_stats(rel: str) -> bool:
    return rel.startswith("stats/")


def pattern_problems(real: dict[str, int], plan: dict, counts: dict[str, dict], mode: str) -> list[str]:
    """What a ceiling run's processes sent and received that the real run's did not (empty: the same pattern).

    ``real``: distinct messages per key of the real run's recording, keyed below the run prefix; ``plan``: the
    ceiling run's plan (the keys each process reads); ``counts``: every ceiling process's counts.  Stats
    reports (one a wall second) are left out.  Lockstep: every key's count sent, and received by every
    process that reads it, equals the real one.  Realtime (the agents answer only their newest state, so
    poses and guidance depend on timing): the world's clocks and states equal the real ones and reached
    every reader, and the recorder got every message put.  Both: every agent answered each state it
    received with a pose, but those superseded before it answered.
    """
    prefix = f"{plan['root']}/{plan['run_id']}/"
    rel = (lambda key: key[len(prefix):])
    problems = []
    sent: dict[str, int] = {}
    for ident, c in counts.items():
        for key, n in c.get("sent", {}).items():
            sent[rel(key)] = sent.get(rel(key), 0) + n
    every = {r for r in real if not _is_stats(r)} | {r for r in sent if not _is_stats(r)}
    recorded = {rel(k): n for k, n in counts.get("recorder", {}).get("received", {}).items()}
    exact = set(every) if mode == "lockstep" else {r for r in every if r == "world/clock" or r.endswith("/state")}
    for r in sorted(every):
        if r in exact and sent.get(r, 0) != real.get(r, 0):
            problems.append(f"{r}: {sent.get(r, 0)} sent, the real run {real.get(r, 0)}")
        if recorded.get(r, 0) != sent.get(r, 0):
            problems.append(f"{r}: the recorder got {recorded.get(r, 0)} of {sent.get(r, 0)} sent")
    for ident, proc in plan["processes"].items():
        got = {rel(k): n for k, n in counts.get(ident, {}).get("received", {}).items()}
        reads = set(every) if ident == "recorder" else {rel(k) for k in proc["reads"]} - {r for r in every if _is_stats(r)}
        for r in sorted(reads):
            # Realtime, a process may end before the last messages of others reach it (the world does not wait
            # for the poses of its last tick): only the world's clocks and states, which everyone has before the
            # last clock, and what the recorder (the last to go) got are exact.
            if _is_stats(r) or (mode != "lockstep" and ident != "recorder" and r not in exact):
                continue
            want = real.get(r, 0) if r in exact else sent.get(r, 0)
            # The world reads its own clock (to notice foreign ones) and ends right after its last one, done:
            # that one may not come back before it exits, in a real run as here; in realtime, where its own
            # clock is taken once a period, neither may the last few of an overloaded world.
            if ident == "world" and r == "world/clock" and (got.get(r, 0) == want - 1 or mode != "lockstep"):
                continue
            # The world starts last (it waits for everyone's token, the supervisor only for its agents' and the
            # recorder's): the supervisor's first status (of tick −1) may go out before the world reads its key.
            if ident == "world" and r.endswith("/status") and got.get(r, 0) == want - 1:
                continue
            if got.get(r, 0) != want:
                problems.append(f"{ident} received {got.get(r, 0)} on {r}, expected {want}")
    for ident, c in counts.items():
        if _kind(ident) == "agent":
            # One pose for every state it received, but those a newer state superseded before it answered.
            states = sum(n for k, n in c.get("received", {}).items() if k.endswith("/state"))
            poses = sum(n for k, n in c.get("sent", {}).items() if k.endswith("/pose"))
            if poses + c.get("superseded", 0) != states:
                problems.append(f"{ident} answered {poses} of {states} states ({c.get('superseded', 0)} superseded)")
    return problems


def ceiling_messages(counts: dict[str, dict], ticks: int) -> dict[str, float]:
    """Messages per tick of a ceiling run, as :func:`supcov.app.bench_distributed.message_counts` gives a real
    run's: ``published`` (every message put, stats included) and what one process of each kind receives."""
    if ticks < 1:
        return {}
    out = {"published": sum(sum(c.get("sent", {}).values()) for c in counts.values()) / ticks}
    for kind in ("agent", "world", "supervisor"):
        vs = [sum(c.get("received", {}).values()) / ticks for i, c in counts.items() if _kind(i) == kind]
        if vs:
            out[kind] = statistics.fmean(vs)
    return out


# --------------------------------------------------------------------------- the bench

def _cpu_sum(per_role: dict, n: int) -> float:
    """CPU ms of the whole run per tick: N agents and one of every other kind (the fork server idles)."""
    total = 0.0
    for kind in KINDS:
        v = per_role.get(kind, {}).get("cpu_ms_per_tick", math.nan)
        if math.isnan(v):
            return math.nan
        total += v * (n if kind == "agent" else 1)
    return total


def _real_summary(r, n: int) -> dict:
    per_role = {k: v for k, v in r.per_role.items() if not k.startswith("_")}
    world = r.misses_by_role.get("world", 0)
    return {"variant": "real", "n": n, "rate": r.rate, "ticks": r.ticks, "misses": r.deadline_misses,
            "late_pct": world / (r.ticks * n) if r.ticks else math.nan, "startup": r.startup, "per_role": per_role,
            "messages": r.messages, "status": r.status, "error": r.error or (", ".join(r.failed) if r.failed else ""),
            "load": r.load, "lost": len(r.lost)}


def _median_row(rows: list[dict]) -> dict:
    """Medians over repetitions of one (mode, N, variant)."""
    out = dict(rows[0])
    for name in ("rate", "misses", "late_pct", "startup"):
        out[name] = _med(float(r.get(name, math.nan)) for r in rows)
    kinds = {k for r in rows for k in r.get("per_role", {})}
    out["per_role"] = {k: {"processes": max(r["per_role"][k]["processes"] for r in rows if k in r["per_role"]),
                           **{f: _med(r["per_role"][k].get(f, math.nan) for r in rows if k in r["per_role"])
                              for f in ("cpu_ms_per_tick", "cpu_ms_per_tick_max", "rss_mb_max", "private_mb_max",
                                        "pss_mb_max")}}
                       for k in kinds}
    out["messages"] = {m: _med(r.get("messages", {}).get(m, math.nan) for r in rows)
                       for m in {m for r in rows for m in r.get("messages", {})}}
    out["error"] = "; ".join(r["error"] for r in rows if r.get("error"))
    out["problems"] = [p for r in rows for p in r.get("problems", [])]
    out["repeats"] = len(rows)
    return out


def format_tables(cells: dict[tuple[str, int], dict[str, dict]], repeat: int, host_us: float | None) -> str:
    lines = []
    lock = {n: c for (m, n), c in sorted(cells.items()) if m == "lockstep"}
    real = {n: c for (m, n), c in sorted(cells.items()) if m == "realtime"}
    head_cpu = (f"{'agent':>6} {'world':>6} {'superv':>6} {'record':>6} {'launch':>6} {'sum':>7} "
                f"{'2 cores/sum':>11}")
    if lock:
        lines.append(f"lockstep: the real run and its ceiling (roles that only exchange its messages), median of {repeat}; "
                     "CPU ms per tick of one process of each kind")
        lines.append(f"{'agents':>6} {'run':<6} {'ticks':>5} {'ticks/s':>8} {'real/ceil':>9}  {head_cpu}  "
                     f"{'real/ceil CPU':>13}")
        for n, c in lock.items():
            for variant, r in c.items():
                _row(lines, n, variant, r, c.get("real"), lockstep=True)
        lines.append("  2 cores/sum = 2000 / sum: the ticks/s the run's CPU per tick allows on this machine's 2 cores; "
                     "real/ceil = the real run's figure over this run's")
    if real:
        lines.append("")
        lines.append(f"realtime at 20 Hz (--speed 1), the real run and its ceiling; one run each unless --repeat")
        lines.append(f"{'agents':>6} {'run':<6} {'ticks':>5} {'Hz':>8} {'misses':>9}  {head_cpu}  {'late cmd %':>10}")
        for n, c in real.items():
            for variant, r in c.items():
                _row(lines, n, variant, r, c.get("real"), lockstep=False)
        lines.append("  misses: the world's (an agent whose pose of tick k had not arrived when period k ended, plus "
                     "one per period it overran) and the supervisor's overruns; late cmd % = world misses / (ticks·N)")
    msgs = [(m, n, v, r["messages"]) for (m, n), c in sorted(cells.items()) for v, r in c.items() if r.get("messages")]
    if msgs:
        lines.append("")
        lines.append("messages per tick: published (every message put), and what one process of each kind receives; "
                     "real: from the recording, ceiling: the processes' own counts")
        lines.append(f"{'mode':<8} {'agents':>6} {'run':<6} {'published':>9} {'agent':>6} {'world':>6} {'supervisor':>10}")
        for mode, n, v, m in msgs:
            lines.append(f"{mode:<8} {n:>6} {v:<6} {_f(m.get('published', math.nan), '.1f'):>9} "
                         f"{_f(m.get('agent', math.nan), '.2f'):>6} {_f(m.get('world', math.nan), '.1f'):>6} "
                         f"{_f(m.get('supervisor', math.nan), '.1f'):>10}")
    mem = [(m, n, v, r["per_role"]) for (m, n), c in sorted(cells.items()) for v, r in c.items() if r.get("per_role")]
    if mem:
        lines.append("")
        lines.append("memory of the largest process of each kind, MB: private / PSS (read from /proc)")
        lines.append(f"{'mode':<8} {'agents':>6} {'run':<6} " + " ".join(f"{k:>15}" for k in KINDS))
        for mode, n, v, roles in mem:
            cols = []
            for k in KINDS:
                x = roles.get(k, {})
                cols.append(f"{_f(x.get('private_mb_max', math.nan), '.0f') + ' / ' + _f(x.get('pss_mb_max', math.nan), '.0f'):>15}")
            lines.append(f"{mode:<8} {n:>6} {v:<6} " + " ".join(cols))
    bad = [(m, n, v, r) for (m, n), c in sorted(cells.items()) for v, r in c.items() if r.get("error") or r.get("problems")]
    for mode, n, v, r in bad:
        lines.append(f"FAILED {mode} N={n} {v}: {r.get('error') or ''}"
                     f"{'; message pattern: ' + '; '.join(r['problems'][:6]) if r.get('problems') else ''}")
    host = f"host reference (np.exp, 33×33) {host_us:.2f} µs; " if host_us else ""
    lines.append(f"(domain side 40·√(N/4) m, cell 0.25 m; ceiling CPU measured by each process, real CPU sampled from "
                 f"/proc; {host}{_load()})")
    return "\n".join(lines)


def _row(lines: list[str], n: int, variant: str, r: dict, ref: dict | None, *, lockstep: bool) -> None:
    pr = r.get("per_role", {})
    cpu = [pr.get(k, {}).get("cpu_ms_per_tick", math.nan) for k in KINDS]
    total = _cpu_sum(pr, n)
    bound = 2000.0 / total if total and not math.isnan(total) else math.nan
    rate = r.get("rate", math.nan)
    cpu_txt = " ".join(f"{_f(x, '.2f'):>6}" for x in cpu) + f" {_f(total, '.1f'):>7} {_f(bound, '.0f'):>11}"
    if lockstep:
        ratio = ref["rate"] / rate if ref and variant != "real" and rate else math.nan
        ref_total = _cpu_sum(ref.get("per_role", {}), n) if ref else math.nan
        cpu_ratio = ref_total / total if variant != "real" and total else math.nan
        lines.append(f"{n:>6} {variant:<6} {r.get('ticks', 0):>5} {_f(rate, '.1f'):>8} {_f(ratio, '.2f'):>9}  "
                     f"{cpu_txt}  {_f(cpu_ratio, '.2f'):>13}")
    else:
        lines.append(f"{n:>6} {variant:<6} {r.get('ticks', 0):>5} {_f(rate, '.2f'):>8} "
                     f"{_f(r.get('misses', math.nan), '.0f'):>9}  {cpu_txt}  {_f(r.get('late_pct', math.nan), '.1%'):>10}")


def run_ceiling_bench(agents: list[int] | None = None, realtime_agents: list[int] | None = None, repeat: int = 1,
                      ticks: int | None = None, realtime_seconds: float = REALTIME_SECONDS,
                      variants: list[str] | None = None, lockstep: bool = True, realtime: bool = True,
                      keep: str | None = None, timeout: float = 600.0, out: str | None = None) -> int:
    """Run the bench and print its tables; 0, or 1 when a run failed or a ceiling's pattern differs from the real run's."""
    agents = list(agents or LOCKSTEP_AGENTS) if lockstep else []
    realtime_agents = list(realtime_agents or REALTIME_AGENTS) if realtime else []
    variants = list(variants or VARIANTS)
    if repeat < 1 or not realtime_seconds > 0 or any(n < 1 for n in agents + realtime_agents) \
            or (ticks is not None and ticks < 2) or not set(variants) <= set(VARIANTS):
        raise SystemExit("supcov bench ceiling: need --repeat ≥ 1, --realtime-seconds > 0, agent counts ≥ 1, "
                         f"--ticks ≥ 2, --variants among {' '.join(VARIANTS)}")
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="supcov-bench-ceiling-"))
    work.mkdir(parents=True, exist_ok=True)
    from supcov.app.bench_speed import host_reference_us
    from supcov.scenario import load_scenario

    plan = [("lockstep", n, ticks or default_ticks(n)) for n in agents]
    plan += [("realtime", n, int(round(realtime_seconds / DT)) + 1) for n in realtime_agents]
    print(f"bench ceiling: {', '.join(f'{m} N={n} ({k} ticks)' for m, n, k in plan)} × real, "
          f"{' '.join(variants)} × {repeat}; runs in {work}; {_load()}", file=sys.stderr)
    host_us = host_reference_us()
    start = time.perf_counter()
    cells: dict[tuple[str, int], dict[str, dict]] = {}
    raw = []
    bad = False
    for mode, n, k in plan:
        # ticks 0 … k−1: the real run's t_max is (k−1)·dt
        path = write_scenario(work, n, k - 1, dense=False, tag=mode)
        sc = load_scenario(str(path))
        rows: dict[str, list[dict]] = {"real": [], **{v: [] for v in variants}}
        templates = work / f"templates-{mode}-n{n}.msgpack"
        real_counts: dict[str, int] = {}
        for rep in range(repeat):
            r = run_distributed_once(path, n, mode, work / f"real-{mode}-n{n}-r{rep}", timeout)
            row = _real_summary(r, n)
            ok = r.status in (0, 1) and not r.failed and not r.error and (r.ticks == k if mode == "lockstep"
                                                                           else r.ticks > 1)
            if not ok:
                row["error"] = row["error"] or f"{r.ticks} ticks"
            bad |= not ok
            rows["real"].append(row)
            raw.append({"mode": mode, **row})
            print(f"  {mode} N={n:<3} rep {rep} real:  {_f(r.rate, '.1f')} ticks/s, {r.ticks} ticks, "
                  f"{r.deadline_misses} misses, startup {_f(r.startup, '.1f')} s, load {r.load[0]:.1f}"
                  f"{'' if ok else ' FAILED ' + row['error']}", file=sys.stderr)
            if rep == 0:
                mcap = Path(r.run_dir) / "run.mcap"
                if not mcap.exists():
                    break
                tpl = templates_from_recording(mcap)
                real_counts = {key: v["count"] for key, v in tpl.items()}
                templates.write_bytes(msgpack.packb(tpl, use_bin_type=True))
            for variant in variants:
                run_dir = work / f"{variant}-{mode}-n{n}-r{rep}"
                c = run_ceiling_once(path, sc, mode, variant, k, templates, run_dir, timeout)
                if not c["error"]:
                    plan_ = json.loads((run_dir / "plan.json").read_text(encoding="utf-8"))
                    c["problems"] = pattern_problems(real_counts, plan_, c["counts"], mode)
                    c["messages"] = ceiling_messages(c["counts"], c.get("ticks", 0))
                    if c["decode_errors"]:
                        c["problems"].append(f"{c['decode_errors']} payloads refused by the codec")
                bad |= bool(c["error"] or c.get("problems"))
                rows[variant].append(c)
                raw.append({k_: v_ for k_, v_ in c.items() if k_ != "counts"} | {"counts": c["counts"]})
                print(f"  {mode} N={n:<3} rep {rep} {variant}: {_f(c.get('rate', math.nan), '.1f')} ticks/s, "
                      f"{c.get('ticks', 0)} ticks, {c.get('misses', 0)} misses, load {c['load'][0]:.1f}"
                      f"{' FAILED ' + (c['error'] or '; '.join(c.get('problems', [])[:3])) if c['error'] or c.get('problems') else ''}",
                      file=sys.stderr)
        cells[(mode, n)] = {v: _median_row(rs) for v, rs in rows.items() if rs}
    print(format_tables(cells, repeat, host_us))
    if keep or bad:
        print(f"({time.perf_counter() - start:.0f} s wall; runs in {work})")
    else:
        shutil.rmtree(work, ignore_errors=True)
        print(f"({time.perf_counter() - start:.0f} s wall)")
    if out:
        Path(out).write_text(json.dumps({"cells": {f"{m}-{n}": c for (m, n), c in cells.items()}, "runs": raw,
                                         "repeat": repeat, "host_reference_us": host_us, "load_at_end": _load()},
                                        indent=2, default=str) + "\n", encoding="utf-8")
    return 1 if bad else 0


def run_from_args(ns) -> int:
    """``supcov bench ceiling`` from the bench parser's options (shared with ``bench distributed``; None: this bench's default)."""
    return run_ceiling_bench(agents=ns.agents, realtime_agents=ns.realtime_agents, repeat=ns.repeat, ticks=ns.ticks,
                             realtime_seconds=REALTIME_SECONDS if ns.realtime_seconds is None else ns.realtime_seconds,
                             variants=ns.variants, lockstep=ns.lockstep, realtime=ns.realtime, keep=ns.keep,
                             timeout=min(ns.run_timeout, 600.0), out=ns.output)
