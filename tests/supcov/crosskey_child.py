"""Child processes for tests/supcov/test_crosskey.py (not a test module).

    python crosskey_child.py router PORT            a router announcing a 1 s lease
    python crosskey_child.py driver PORT            puts "<key>:<i>" on t/in/{clock,state,guidance} every 10 ms
    python crosskey_child.py victim PORT            a ZenohNode (3 s lease) subscribed to those keys, with
                                                    publishers and a token; prints each sample that arrives
                                                    on a key other than the one in its payload

The leases are those of a supcov run before this fix: a client hears its router's 1 s
lease, the router hears the client's 3 s one.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time

import zenoh

from supcov import zenoh_io as zio

IN_KEYS = ("guidance", "state", "clock")  # the victim declares them in this order
OUT_KEYS = ("pose", "cmd")


def _conf(mode: str, port: int, lease: int) -> zenoh.Config:
    args = zio.ZenohArgs(mode=mode, connect=[] if mode == "router" else [f"tcp/127.0.0.1:{port}"],
                         listen=[f"tcp/127.0.0.1:{port}"] if mode == "router" else [], lease_ms=lease)
    return zio.make_config(args)


async def victim(port: int) -> None:
    n = {"ok": 0, "bad": 0}
    async with zio.ZenohNode(_conf("client", port, 3000)) as z:
        for name in IN_KEYS:
            sub_key = f"t/in/{name}"

            def on_sample(key: str, payload: bytes, sub_key: str = sub_key) -> None:
                text = payload.decode()
                if key != sub_key or not text.startswith(sub_key + ":"):
                    n["bad"] += 1
                    print(f"MISDELIVERED subscription={sub_key} key={key} payload={text}", flush=True)
                else:
                    n["ok"] += 1

            z.subscribe(sub_key, on_sample)
        pubs = [z.publisher(f"t/out/{x}") for x in OUT_KEYS]
        z.declare_token("t/alive/victim")
        print("ready", flush=True)
        i = 0
        while True:
            for p in pubs:
                p.put(f"{p.key}:{i}".encode())
            i += 1
            await asyncio.sleep(0.01)
            if i % 20 == 0:
                print(json.dumps({"ok": n["ok"], "bad": n["bad"], "reopened": z.reopened,
                                  "stale": z.stale_samples}), flush=True)


def main() -> None:
    role, port = sys.argv[1], int(sys.argv[2])
    if role == "router":
        with zenoh.open(_conf("router", port, 1000)):
            print("ready", flush=True)
            while True:
                time.sleep(1)
    elif role == "driver":
        with zenoh.open(_conf("client", port, 3000)) as s:
            pubs = [s.declare_publisher(f"t/in/{x}") for x in reversed(IN_KEYS)]
            print("ready", flush=True)
            i = 0
            while True:
                for p in pubs:
                    p.put(f"{p.key_expr}:{i}".encode())
                i += 1
                time.sleep(0.01)
    else:
        asyncio.run(victim(port))


if __name__ == "__main__":
    main()
