"""SIGINT/SIGTERM as an asyncio stop event (ros2-launch style: a second signal kills)."""

from __future__ import annotations

import asyncio
import signal
from typing import Iterable



class StopSignals:
    """Handle returned by :func:`install_stop_signals`."""

    def __init__(self, loop: asyncio.AbstractEventLoop, stop_event: asyncio.Event, sigs: Iterable[int], escalate: bool):
        self._loop = loop
        self._stop = stop_event
        self._sigs = tuple(sigs)
        self._escalate = escalate
        self.signum: int | None = None  # the first signal received
        for s in self._sigs:
            loop.add_signal_handler(s, self._on_signal, s)

    def _on_signal(self, signum: int) -> None:
        if self.signum is None or not self._escalate:
            self.signum = self.signum or signum
            self._stop.set()
            return
        # A second signal while shutting down (ros2-launch style SIGINT → SIGTERM): hand
        # it to the default disposition – SIGTERM terminates, SIGINT raises
        # KeyboardInterrupt, which asyncio.run turns into cancellation of the main task.
        self.remove()
        signal.raise_signal(signum)

    def remove(self) -> None:
        for s in self._sigs:
            try:
                self._loop.remove_signal_handler(s)
            except (RuntimeError, ValueError):  # loop closed / not main thread
                pass


def install_stop_signals(
    loop: asyncio.AbstractEventLoop,
    stop_event: asyncio.Event,
    signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM),
    *,
    escalate: bool = True,
) -> StopSignals:
    """SIGINT/SIGTERM set ``stop_event`` (main then shuts down cleanly); a repeat kills.

    Call from the main thread with the running loop (``asyncio.get_running_loop()``).
    """
    return StopSignals(loop, stop_event, signals, escalate)
