"""Key expressions of a run (architecture §2), the same for the in-memory bus and Zenoh.

Everything of one run lives under ``<root>/<run>/``; several runs can share one
Zenoh network.  The functions return plain strings.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from typing import NamedTuple

DEFAULT_ROOT = "supcov"
_SEGMENT = re.compile(r"^[A-Za-z0-9_-]+$")


def check_segment(value: str, what: str) -> str:
    """Key segments must be plain words: no '/', wildcards or '$'."""
    if not _SEGMENT.match(value):
        raise ValueError(f"{what} {value!r} may contain only letters, digits, '_' and '-'")
    return value


@dataclass(frozen=True)
class Keys:
    run: str
    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        check_segment(self.run, "run id")
        for part in self.root.split("/"):
            check_segment(part, "key root segment")

    @property
    def prefix(self) -> str:
        return f"{self.root}/{self.run}"

    @property
    def everything(self) -> str:
        return f"{self.prefix}/**"

    # world
    def clock(self) -> str:
        return f"{self.prefix}/world/clock"

    def state(self, team: str, agent: int) -> str:
        return f"{self.prefix}/world/{team}/{agent}/state"

    # agent
    def pose(self, team: str, agent: int) -> str:
        return f"{self.prefix}/agent/{team}/{agent}/pose"

    def cmd(self, team: str, agent: int) -> str:
        return f"{self.prefix}/agent/{team}/{agent}/cmd"

    # supervisor
    def guidance(self, team: str, agent: int) -> str:
        return f"{self.prefix}/supervisor/{team}/agent/{agent}/guidance"

    def patch(self, team: str, agent: int) -> str:
        return f"{self.prefix}/supervisor/{team}/agent/{agent}/patch"

    def supervisor_pose(self, team: str) -> str:
        return f"{self.prefix}/supervisor/{team}/pose"

    def status(self, team: str) -> str:
        return f"{self.prefix}/supervisor/{team}/status"

    def coverage(self, team: str) -> str:
        return f"{self.prefix}/supervisor/{team}/coverage"

    def claims(self, team: str) -> str:
        return f"{self.prefix}/supervisor/{team}/claims"

    # health counters of every process
    def stats(self, role: str, name: str = "") -> str:
        return f"{self.prefix}/stats/{role}" + (f"/{name}" if name else "")

    # liveliness
    def alive(self, role: str, *ids: str | int) -> str:
        return "/".join([f"{self.prefix}/alive", role, *map(str, ids)])


def published_keys(keys: Keys, teams: list[tuple[str, int]]) -> list[str]:
    """Every key the processes of a run with these (team, size) pairs publish (no Zenoh, no certificates).

    The same keys as :func:`supcov.security.acl.recorded_keys` of the run's ACL plan (a test keeps the two
    equal), for a plain-bus recorder, which records strangers' keys too but must keep room for these.
    """
    out = [keys.clock(), keys.stats("world"), keys.stats("recorder")]
    for t, n in teams:
        out += [keys.supervisor_pose(t), keys.status(t), keys.coverage(t), keys.claims(t), keys.stats("supervisor", t)]
        for i in range(n):
            out += [keys.state(t, i), keys.pose(t, i), keys.guidance(t, i), keys.patch(t, i),
                    keys.stats("agent", f"{t}/{i}")]
    return out


# ---------------------------------------------------------------------------
# The grammar back: which kind of message (and whose) a key carries.

class KeyInfo(NamedTuple):
    kind: str
    team: str | None
    agent: int | None


_TEAM_SEGMENT = re.compile(r"[A-Za-z0-9_-]+")
_AGENT_SEGMENT = re.compile(r"0|[1-9][0-9]{0,8}")  # canonical decimal, as Keys writes it
# No ("agent", "cmd"): since wire schema 3 the command rides on the pose; Keys.cmd names the in-process bus's key.
_LEAF_KIND = {("world", "state"): "state", ("agent", "pose"): "pose",
              ("supervisor", "guidance"): "guidance", ("supervisor", "patch"): "patch",
              ("supervisor", "pose"): "supervisor_pose", ("supervisor", "status"): "status",
              ("supervisor", "coverage"): "coverage", ("supervisor", "claims"): "claims"}


def kind_of_key(keys: Keys, key: str) -> KeyInfo | None:
    """(kind, team, agent) of a key made by ``keys``; None for any other key (liveliness, other runs)."""
    return _kind_of_key(keys, key) if isinstance(key, str) else None


@functools.lru_cache(maxsize=65536)  # a run has few distinct keys and each is parsed once per message
def _kind_of_key(keys: Keys, key: str) -> KeyInfo | None:
    prefix = keys.prefix + "/"
    if not isinstance(key, str) or not key.startswith(prefix):
        return None
    parts = key[len(prefix):].split("/")
    match parts:
        case ["world", "clock"]:
            return KeyInfo("clock", None, None)
        case ["stats", ("world" | "agent" | "supervisor" | "recorder"), *rest] if len(rest) <= 2:
            return KeyInfo("stats", None, None) if all(_TEAM_SEGMENT.fullmatch(x) for x in rest) else None
        case ["world" | "agent" as role, team, agent, leaf]:
            pass
        case ["supervisor", team, "agent", agent, ("guidance" | "patch") as leaf]:
            role = "supervisor"
        case ["supervisor", team, ("pose" | "status" | "coverage" | "claims") as leaf]:
            return KeyInfo(_LEAF_KIND["supervisor", leaf], team, None) if _TEAM_SEGMENT.fullmatch(team) else None
        case _:
            return None
    kind = _LEAF_KIND.get((role, leaf))
    if kind is None or not _TEAM_SEGMENT.fullmatch(team) or not _AGENT_SEGMENT.fullmatch(agent):
        return None
    return KeyInfo(kind, team, int(agent))
