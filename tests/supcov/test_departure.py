"""What a departing process relies on (supcov.node.serve): the final stats report it puts right before its
session closes is delivered, beside its token's DELETE. Real router, loopback; the order of the two and
their distance are printed (docs/choices.md, Losing a process, has the measured figures), not asserted."""

from __future__ import annotations

import asyncio
import uuid

import pytest

from supcov import zenoh_io as zio
from supcov.node import STATS_PRIORITY

DEPARTURES = 10
WAIT = 60.0   # s: bound on each wait (each ends when its event comes; a loaded host is slow to connect)


async def _until(cond, bridge, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + WAIT
    while not cond():
        left = deadline - loop.time()
        assert left > 0, f"no {what} within {WAIT} s"
        await bridge.wait(timeout=min(left, 0.5))


@pytest.mark.timeout(240)
def test_a_report_put_just_before_the_session_closes_arrives_beside_its_token_s_delete():
    root = f"supcov/test-{uuid.uuid4().hex[:8]}"
    with zio.open_router() as router:
        args = router.client_args(lease_ms=60_000)   # a starved test process must not lose its own link

        async def run() -> list[float]:
            reports, tokens = zio.Inbox(), zio.LivelinessInbox()
            got: dict[str, list] = {}
            gaps = []

            def take() -> None:
                for m in reports.drain():
                    got.setdefault(m.key.rsplit("/", 1)[-1], []).append(("report", m.payload, m.t))
                for ev in tokens.drain():
                    got.setdefault(ev.key.rsplit("/", 1)[-1], []).append(("up" if ev.alive else "gone", None, ev.t))

            async with zio.ZenohNode(args) as rx:
                rx.subscribe(f"{root}/stats/*", reports.on_sample)
                rx.watch_liveliness(f"{root}/alive/*", tokens.on_appeared, tokens.on_gone, history=False)
                for i in range(DEPARTURES):
                    name = f"p{i}"
                    tx = zio.ZenohNode(args)
                    await tx.__aenter__()
                    try:
                        tx.declare_token(f"{root}/alive/{name}")
                        pub = tx.publisher(f"{root}/stats/{name}", priority=STATS_PRIORITY)
                        assert await pub.wait_matched(WAIT)
                        await _until(lambda: (take(), any(w == "up" for w, _, _ in got.get(name, [])))[1],
                                     tokens, f"token of {name}")
                        pub.put(b"final " + name.encode())
                    finally:
                        await tx.__aexit__(None, None, None)     # as serve() ends: the report, then the close
                    done = lambda: (take(), {w for w, _, _ in got.get(name, [])} >= {"report", "gone"})[1]  # noqa: E731
                    await _until(done, tokens, f"final report and DELETE of {name}")
                    seen = got[name]
                    assert [p for w, p, _ in seen if w == "report"] == [b"final " + name.encode()]
                    t = {w: ts for w, _, ts in seen}
                    gaps.append(t["report"] - t["gone"])
            return gaps

        gaps = asyncio.run(run())
    after = [g for g in gaps if g > 0]
    print(f"{len(gaps)} departures: the report after the DELETE in {len(after)}, by at most "
          f"{max(after, default=0) * 1e3:.2f} ms; before it by at most {max([-g for g in gaps if g <= 0], default=0) * 1e3:.2f} ms")
