"""Key expressions of a run (architecture §2), the same for the in-memory bus and Zenoh.

Everything of one run lives under ``<root>/<run>/``; several runs can share one
Zenoh network.  The functions return plain strings.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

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
