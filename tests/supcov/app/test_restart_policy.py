"""The launcher's restart policy as the README states it: 0.5 s doubling to 5 s, at most --max-restarts = 5."""

from __future__ import annotations

from supcov.app.cli import build_parser
from supcov.app.launch import restart_delay


def test_backoff_starts_at_half_a_second_doubles_and_stops_at_five():
    assert [restart_delay(n) for n in range(1, 8)] == [0.5, 1.0, 2.0, 4.0, 5.0, 5.0, 5.0]


def test_restart_is_off_by_default_and_max_restarts_defaults_to_five():
    ns = build_parser().parse_args(["run"])
    assert ns.max_restarts == 5 and not ns.restart
    assert build_parser().parse_args(["run", "--restart", "--max-restarts", "2"]).max_restarts == 2
