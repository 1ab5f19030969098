"""Child process for tests/supcov/test_zenoh_io.py (not a test module).

    python zenoh_child.py MODE ROUTER_ENDPOINT KEY

MODE:
  hold    declare a liveliness token on KEY, print "ready", wait for SIGINT/SIGTERM
          (the parent SIGKILLs or SIGSTOPs it), then close and print "closed"
  return  declare subscribers, a liveliness subscriber and a token, then return from main
  raise   the same, then raise inside the session block (close on the error path)
  sync    the same as return, with the synchronous ``with ZenohNode`` form
  order   (30 s lease) subscribe to KEY/** and watch KEY/**'s liveliness, print "ready", and once KEY/end
          arrives print the arrival order as one JSON list ("data:<seq>", "hi", "gone"), then exit

The node shape the real processes use: main(conf, ...) apart from argument parsing,
asyncio main, signals set an event, the session closes in ``finally``.
"""

from __future__ import annotations

import asyncio
import sys

from supcov import zenoh_io as zio


def _declare_all(node: zio.ZenohNode, key: str, inbox: zio.Inbox, alive: zio.LivelinessInbox) -> None:
    node.subscribe(f"{key}/**", inbox.on_sample)
    node.subscribe(key, lambda k, p: None)
    node.watch_liveliness(f"{key}/**", alive.on_appeared, alive.on_gone)
    node.declare_token(key)
    node.publisher(f"{key}/out").put(b"hello")


async def order(conf, key: str) -> None:
    """Record the order in which data samples, the KEY/hi sample and a token's DELETE arrive."""
    import json

    inbox, alive = zio.Inbox(), zio.LivelinessInbox()
    async with zio.ZenohNode(conf) as node:
        node.subscribe(f"{key}/**", inbox.on_sample)
        node.watch_liveliness(f"{key}/**", alive.on_appeared, alive.on_gone, history=False)
        print("ready", flush=True)
        seen: list[tuple[float, str]] = []
        while True:
            await inbox.wait(timeout=0.2)
            for m in inbox.drain():
                tail = m.key.rsplit("/", 1)[-1]
                seen.append((m.t, f"data:{int.from_bytes(m.payload[:4], 'little')}" if tail == "data" else tail))
            for ev in alive.drain():
                if not ev.alive:
                    seen.append((ev.t, "gone"))
            if any(what == "end" for _, what in seen):
                break
    # Both bridges stamp on arrival with the same clock: sorted by stamp is the order of arrival.
    print(json.dumps([what for _, what in sorted(seen, key=lambda x: x[0])]), flush=True)


async def amain(conf, mode: str, key: str) -> None:
    stop = asyncio.Event()
    sigs = zio.install_stop_signals(asyncio.get_running_loop(), stop)
    try:
        async with zio.ZenohNode(conf) as node:
            inbox, alive = zio.Inbox(), zio.LivelinessInbox()
            if mode == "hold":
                node.declare_token(key)
                node.subscribe(f"{key}/**", inbox.on_sample)  # would keep a careless process alive
                print("ready", flush=True)
                await stop.wait()
            else:
                _declare_all(node, key, inbox, alive)
                print("ready", flush=True)
                if mode == "raise":
                    raise RuntimeError("deliberate failure inside the session block")
    finally:
        sigs.remove()
    print("closed", flush=True)


def main(conf, mode: str, key: str) -> None:
    if mode == "order":
        asyncio.run(order(conf, key))
        return
    if mode == "sync":
        with zio.ZenohNode(conf) as node:
            _declare_all(node, key, zio.Inbox(), zio.LivelinessInbox())
            print("ready", flush=True)
        print("closed", flush=True)
        return
    asyncio.run(amain(conf, mode, key))


if __name__ == "__main__":
    _mode, _endpoint, _key = sys.argv[1:4]
    # "order" is stopped (SIGSTOP) while a backlog builds up: a long lease keeps its session meanwhile.
    main(zio.make_config(zio.ZenohArgs(mode="client", connect=[_endpoint],
                                       **({"lease_ms": 30_000} if _mode == "order" else {}))), _mode, _key)
