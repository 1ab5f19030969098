"""`supcov bench ceiling` once at its smallest size through the CLI: a real run and its two ceilings.

Not timings: that each ceiling run put and received, per key and per process, exactly the messages of the
real run it stands beside (counted here from the real run's recording, independently of the bench's own
check), and that every printed ratio, sum and bound follows from the columns it sits beside.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import msgpack
import pytest

from supcov.mcap_io import read_metadata, read_records
from supcov.security.acl import plan as access_plan, team_sizes
from supcov.keys import Keys
from supcov.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).parent))
from test_bench_cli import assert_ratio, bench, value  # noqa: E402  (the bench tests' runner and ratio checks)

TICKS = 200   # ticks 0 … 199: several of the bench's 0.25 s /proc samples of the real run, even on a quiet machine


def distinct_per_key(mcap) -> dict[str, int]:
    """Messages per key below the run prefix in a recording, each (key, sequence number) once (a republished
    message is the same one again)."""
    info = read_metadata(mcap)["supcov"]
    prefix = f"{info.get('root', 'supcov')}/{info['run_id']}/"
    seen = set()
    for r in read_records(mcap):
        seen.add((r.key[len(prefix):], msgpack.unpackb(r.payload)["seq"]))
    out: dict[str, int] = {}
    for key, _ in seen:
        out[key] = out.get(key, 0) + 1
    return out


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_bench_ceiling_runs_the_real_runs_message_pattern_and_its_table_follows_from_its_runs(tmp_path):
    out, keep = tmp_path / "bench.json", tmp_path / "runs"
    res = bench("ceiling", "--agents", "1", "--ticks", str(TICKS), "--no-realtime", "--keep", str(keep),
                "--output", str(out), timeout=380)
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-3000:])
    data = json.loads(out.read_text())
    real_run = keep / "real-lockstep-n1-r0" / "run.mcap"
    real = {k: n for k, n in distinct_per_key(real_run).items() if not k.startswith("stats/")}
    # The real run: clocks 0 … 199 and the last one, done; a state and a pose a tick; the supervisor's pose, guidance
    # (carrying its patch) and status a tick and once before the first.
    assert real == {"world/clock": TICKS + 1, "world/t0/0/state": TICKS, "agent/t0/0/pose": TICKS,
                    "supervisor/t0/pose": TICKS + 1, "supervisor/t0/status": TICKS + 1,
                    "supervisor/t0/agent/0/guidance": TICKS + 1}
    sc = load_scenario(str(keep / "bench-n1-lockstep.toml"))
    runs = [r for r in data["runs"] if r.get("variant") in ("null", "codec")]
    assert sorted(r["variant"] for r in runs) == ["codec", "null"]
    for r in runs:
        plan = json.loads((keep / f"{r['variant']}-lockstep-n1-r0" / "plan.json").read_text())
        keys = Keys(run=plan["run_id"], root=plan["root"])
        rel = (lambda k: k[len(keys.prefix) + 1:])
        counts = r["counts"]
        sent: dict[str, int] = {}
        for c in counts.values():
            for k, n in c["sent"].items():
                if not rel(k).startswith("stats/"):
                    sent[rel(k)] = sent.get(rel(k), 0) + n
        assert sent == real, r["variant"]
        # Every process received every message of the keys it reads in the run's access plan (the world may miss
        # its own last clock and the status of tick −1, put before it subscribed); the recorder every one.
        for ident, rights in access_plan(team_sizes(sc), keys).items():
            got = {rel(k): n for k, n in counts[ident]["received"].items() if not rel(k).startswith("stats/")}
            want = {rel(k): real[rel(k)] for k in rights.reads if rel(k) in real}
            if ident == "recorder":
                want = dict(real)
            if ident == "world":
                assert want["world/clock"] - got["world/clock"] in (0, 1)
                assert want["supervisor/t0/status"] - got["supervisor/t0/status"] in (0, 1)
                got = {k: n for k, n in got.items() if k not in ("world/clock", "supervisor/t0/status")}
                want = {k: n for k, n in want.items() if k not in ("world/clock", "supervisor/t0/status")}
            assert got == want, (r["variant"], ident)
        assert r["problems"] == [] and r["decode_errors"] == 0
    # The table: per run its ticks/s, the real rate over the ceiling's, CPU per tick of each kind, their sum for the
    # run (one agent here), 2000 / sum, and the real sum over the ceiling's.
    lines = res.stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split()[:3] == ["agents", "run", "ticks"])
    rows = {p[1]: p for p in (line.split() for line in lines[head + 1:head + 4])}
    assert set(rows) == {"real", "null", "codec"}
    for name, p in rows.items():
        assert len(p) == 13 and p[0] == "1" and p[2] == str(TICKS), p
        cpus = p[5:10]
        total = sum(value(x)[0] for x in cpus)
        assert abs(value(p[10])[0] - total) <= 0.05 + 0.005 * 5, p
        assert_ratio(p[11], "2000", p[10])
        if name == "real":
            assert p[4] == p[12] == "—"
        else:
            assert_ratio(p[4], rows["real"][3], p[3])     # ticks/s: real over ceiling
            assert_ratio(p[12], rows["real"][10], p[10])  # CPU per tick of the run: real over ceiling
        cell = data["cells"]["lockstep-1"][name]
        assert value(p[3])[0] == pytest.approx(cell["rate"], abs=0.05)
        assert math.isfinite(cell["per_role"]["agent"]["cpu_ms_per_tick"])
    # Messages per tick: the same for the real run and both ceilings, but the stats reports (one a wall second).
    head = next(i for i, line in enumerate(lines) if line.split()[:3] == ["mode", "agents", "run"])
    msgs = {p[2]: p for p in (line.split() for line in lines[head + 1:head + 4])}
    for name in ("null", "codec"):
        assert msgs[name][4] == msgs["real"][4] or abs(float(msgs[name][4]) - float(msgs["real"][4])) < 0.1, msgs
