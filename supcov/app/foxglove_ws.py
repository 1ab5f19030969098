"""A minimal Foxglove WebSocket protocol client (subprotocol ``foxglove.sdk.v1``), written from the protocol's
description: serverInfo, advertise, subscribe, binary message data.  The live view's tests and ``supcov bench
view`` watch ``supcov view`` with it as Foxglove would.  Needs the ``websockets`` package (a test dependency)."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01


@dataclass
class Capture:
    server_info: dict | None = None
    channels: dict[int, dict] = field(default_factory=dict)       # channel id → advertised channel
    messages: list[tuple[str, int, dict]] = field(default_factory=list)   # (topic, log time ns, decoded JSON)
    closed_by_server: bool = False


async def connect(url: str, deadline: float):
    """Connect, retrying until the server is up or ``deadline`` (time.monotonic) passes."""
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=2)
        except (OSError, websockets.exceptions.InvalidHandshake, asyncio.TimeoutError):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no Foxglove server at {url}")
            await asyncio.sleep(0.1)  # polling a port that is not open yet; the deadline bounds it


async def capture(url: str, *, connect_timeout: float, run_timeout: float, until=None) -> Capture:
    """Subscribe to every advertised channel and collect messages until the server closes the connection,
    ``until(capture)`` is true, or ``run_timeout`` s pass."""
    out = Capture()
    ws = await connect(url, time.monotonic() + connect_timeout)
    assert ws.subprotocol == SUBPROTOCOL
    end = time.monotonic() + run_timeout
    subs: dict[int, str] = {}
    try:
        while time.monotonic() < end and not (until and until(out)):
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.01, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            except websockets.exceptions.ConnectionClosed:
                out.closed_by_server = True
                break
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg["op"] == "serverInfo":
                    out.server_info = msg
                elif msg["op"] == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        out.channels[ch["id"]] = ch
                        sid = len(subs) + 1
                        subs[sid] = ch["topic"]
                        new.append({"id": sid, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if raw[0] != OP_MESSAGE_DATA:
                continue
            sid, log_ns = struct.unpack_from("<IQ", raw, 1)
            out.messages.append((subs[sid], log_ns, json.loads(raw[13:])))
    finally:
        await ws.close()
    return out
