"""A run read back from its MCAP file: scenario, run log and process health, as for the engine.

The file describes itself: the scenario's TOML text and the run id are in its
metadata, so no other input is needed.  Payloads of the kinds the analysis uses
are decoded with the wire codec (undecodable ones are counted, never fatal);
the others — states, patches, clock ticks, team exchange — are only counted,
their receivers already counted any invalid ones in their stats.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from supcov import wire
from supcov.analysis.log import RunLog
from supcov.keys import DEFAULT_ROOT, Keys
from supcov.mcap_io import FileOrderReader, read_metadata
from supcov.mcap_io.metadata import check_wire_schema
from supcov.messages import NodeStats, Status
from supcov.plausible import Clockwatch, tick_rate
from supcov.scenario import Scenario, parse_scenario, resolve_run, run_seed


# Message kinds load_recording decodes: what RunLog and the health counters read, the world's
# states (the truth of the safety metrics) and the clock (the yardstick of every tick).
ANALYSED = frozenset({"pose", "status", "supervisor_pose", "guidance", "stats", "state", "clock"})


@dataclass
class Recording:
    path: Path
    scenario: Scenario
    keys: Keys
    meta: dict[str, dict[str, str]]
    log: RunLog
    stats: dict[str, NodeStats] = field(default_factory=dict)  # newest report per process
    undecodable: int = 0          # payloads in the file the codec rejected
    implausible: int = 0          # decoded messages refused by the tick rule of supcov.plausible
    other_keys: int = 0           # messages on keys that are not ours (other runs)
    messages: int = 0
    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def strategy(self) -> str:
        return self.meta.get("supcov", {}).get("strategy", "supervised")

    @property
    def mode(self) -> str:
        return self.meta.get("supcov", {}).get("mode", "unknown")

    @property
    def seed(self) -> int:
        s = self.meta.get("supcov", {}).get("seed", "")
        return run_seed(self.scenario, int(s) if s.isdigit() else None)

    @property
    def wall_time(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.start_ns is not None else 0.0

    def lost_agents(self) -> list[dict]:
        """Every agent a supervisor declared lost, in the order of the first time it did.

        Each entry: ``agent`` (``team/index``), ``t`` (s, simulated: when it was first declared lost),
        ``spells`` (each time it was lost: ``{"lost": s, "back": s or None}``, ``back`` the time of the
        first status that no longer lists it, i.e. its supervisor re-admitted it) and ``at_end`` (still
        listed lost in its team's last status).  Read off the statuses, which every recording has, so an
        older recording gives the same fields.
        """
        out: dict[str, dict] = {}
        for team in self.log.statuses:
            listed: set[int] = set()
            # One status per tick, in tick order (a tick with two different ones has none: one is forged).
            for s in self.log._team_statuses(team)[0]:
                now = set(s.lost)
                for i in sorted(now - listed):
                    e = out.setdefault(f"{team}/{i}", {"agent": f"{team}/{i}", "t": s.t, "spells": []})
                    e["spells"].append({"lost": s.t, "back": None})
                for i in listed - now:
                    out[f"{team}/{i}"]["spells"][-1]["back"] = s.t
                listed = now
        for e in out.values():
            e["at_end"] = e["spells"][-1]["back"] is None
        return sorted(out.values(), key=lambda e: (e["t"], e["agent"]))

    def health(self) -> dict:
        """Counters summed over every process's newest report (plus what the file itself rejected)."""
        st = self.stats.values()
        recorder_drops = int(self.meta.get("recorder", {}).get("dropped", "0") or 0)
        return {"deadline_misses": sum(s.deadline_misses for s in st),
                "invalid_messages": sum(s.invalid for s in st) + self.undecodable,
                "invalid_by_kind": invalid_by_kind(st),
                "implausible_messages": sum(s.implausible for s in st) + self.implausible,
                "dropped_messages": sum(s.dropped for s in st) + recorder_drops,
                "processes_reporting": sorted(f"{s.role}/{s.name}" if s.name else s.role for s in st)}


def invalid_by_kind(stats) -> dict[str, int]:
    """Every process's invalid messages by ``kind/reason`` (supcov.invalid), summed, sorted by name."""
    out: dict[str, int] = {}
    for s in stats:
        for name, n in s.invalid_by.items():
            out[name] = out.get(name, 0) + n
    return dict(sorted(out.items()))


def scenario_from_metadata(path: Path, meta: dict[str, dict[str, str]]) -> tuple[Scenario, Keys]:
    """The recorded scenario (with the run's planner) and the run's keys."""
    if "scenario" not in meta or "toml" not in meta["scenario"]:
        raise ValueError(f"{path}: no scenario metadata; not a supcov recording")
    check_wire_schema(path, meta)
    sc = parse_scenario(meta["scenario"]["toml"], origin=f"{path} (metadata)")
    info = meta.get("supcov", {})
    sc = resolve_run(sc, planner=info.get("planner") or None).scenario
    return sc, Keys(run=info.get("run_id", "run"), root=info.get("root", DEFAULT_ROOT))


def load_recording(path: str | Path) -> Recording:
    path = Path(path)
    meta = read_metadata(path)
    sc, keys = scenario_from_metadata(path, meta)
    ctx = wire.WireContext.from_scenario(sc)
    rec = Recording(path=path, scenario=sc, keys=keys, meta=meta, log=RunLog(sc))
    info = meta.get("supcov", {})
    try:
        speed = float(info.get("speed", "1") or 1)
    except ValueError:
        speed = 1.0
    watch = Clockwatch(dt=sc.run.dt, rate=tick_rate(info.get("mode", "lockstep"), sc.run.dt,
                                                    speed if speed > 0 else 1.0))
    # File order is enough: the run log stacks by tick, and stats keep the newest report by tick.
    for key, payload, log_ns in FileOrderReader(path, lambda _key: True):
        rec.messages += 1
        rec.start_ns = log_ns if rec.start_ns is None else min(rec.start_ns, log_ns)
        rec.end_ns = log_ns if rec.end_ns is None else max(rec.end_ns, log_ns)
        info = wire.kind_of_key(keys, key)
        if info is None:
            rec.other_keys += 1
            continue
        if info.kind not in ANALYSED:
            continue
        try:
            kind, obj, _ = wire.decode_sample(keys, key, payload, ctx)
        except wire.WireError:
            rec.undecodable += 1
            continue
        # The nodes' tick rule, replayed in file order on the log times: what a node refused as
        # forged (k = 2^53, a time that is not k·dt) stays out of the analysis too.
        if watch.judge(obj.k, obj.t, log_ns / 1e9, behind=kind != "stats") is not None:
            rec.implausible += 1
            continue
        if kind == "clock":
            watch.saw_clock(obj.k, log_ns / 1e9)
            continue
        if kind == "state":
            watch.saw_clock(obj.k, log_ns / 1e9)
        if kind == "stats":
            name = f"{obj.role}/{obj.name}"
            if name not in rec.stats or (obj.final, obj.k) >= (rec.stats[name].final, rec.stats[name].k):
                rec.stats[name] = obj
        else:
            rec.log.add(key, obj)
    return rec


def final_statuses(rec: Recording) -> dict[str, Status]:
    return {team: max(sts, key=lambda s: s.k) for team, sts in rec.log.statuses.items() if sts}
