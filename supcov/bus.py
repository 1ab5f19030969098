"""A synchronous in-memory bus with the same key expressions as the Zenoh network.

The in-process engine wires the pure cores through it exactly as the nodes are
wired through Zenoh: each core declares ``{key: handler}`` for its inputs, and
every published message also goes to the taps (the run log, like the recorder).
Handlers only store or buffer; the cores act when the engine calls their step.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Callable

Handler = Callable[[Any], None]


class Bus:
    def __init__(self) -> None:
        self._subs: dict[str, list[Handler]] = defaultdict(list)
        self._taps: list[Callable[[str, Any], None]] = []

    def subscribe(self, key: str, handler: Handler) -> None:
        self._subs[key].append(handler)

    def wire(self, inputs: dict[str, Handler]) -> None:
        for key, handler in inputs.items():
            self.subscribe(key, handler)

    def tap(self, fn: Callable[[str, Any], None]) -> None:
        self._taps.append(fn)

    def publish(self, key: str, msg: Any) -> None:
        for fn in self._taps:
            fn(key, msg)
        for handler in self._subs.get(key, ()):
            handler(msg)
