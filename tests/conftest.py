"""Suite-wide scheduling for `python -m pytest -n 2` (pytest-xdist).

Two things decide the wall time of the suite on 2 cores, neither of them what a test asserts:

* Order.  xdist hands tests out in collection order, so a multi-minute run collected last (the
  multi-host and start-order files sort after everything in tests/supcov) starts when the other
  worker has nothing left and is the whole tail.  Test files are therefore run heaviest first,
  by the largest ``timeout`` mark in each (a test's timeout is sized to what it needs; a ``slow``
  full run counts above any), and everything else after them in collection order.  Tests stay in
  their file's order and each file's tests stay together, so module fixtures are set up once per
  worker as before.

* Shared module fixtures.  A module fixture that starts a whole run (``test_view``'s live run, the
  wheel's build and install, the recorded engine runs of the post-run tools) is built on every
  worker that gets one of the module's tests.  Such modules say ``pytestmark =
  pytest.mark.xdist_group(...)`` and the suite runs with ``--dist loadgroup`` (pyproject.toml), so
  each is built once.

It also gives each xdist worker its own range of TCP ports (``SUPCOV_PORTS``, see
``supcov.zenoh_io.free_tcp_port``), below the kernel's ephemeral range: a port a test picks for a
listener that a child binds later can then be taken meanwhile neither by the other worker nor by any
kernel-picked port (a connection's, or a router's that ``open_router`` picks).
"""

from __future__ import annotations

import os
import signal

import pytest

SLOW_WEIGHT = 10_000  # a `slow` full run outweighs any timeout (s)

# Per process running tests (the xdist controller, "master", and workers gw0, gw1, ...) a block of
# PORT_BLOCK ports from PORT_BASE on, all below Linux's default ephemeral range (32768-60999).
PORT_BASE, PORT_BLOCK, PORT_BLOCKS = 10_000, 4_000, 5


def worker_port_range(worker: str | None) -> str | None:
    """The ``SUPCOV_PORTS`` range of an xdist worker id (None or "master": no xdist); None past the blocks."""
    if worker in (None, "", "master"):
        block = 0
    elif worker.startswith("gw") and worker[2:].isdigit():
        block = 1 + int(worker[2:])
    else:
        return None
    if block >= PORT_BLOCKS:
        return None
    lo = PORT_BASE + block * PORT_BLOCK
    return f"{lo}-{lo + PORT_BLOCK - 1}"


# Set when the worker loads this file, before any test picks a port; children inherit it (harmless:
# open_router does not use the range; a child that picks ports (`supcov bench view`) draws from it too,
# from its own random start, and skips any port bound meanwhile).
_ports = worker_port_range(os.environ.get("PYTEST_XDIST_WORKER"))
if _ports is not None:
    os.environ["SUPCOV_PORTS"] = _ports


def _weight(item: pytest.Item) -> float:
    mark = item.get_closest_marker("timeout")
    w = float(mark.args[0]) if mark and mark.args else 0.0
    if item.get_closest_marker("slow"):
        w += SLOW_WEIGHT
    return w


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    # Every worker collects the same items and sorts them the same way (a stable sort on a key that
    # depends only on the items), which xdist requires.
    by_file: dict[str, list[pytest.Item]] = {}
    for item in items:
        by_file.setdefault(str(item.path), []).append(item)
    weight = {path: max(_weight(i) for i in group) for path, group in by_file.items()}
    order = sorted(by_file, key=lambda path: -weight[path])
    items[:] = [item for path in order for item in by_file[path]]


def pytest_configure(config: pytest.Config) -> None:
    # A suite started from a background job of a non-interactive shell (`cmd &`, nohup) inherits SIGINT
    # ignored, and so would every process the tests start: the tests that stop a child with Ctrl-C (SIGINT)
    # then see it run on (measured: `supcov replay --loop` looping until killed).  Python only installs
    # its KeyboardInterrupt handler where SIGINT was not ignored, so put it back: children then start
    # with SIGINT at its default.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
