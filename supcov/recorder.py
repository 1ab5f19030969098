"""The recorder process: every message of a run into one MCAP file (architecture §6, §9).

The Zenoh callback hands each sample straight to :class:`McapRecorder`, whose
``write`` only enqueues for its writer thread, so the callback never blocks;
clock and stats samples also go to the asyncio loop, which ends the recording
when the world has sent its last clock and every other live process its final
stats (or has gone).  On SIGINT/SIGTERM it waits at most ``drain_timeout`` for
those final reports, then finishes the file; ``finish()`` runs on every path.
"""

from __future__ import annotations

import asyncio
import sys
import time
from pathlib import Path

from supcov import __version__
from supcov.flags import add_output_file
from supcov.mcap_io import McapRecorder, run_metadata
from supcov.security.acl import plan, recorded_keys, team_sizes
from supcov.node import (Alive, NodeConfig, Runtime, add_node_arguments, node_config_from_namespace, run_role)
from supcov.paths import check_writable
from supcov.zenoh_io import Inbox, ZenohNode

# After the world's last clock (or a stop signal), how long to wait for final reports, s.
DRAIN_TIMEOUT = 5.0


class RecorderNode:
    def __init__(self, rt: Runtime, z: ZenohNode, path: Path, flush_interval: float, compression: str):
        self.rt, keys = rt, rt.keys
        meta = run_metadata(scenario_name=rt.sc.name, run_id=rt.cfg.run_id, mode=rt.cfg.mode, seed=rt.seed,
                            scenario_toml=rt.sc.source,
                            extra={"strategy": rt.cfg.strategy, "planner": rt.sc.policy.planner,
                                   "speed": str(rt.cfg.speed), "root": rt.cfg.root, "supcov": __version__,
                                   "scenario_digest": rt.sc.digest()})
        self.mcap = McapRecorder(path, meta, flush_interval_s=flush_interval, compression=compression,
                                 overwrite=True)
        self.mcap.start()
        self.control = Inbox()
        self._clock_key = keys.clock()
        self._stats_prefix = keys.stats("")
        self.alive = Alive(z, keys)
        self.final_from: set[str] = set()
        self.world_done = False
        if rt.cfg.zenoh.certs:
            # Secure: every key the run's processes publish, each exactly; the per-key ACL grants
            # exact keys only (a wildcard subscription is not covered by them; supcov.security.acl).
            for key in recorded_keys(plan(team_sizes(rt.sc), keys)):
                z.subscribe(key, self._on_sample)
        else:
            # Plain bus: one wildcard, so that anything on the run's keys is recorded (also garbage
            # on keys no process uses).  A single declaration also reaches a newly connected
            # publisher at once; with ~30 exact ones a replay started right after this recorder's
            # token appeared was seen to lose its first messages (test_replay, quarter duration).
            z.subscribe(keys.everything, self._on_sample)
        z.declare_token(keys.alive("recorder"))

    def _on_sample(self, key: str, payload: bytes) -> None:
        """Runs on Zenoh's thread: enqueue only."""
        self.mcap.write(key, payload, time.time_ns())
        if key == self._clock_key or key.startswith(self._stats_prefix):
            self.control.on_sample(key, payload)

    def _handle_control(self) -> None:
        for m in self.control.drain():
            got = self.rt.decode(m.key, m.payload)
            if got is None:
                continue
            kind, obj = got
            if not self.rt.plausible(m.key, kind, obj):
                continue  # a forged clock with done and a far-off tick must not end the recording
            if kind == "clock":
                self.rt.t, self.rt.k = obj.t, obj.k
                self.world_done = self.world_done or obj.done
            elif kind == "stats" and obj.final:
                self.final_from.add(f"{obj.role}/{obj.name}" if obj.name else obj.role)

    def _everyone_reported(self) -> bool:
        self.alive.update()
        others = self.alive.present - {"recorder"}
        return others <= self.final_from

    async def run(self, stop: asyncio.Event) -> int:
        try:
            while not stop.is_set() and not self.world_done:
                await self.control.wait(timeout=0.5)
                self._handle_control()
            deadline = time.monotonic() + DRAIN_TIMEOUT
            while not self._everyone_reported() and time.monotonic() < deadline:
                await self.control.wait(timeout=0.1)
                self._handle_control()
            missing = self.alive.present - {"recorder"} - self.final_from
            if missing:
                self.rt.log.warning("finishing without final reports from: %s", ", ".join(sorted(missing)))
        finally:
            stats = self.mcap.finish()
            self.rt.dropped += stats.dropped
            self.rt.log.info("wrote %d messages to %s%s", stats.messages_written, self.mcap.path,
                             f" ({stats.dropped} dropped)" if stats.dropped else "")
        return 0 if not self.mcap.stats.error else 4


def main(cfg: NodeConfig, path: Path, flush_interval: float = 0.5, compression: str = "zstd") -> int:
    return run_role(cfg, "recorder", "", lambda rt, z: RecorderNode(rt, z, path, flush_interval, compression))


def add_arguments(p) -> None:
    add_node_arguments(p)
    add_output_file(p, required=True, help="MCAP file to write (replaced if it exists)")
    p.add_argument("--flush-interval", type=float, default=0.5,
                   help="s between flushes to disk: at most this much is lost if the recorder is killed (default 0.5)")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd", help="chunk compression")


def run_from_args(ns) -> int:
    if not ns.flush_interval > 0:
        raise SystemExit("supcov record: --flush-interval must be > 0")
    if ns.output is None:
        print("supcov record: -o/--output FILE is required (the MCAP file to write)", file=sys.stderr)
        return 2
    cfg = node_config_from_namespace(ns)
    problem = check_writable(Path(ns.output))
    if problem:
        print(f"supcov record: --output: {problem}", file=sys.stderr)
        return 2
    return main(cfg, Path(ns.output), ns.flush_interval, ns.compression)
