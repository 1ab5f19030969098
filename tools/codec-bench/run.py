"""Per-message CPU of the wire codec's hot paths, old against new, on the messages of a real engine run.

Run from the repository root: ``python tools/codec-bench/run.py [--scenario two-teams] [--ticks 200]``.
Each figure is thread CPU time (time.thread_time_ns) per message, the median of --repeat passes over every
captured message of that kind; the host reference (np.exp on a 33 × 33 window) is printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

from supcov import wire
from supcov.app.bench_speed import host_reference_us
from supcov.app.engine import Engine
from supcov.messages import AgentCmd, AgentPose
from supcov.scenario import load_scenario


def capture(name: str, ticks: int) -> dict[type, list]:
    engine = Engine(load_scenario(name), run_id="codec-bench")
    held, got = {}, {}

    def tap(key, msg):
        if isinstance(msg, AgentPose):
            held[msg.team, msg.agent] = msg
            return
        if isinstance(msg, AgentCmd):
            msg = dataclasses.replace(held.pop((msg.team, msg.agent)), cmd=msg)
        got.setdefault(type(msg), []).append(msg)

    engine.bus.tap(tap)
    engine.run(max_ticks=ticks)
    return got


def per_message_us(fn, msgs, repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t0 = time.thread_time_ns()
        for n, m in enumerate(msgs):
            fn(m, n)
        runs.append((time.thread_time_ns() - t0) / len(msgs) / 1e3)
    return statistics.median(runs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="two-teams")
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    got = capture(a.scenario, a.ticks)
    print(f"host reference (np.exp, 33×33) {host_reference_us():.2f} µs")
    for cls in wire._FAST_ENC:
        msgs = got[cls]
        spec = wire._BY_CLASS[cls]
        assert all(wire.encode(m, n) == wire._encode(spec, m, n) for n, m in enumerate(msgs))
        old = per_message_us(lambda m, n: wire._encode(spec, m, n), msgs, a.repeat)
        new = per_message_us(wire.encode, msgs, a.repeat)
        print(f"encode {spec.kind:9s} ({len(msgs)} messages): declarative {old:6.2f} µs, fast path {new:6.2f} µs")


if __name__ == "__main__":
    main()
