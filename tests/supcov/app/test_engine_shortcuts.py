"""The in-process engine's speed shortcuts change no bit of a run.

A uniform φ reaches the coverage law and the field statistics as one float instead of a per-cell
array (supcov.field.uniform_value); forcing the general per-cell path on the same run must give the
same poses, commands, world states, statuses and fields, compared as raw float64 bytes (so even the
sign of a zero counts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from supcov.app.engine import Engine
from supcov.scenario import parse_scenario

TINY = Path(__file__).resolve().parents[2] / "data" / "tiny.toml"
ARRAYS = ("p", "theta", "gamma", "sense", "mode", "u", "lhat", "cmd", "ps", "wstate")


def _bytes_of_run(engine: Engine, ticks: int) -> dict[str, bytes]:
    res = engine.run(max_ticks=ticks)
    arr = res.log.arrays()
    out = {name: np.ascontiguousarray(getattr(arr, name)).tobytes() for name in ARRAYS}
    out["error"] = b"".join(e.tobytes() for e in arr.error)
    out["covered"] = b"".join(c.tobytes() for c in arr.covered)
    out["fields"] = b"".join(s.field.a.tobytes() for s in res.supervisors)
    out["agent fields"] = b"".join(a.field.a.tobytes() for a in engine.agents)
    return out


@pytest.mark.timeout(120)
@pytest.mark.parametrize("base", [1.0, 0.7])
def test_a_uniform_phi_as_one_float_gives_the_per_cell_paths_run_bit_for_bit(base):
    text = TINY.read_text().replace("base = 1.0 ", f"base = {base} ")
    sc = parse_scenario(text, origin=f"tiny with phi = {base}")
    fast, general = Engine(sc), Engine(sc)
    # The shortcut is what the engine uses on this scenario ...
    assert all(a._phi_w == base for a in fast.agents)
    assert all(s.field._phi_area_value == base * s.grid.cell_area for s in fast.supervisors)
    # ... and the general path is the array one.
    for a in general.agents:
        a._phi_w = a.phi
    for s in general.supervisors:
        s.field._phi_area_value = None
    # 500 ticks: agents cover (cells cross A*, so the covered statistics update) and the first deployments start.
    a, b = _bytes_of_run(fast, 500), _bytes_of_run(general, 500)
    assert a.keys() == b.keys()
    for name in a:
        assert a[name] == b[name], f"{name} differs between the uniform-φ shortcut and the per-cell path"
    arr = fast.log.arrays()
    assert np.nanmax(arr.covered[0]) > 0.05 and (arr.mode == 3).any()  # the run did cover and deploy
