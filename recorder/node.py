"""The recorder process: every message of a run into an MCAP file (architecture §6, §9).

The Zenoh callback hands each sample straight to :class:`McapRecorder`, whose
``write`` only enqueues for its writer thread, so the callback never blocks;
clock and stats samples also go to the asyncio loop, which ends the recording
when the world has sent its last clock and every other live process its final
stats (or has gone).  On SIGINT/SIGTERM it waits at most ``drain_timeout`` for
those final reports, then finishes the file; ``finish()`` runs on every path.

``--continue`` (a restarted recorder): an existing recording at ``--output`` is kept, and
this recorder writes the next segment beside it (``run.seg1.mcap``, ... see
:mod:`supcov.mcap_io.segments`), created exclusively, never over an existing file; the
readers read the segments in order as one recording.  The first segment must be of the
same run id.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from pathlib import Path

from supcov import __version__
from supcov.flags import add_output_file
from supcov.keys import published_keys
from supcov.mcap_io import McapError, McapRecorder, read_metadata, run_metadata
from supcov.mcap_io.segments import later_segments, next_segment
from supcov.node import (Alive, NodeConfig, Runtime, add_node_arguments, node_config_from_namespace, run_role)
from supcov.paths import check_writable
from supcov.zenoh_io import Inbox, ZenohNode

# After the world's last clock (or a stop signal), how long to wait for final reports, s.
DRAIN_TIMEOUT = 5.0
# After the last final report, how long the bus must stay quiet before the file is finished, s. Final
# reports travel at a higher Zenoh priority than the data (supcov.node.STATS_PRIORITY), so a process's last
# pose can still be behind its report on a backlogged link; within DRAIN_TIMEOUT it is waited for.
SETTLE = 0.25


class SegmentProblem(Exception):
    """--output and --continue do not fit what is on disk (one line for the user)."""


def plan_output(path: Path, run_id: str, cont: bool) -> tuple[Path, dict[str, dict[str, str]]]:
    """The file this recorder writes and the metadata that says which segment it is.

    Without ``--continue``: ``path`` itself (replaced), refused if later segments of an earlier
    recording lie beside it (they would be read as part of the new one).  With it: ``path`` if
    it does not exist yet, else the next segment, after checking that ``path`` is a recording
    of the same run.
    """
    if path.is_dir() or not path.parent.is_dir():
        return path, {}   # not a file name at all: check_writable says why, in one line
    later = [p for _, p in later_segments(path)]
    if later and not path.exists():
        raise SegmentProblem(f"{path} is missing but its later segments ({', '.join(p.name for p in later)}) are "
                             "there: move them away, or restore the first segment")
    if not cont:
        if later:
            raise SegmentProblem(f"{path} has later segments ({', '.join(p.name for p in later)}) of an earlier "
                                 "recording beside it: pass --continue to add to it, or move them away")
        return path, {}
    index, target = next_segment(path)
    if index == 0:
        return target, {}
    if index == 1 and path.stat().st_size == 0:
        # A recorder killed between creating the file and its first flush left it empty: it holds no
        # data to keep, and no reader can open it, so this recorder starts the recording afresh.
        return path, {}
    try:
        first_run = read_metadata(path).get("supcov", {}).get("run_id")   # also checks every later segment
    except (McapError, OSError) as exc:
        raise SegmentProblem(f"--continue: {path} is not a readable recording ({exc})") from None
    if first_run != run_id:
        raise SegmentProblem(f"--continue: {path} is a recording of run {first_run!r}, not of {run_id!r}: "
                             "give the same --run-id, or another --output")
    previous = (later[-1] if later else path).name
    return target, {"segment": {"index": str(index), "first": path.name, "previous": previous}}


class RecorderNode:
    def __init__(self, rt: Runtime, z: ZenohNode, path: Path, flush_interval: float, compression: str,
                 cont: bool = False, clock=time.monotonic):
        self.rt, keys = rt, rt.keys
        self.clock = clock   # s, monotonic: the drain deadline and the settle's quiet (a test passes its own)
        target, segment = plan_output(path, rt.cfg.run_id, cont)
        meta = run_metadata(scenario_name=rt.sc.name, run_id=rt.cfg.run_id, mode=rt.cfg.mode, seed=rt.seed,
                            scenario_toml=rt.sc.source,
                            extra={"strategy": rt.cfg.strategy, "planner": rt.sc.policy.planner,
                                   "speed": str(rt.cfg.speed), "root": rt.cfg.root, "supcov": __version__,
                                   "scenario_digest": rt.sc.digest()})
        meta.update(segment)
        # A later segment is created exclusively: two recorders racing for one name never overwrite.
        # The run's own keys always get a channel; a stranger's (recorded too on a plain bus) only a bounded few.
        own = published_keys(keys, [(t.name, t.size) for t in rt.sc.teams])
        self.mcap = McapRecorder(target, meta, flush_interval_s=flush_interval, compression=compression,
                                 overwrite=not segment, own_keys=own)
        self.mcap.start()
        if segment:
            rt.log.info("continuing %s: writing segment %s to %s", path, segment["segment"]["index"], target)
        self.control = Inbox()
        self._clock_key = keys.clock()
        self._stats_prefix = keys.stats("")
        self.alive = Alive(z, keys)
        self.final_from: set[str] = set()
        self.world_done = False
        self.last_arrival = clock()   # of any sample, s (monotonic clock); written on Zenoh's thread
        self.settling = asyncio.Event()   # every final report is in (or the drain deadline passed): settling
        self.settle_looks = 0             # times the settle looked at the quiet again (tests wait on it)
        if rt.cfg.zenoh.certs:
            # Imported here: the ACL plan pulls in the certificate code (cryptography), which only a
            # secure run needs.
            from supcov.security.acl import plan, recorded_keys, team_sizes

            # Secure: every key the run's processes publish, each exactly; the per-key ACL grants
            # exact keys only (a wildcard subscription is not covered by them; supcov.security.acl).
            for key in recorded_keys(plan(team_sizes(rt.sc), keys)):
                z.subscribe(key, self._on_sample)
        else:
            # Plain bus: one wildcard, so that anything on the run's keys is recorded (also garbage
            # on keys no process uses).  A single declaration also reaches a newly connected
            # publisher at once; with ~30 exact ones a replay started right after this recorder's
            # token appeared was seen to lose its first messages (test_replay, quarter duration).
            # Its callback runs on a thread of its own (not direct): with one subscription that thread
            # still takes the samples in arrival order, and the link's receiving thread no longer takes
            # the GIL for every message of the run (measured: 3.06 → 2.37 ms of CPU per lockstep tick).
            z.subscribe(keys.everything, self._on_sample, direct=False)
        z.declare_token(keys.alive("recorder"))

    def _on_sample(self, key: str, payload: bytes) -> None:
        """Runs on Zenoh's thread: enqueue only."""
        self.last_arrival = self.clock()
        self.mcap.write(key, payload, time.time_ns())
        if key == self._clock_key or key.startswith(self._stats_prefix):
            self.control.on_sample(key, payload)

    def _handle_control(self) -> None:
        for m in self.control.drain():
            got = self.rt.take(m.key, m.payload)  # a forged clock with done and a far-off tick must not end it
            if got is None:
                continue
            kind, obj = got
            if kind == "clock":
                self.rt.t, self.rt.k = obj.t, obj.k
                self.world_done = self.world_done or obj.done
            elif kind == "stats" and obj.final:
                self.final_from.add(f"{obj.role}/{obj.name}" if obj.name else obj.role)

    def _world_ended(self) -> bool:
        """A clock said done and the world's token is gone.  On an insecure bus anyone can put a clock
        with done on the world's key (a stranger's at tick 0 once ended a recording before the run
        began); nobody but the world's own session can take its token away."""
        if not self.world_done:
            return False
        self.alive.update()
        return "world" not in self.alive.present

    def _everyone_reported(self) -> bool:
        self.alive.update()
        others = self.alive.present - {"recorder"}
        return others <= self.final_from

    async def run(self, stop: asyncio.Event) -> int:
        try:
            # During the run a clock or stats report never wakes the loop (one wake-up per tick would cost
            # more than the rest of its work on them, see Bridge): they are looked at every half second,
            # so the end of the run is noticed at most that much later.
            self.control.wake_at = math.inf
            while not stop.is_set() and not self._world_ended():
                await self.control.wait(timeout=0.5)
                self._handle_control()
            self.control.wake_at = 1   # now each final report may be the last one awaited
            deadline = self.clock() + DRAIN_TIMEOUT
            while not self._everyone_reported() and self.clock() < deadline:
                await self.control.wait(timeout=0.1)
                self._handle_control()
            missing = self.alive.present - {"recorder"} - self.final_from
            if missing:
                self.rt.log.warning("finishing without final reports from: %s", ", ".join(sorted(missing)))
            self.settling.set()
            # Data overtaken by the final reports (SETTLE): record until the bus has been quiet that long, but
            # never past the drain deadline (a flood, or a stranger putting garbage, cannot hold the file open).
            while (quiet := self.clock() - self.last_arrival) < SETTLE and self.clock() < deadline:
                await asyncio.sleep(min(SETTLE - quiet, deadline - self.clock()))
                self.settle_looks += 1
        finally:
            stats = self.mcap.finish()
            self.rt.dropped += stats.dropped
            self.rt.log.info("wrote %d messages to %s%s", stats.messages_written, self.mcap.path,
                             f" ({stats.dropped} dropped)" if stats.dropped else "")
            if self.rt.cfg.zenoh.certs and not self.mcap.stats.error:
                self._sign()
        return 0 if not self.mcap.stats.error else 4


    def _sign(self) -> None:
        """Secure run: sign the finished file with this recorder's certificate (supcov.security.signing)."""
        from supcov.security.certs import identity, paths
        from supcov.security.signing import sign_recording

        p = paths(self.rt.cfg.zenoh.certs, identity("recorder"))
        try:
            out = sign_recording(self.mcap.path, p.cert, self.rt.cfg.zenoh.key or p.key)
        except (OSError, ValueError) as exc:
            self.rt.log.error("could not sign %s: %s", self.mcap.path, exc)
        else:
            self.rt.log.info("signed %s as %s", self.mcap.path, out)


def main(cfg: NodeConfig, path: Path, flush_interval: float = 0.5, compression: str = "zstd",
         cont: bool = False) -> int:
    return run_role(cfg, "recorder", "", lambda rt, z: RecorderNode(rt, z, path, flush_interval, compression, cont))


def add_arguments(p) -> None:
    add_node_arguments(p)
    add_output_file(p, required=True, help="MCAP file to write (replaced if it exists, unless --continue)")
    p.add_argument("--continue", dest="cont", action="store_true",
                   help="keep an existing recording at --output (same run id) and write the next segment beside "
                   "it: OUT.seg1.mcap, OUT.seg2.mcap, ... (stem.segN.suffix), never overwriting; info, report, "
                   "replay, export and recover given OUT read every segment in order. For a restarted recorder")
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
    try:
        target, _ = plan_output(Path(ns.output), cfg.run_id, ns.cont)   # refuse before connecting anywhere
    except SegmentProblem as exc:
        print(f"supcov record: {exc}", file=sys.stderr)
        return 2
    problem = check_writable(target)
    if problem:
        print(f"supcov record: --output: {problem}", file=sys.stderr)
        return 2
    return main(cfg, Path(ns.output), ns.flush_interval, ns.compression, ns.cont)
