"""What every part of the codec checks against: the schema version, the size limits, :class:`WireError`
and :class:`WireContext` (the run's team names and sizes and its grid shape)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from types import MappingProxyType
from typing import Mapping

from supcov.scenario import Scenario, make_grid

# 2: guidance carries the supervisor's pose (sp, sv) and the agent's patch; 3: the pose carries the agent's
# command (cmd), and there is no cmd message any more
SCHEMA_VERSION = 3

# Limits on what a payload may make the decoder build.
MAX_PAYLOAD = 64 * 1024 * 1024   # bytes of one payload
MAX_STR = 256                    # characters of any string (team names are ≤ 32)
MAX_LIST = 65_536                # elements of any one msgpack array
MAX_MAP = 64                     # entries of any one msgpack map (the envelope has < 16)
MAX_POLYLINE_POINTS = 65_536     # waypoints of a Polyline reference
K_MAX = 2 ** 53                  # ticks and patch ticks (k · dt stays exact far beyond any run)
SEQ_MAX = 2 ** 63 - 1            # sequence numbers (int64 for readers in other languages)
# Budget of list elements + map entries per payload: a 64 MiB payload of tiny maps
# would otherwise become gigabytes of Python objects before any field is checked.
# The largest message (coverage, ~9 items per window, one window per agent) stays well inside.
ITEMS_BASE = 256
ITEMS_PER_AGENT = 16

DTYPE = "<f8"
_ITEMSIZE = 8


class WireError(ValueError):
    """A payload that cannot be encoded or is not a valid message; the text names the field."""


@dataclass(frozen=True)
class WireContext:
    """What decoding checks ids and sizes against: built once per run from its scenario."""

    teams: Mapping[str, int]     # team name → number of agents
    grid_shape: tuple[int, int]  # (ny, nx) cells

    def __post_init__(self) -> None:
        teams = dict(self.teams)
        if not all(isinstance(n, str) and type(s) is int and s >= 0 for n, s in teams.items()):
            raise ValueError(f"teams must map names to sizes ≥ 0, got {teams!r}")
        ny, nx = self.grid_shape
        if not (type(ny) is int and type(nx) is int and ny > 0 and nx > 0):
            raise ValueError(f"grid_shape must be two positive ints, got {self.grid_shape!r}")
        object.__setattr__(self, "teams", MappingProxyType(teams))  # read-only: shared by every decode
        object.__setattr__(self, "grid_shape", (ny, nx))

    @classmethod
    def from_scenario(cls, sc: Scenario) -> "WireContext":
        return cls(teams={t.name: t.size for t in sc.teams}, grid_shape=tuple(make_grid(sc).shape))

    @cached_property
    def n_agents(self) -> int:
        return sum(self.teams.values())

    @cached_property
    def max_items(self) -> int:
        """Budget of list elements + map entries in one payload (see ITEMS_BASE)."""
        return ITEMS_BASE + ITEMS_PER_AGENT * max(self.teams.values(), default=0)
