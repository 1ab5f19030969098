"""docs/messages.md must describe exactly what supcov.wire encodes: kinds, keys, fields, types, units."""

from __future__ import annotations

import math
import re
from pathlib import Path

import msgpack
import numpy as np
import pytest

from supcov import wire
from supcov.wire import schemas
from supcov.keys import Keys
from supcov.messages import (EMPTY2, AgentCmd, AgentPose, AgentState, Claims, Clock, CoverageIncrement, Guidance,
                             Patch, Status, SupervisorPose)
from supcov.reference import MinJerk, Polyline
from supcov.transition import Mode

DOC = Path(__file__).resolve().parents[2] / "docs" / "messages.md"
# A fields cell is "`name` type unit (note); ..."; notes may hold anything but parentheses.
NOTE = re.compile(r"\s*\([^()]*\)")
FIELD = re.compile(r"`(?P<name>[^`]+)` (?P<type>\S+) (?P<unit>\S+)")


def _section(title: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    parts = re.split(r"^## ", text, flags=re.M)
    for p in parts:
        if p.startswith(title):
            return p
    raise AssertionError(f"docs/messages.md has no section '## {title}'")


def _table(section: str, first_header: str) -> list[dict[str, str]]:
    """Rows of the first markdown table in ``section`` whose first header cell is ``first_header``."""
    lines = [ln.strip() for ln in _section(section).splitlines()]
    for i, ln in enumerate(lines):
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if ln.startswith("|") and cells[0] == first_header:
            header, rows = cells, []
            for body in lines[i + 2:]:
                if not body.startswith("|"):
                    break
                row = [c.strip() for c in body.strip("|").split("|")]
                assert len(row) == len(header), f"row {body!r} has {len(row)} cells, header has {len(header)}"
                rows.append(dict(zip(header, row)))
            return rows
    raise AssertionError(f"no table starting with '{first_header}' in section {section!r}")


def _code(cell: str) -> str:
    m = re.fullmatch(r"`([^`]+)`", cell)
    assert m, f"expected a single `code` cell, got {cell!r}"
    return m.group(1)


def _fields(cell: str) -> tuple[tuple[str, str, str], ...]:
    """`name` type unit (note); ... → ((name, type, unit), ...), refusing anything unparsed."""
    out = []
    for entry in NOTE.sub("", cell).split(";"):
        m = FIELD.fullmatch(entry.strip())
        assert m, f"cannot parse field {entry.strip()!r} of {cell!r}"
        out.append((m.group("name"), m.group("type"), m.group("unit")))
    return tuple(out)


def _key_template(kind: str) -> str:
    keys = Keys(run="RUN")
    if kind == "stats":  # keyed by role and process name, not by message ids
        return keys.stats("ROLE").replace("RUN", "<run>").replace("ROLE", "<role>") + "[/<team>[/<agent>]]"
    ids = schemas._BY_KIND[kind].ids
    args = {(): (), ("team",): ("TEAM",), ("team", "agent"): ("TEAM", 987654)}[ids]
    key = getattr(keys, kind)(*args)
    return key.replace("RUN", "<run>").replace("TEAM", "<team>").replace("987654", "<agent>")


MESSAGES = {row["kind"]: row for row in map(lambda r: dict(r, kind=_code(r["kind"])), _table("Message table", "kind"))}


def test_every_kind_is_documented_once():
    rows = _table("Message table", "kind")
    assert len(rows) == len(MESSAGES), "a kind is documented twice"
    assert list(MESSAGES) == list(wire.KINDS)


@pytest.mark.parametrize("kind", wire.KINDS)
def test_row_matches_codec(kind):
    row = MESSAGES[kind]
    assert _code(row["class"]) == wire.CLASSES[kind].__name__
    assert _code(row["key"]) == _key_template(kind)
    assert _fields(row["fields"]) == wire.schema()[kind]
    assert "→" in row["publisher → subscribers"] and row["sent"]


def test_envelope_table_matches_codec():
    rows = _table("Payloads", "field")
    assert tuple((_code(r["field"]), r["type"], r["unit"]) for r in rows) == wire.ENVELOPE


def test_reference_table_matches_codec():
    rows = {_code(r["kind"]): r for r in _table("References", "kind")}
    assert list(rows) == list(wire.REF_FIELDS)
    for kind, row in rows.items():
        assert _code(row["class"]) == wire.REF_CLASSES[kind].__name__
        assert _fields(row["fields"]) == wire.REF_FIELDS[kind]


def _one_of_each() -> list:
    return [
        Clock(t=0.0, k=0, dt=0.05),
        AgentState(t=0.0, k=0, team="a", agent=0, x=0.0, y=0.0, theta=0.0, neighbours=EMPTY2),
        AgentPose(t=0.0, k=0, team="a", agent=0, p=np.zeros(2), theta=0.0, mode=Mode.TRACKING, gamma=0.0,
                  sense=0.0, u=np.zeros(2), lhat=math.nan, cmd=AgentCmd(t=0.0, k=0, team="a", agent=0, v=0.0, omega=0.0)),
        Guidance(t=0.0, k=0, team="a", agent=0, mode=Mode.TRACKING, t_switch=0.0,
                 reference=MinJerk((0, 0), (1, 1), 0.0, 1.0), patch_k=-1),
        Guidance(t=0.0, k=0, team="a", agent=0, mode=Mode.TRACKING, t_switch=0.0,
                 reference=Polyline(((0, 0), (1, 1)), 0.0, 1.0), patch_k=-1),
        Patch(t=0.0, k=0, team="a", agent=0, epoch=0.0, i0=0, j0=0, a=np.zeros((1, 1))),
        SupervisorPose(t=0.0, k=0, team="a", p=np.zeros(2), v=np.zeros(2)),
        Status(t=0.0, k=0, team="a", covered_fraction=0.0, e=0.0, modes={1: 1}, done=False, lost=[]),
        CoverageIncrement(t=0.0, k=0, team="a", windows=[(0, 0, np.zeros((1, 1)))]),
        Claims(t=0.0, k=0, team="a", targets=EMPTY2, covering=EMPTY2),
    ]


@pytest.mark.parametrize("msg", _one_of_each(), ids=lambda m: type(m).__name__)
def test_encoder_emits_exactly_the_documented_fields(msg):
    """The schema the doc is checked against is what the encoder really writes."""
    kind = wire.kind_of(msg)
    m = msgpack.unpackb(wire.encode(msg, 0))
    documented = [name for name, _, _ in wire.ENVELOPE] + [f[0] for f in _fields(MESSAGES[kind]["fields"])]
    assert sorted(m) == sorted(set(documented))
    if isinstance(msg, Guidance):
        ref_kind = m["ref"]["kind"]
        assert sorted(m["ref"]) == sorted(f[0] for f in wire.REF_FIELDS[ref_kind])
