"""Hand samples from Zenoh's threads to one asyncio consumer, never blocking the producer.

Zenoh calls callbacks on its own Python threads.  Callbacks here never block, await or call
Zenoh; they push onto a :class:`Bridge` (a deque guarded by a lock) and wake the asyncio loop
with ``call_soon_threadsafe`` only on the empty → non-empty transition.  No Zenoh import:
the bridge is plain threading + asyncio.
"""

from __future__ import annotations

import asyncio
import collections
import threading
import time
from typing import Callable, Generic, NamedTuple, TypeVar

T = TypeVar("T")


class Message(NamedTuple):
    key: str
    payload: bytes
    t: float  # arrival time (Bridge clock, monotonic by default)


class LivelinessEvent(NamedTuple):
    key: str
    alive: bool  # True: token appeared, False: token gone
    t: float


class Bridge(Generic[T]):
    """Hand items from Zenoh threads to one asyncio consumer, never blocking the producer.

    ``push`` (any thread) appends under a lock and wakes the loop with
    ``call_soon_threadsafe`` only when a consumer is waiting in :meth:`wait` (it registered
    a future because the queue was empty), once per wait: items that arrive while the
    consumer is busy cost no wake-up, it finds them on its next :meth:`wait`.  The consumer
    takes everything with :meth:`drain`.  ``maxlen=None`` is unbounded (lockstep: nothing
    may be lost); with ``maxlen`` the *oldest* item is dropped and counted (realtime: newest
    data wins).  The loop is the running one at the first ``wait``/``get`` unless given.

    Fewer wake-ups: a wake-up of the loop costs a consumer about as much CPU as decoding a
    message, and a node that needs N messages before it can act was woken up to N times.
    :attr:`wake_at` (set by the consumer between waits) is how many *waking* items must be
    queued since the last drain before a waiting consumer is woken; an item pushed with
    ``wakes=False`` is queued but never wakes anyone.  A consumer sets ``wake_at`` to a lower
    bound of what it still needs (never more: an item that does not come is then waited for
    until the wait's timeout), and a wait that times out still finds what is queued.
    """

    def __init__(self, maxlen: int | None = None, *, loop: asyncio.AbstractEventLoop | None = None) -> None:
        if maxlen is not None and maxlen < 1:
            raise ValueError(f"maxlen must be >= 1 or None, got {maxlen}")
        self.maxlen = maxlen
        self._q: collections.deque[T] = collections.deque()
        # The lock makes "the queue is empty, so I wait" (consumer) and "append, then wake
        # whoever waits" (producers) one step each; without it a wake-up can be lost.
        self._lock = threading.Lock()
        self._loop = loop
        self._waiters: list[asyncio.Future] = []  # futures of consumers waiting on an empty queue
        self.wake_at = 1    # waking items queued since the last drain that wake a waiting consumer
        self._waking = 0    # waking items queued since the last drain
        self.received = 0
        self.dropped = 0
        self.errors = 0

    # producer side (Zenoh threads) -------------------------------------------------
    def push(self, item: T, wakes: bool = True) -> None:
        """Queue ``item``; never raises, never blocks beyond a short lock.  ``wakes=False``: never wake the consumer."""
        try:
            with self._lock:
                if self.maxlen is not None and len(self._q) >= self.maxlen:
                    self._q.popleft()
                    self.dropped += 1
                self._q.append(item)
                self.received += 1
                waiters = None
                if wakes:
                    self._waking += 1
                    if self._waiters and self._waking >= self.wake_at:
                        # each wait is woken once; later items find enough queued
                        waiters, self._waiters = self._waiters, []
                loop = self._loop
            if waiters and loop is not None:
                try:
                    loop.call_soon_threadsafe(_wake, waiters)
                except RuntimeError:  # loop closed during shutdown: nobody is waiting
                    pass
        except BaseException:  # noqa: BLE001 - a callback must never raise into Zenoh
            self.errors += 1

    # consumer side (event loop) ----------------------------------------------------
    def _bind(self) -> asyncio.AbstractEventLoop:
        loop = asyncio.get_running_loop()
        if self._loop is None:
            with self._lock:
                self._loop = loop
        elif self._loop is not loop:
            raise RuntimeError("a Bridge serves one event loop")
        return loop

    def __len__(self) -> int:
        return len(self._q)

    def drain(self, max_items: int | None = None) -> list[T]:
        """Take up to ``max_items`` (all by default) queued items, oldest first."""
        with self._lock:
            if max_items is None or max_items >= len(self._q):
                items = list(self._q)
                self._q.clear()
                self._waking = 0
            else:
                items = [self._q.popleft() for _ in range(max_items)]
                self._waking = min(self._waking, len(self._q))
        return items

    def _enough(self) -> bool:
        return self._waking >= self.wake_at

    def _forget(self, fut: asyncio.Future) -> None:
        with self._lock:
            try:
                self._waiters.remove(fut)
            except ValueError:  # already taken by a push
                pass

    async def wait(self, timeout: float | None = None) -> bool:
        """Wait until :attr:`wake_at` waking items are queued; on timeout (s), whether anything is queued."""
        if self._enough():
            return True  # the common case under load: no future, no timer
        loop = self._bind()
        deadline = None if timeout is None else loop.time() + timeout
        while True:
            fut = loop.create_future()
            with self._lock:
                if self._enough():
                    return True
                self._waiters.append(fut)
            timer = None
            if deadline is not None:
                remaining = deadline - loop.time()
                if remaining <= 0:
                    self._forget(fut)
                    return bool(self._q)
                # One timer handle per wait (asyncio.timeout would add a context manager and a
                # task cancellation on expiry): it resolves the future with False.
                timer = loop.call_at(deadline, _expire, fut)
            try:
                await fut
            finally:
                if timer is not None:
                    timer.cancel()
                self._forget(fut)
            if self._enough():
                return True
            if deadline is not None and loop.time() >= deadline:
                return bool(self._q)

    async def get(self, timeout: float | None = None) -> T:
        """The oldest item, waiting for one; :class:`TimeoutError` after ``timeout``."""
        while True:
            if not await self.wait(timeout):
                raise TimeoutError("no message within timeout")
            items = self.drain(1)
            if items:
                return items[0]

    def stats(self) -> dict[str, int]:
        return {
            "received": self.received,
            "dropped_messages": self.dropped,
            "callback_errors": self.errors,
            "queued": len(self._q),
        }


class _StampedBridge(Bridge[T]):
    """A bridge whose items carry the arrival time from ``clock``."""

    def __init__(
        self,
        maxlen: int | None = None,
        *,
        loop: asyncio.AbstractEventLoop | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(maxlen, loop=loop)
        self.clock = clock  # e.g. time.time_ns for a recorder's log time


class Inbox(_StampedBridge[Message]):
    """Bridge of :class:`Message`; pass ``inbox.on_sample`` to :meth:`ZenohNode.subscribe`."""

    quiet: frozenset[str] = frozenset()
    """Keys whose samples are queued without waking the consumer (it takes them with the next ones); change it
    with :meth:`set_quiet`."""

    def set_quiet(self, keys: frozenset[str]) -> None:
        """Make ``keys`` the quiet ones; queued samples of keys no longer quiet count as waking from now on
        (one that came, quiet, just before the change would otherwise wait for the next wake-up or timeout)."""
        if keys == self.quiet:
            return
        with self._lock:
            self._waking += sum(1 for m in self._q if m.key in self.quiet and m.key not in keys)
            self.quiet = keys

    def on_sample(self, key: str, payload: bytes) -> None:
        self.push(Message(key, payload, self.clock()), key not in self.quiet)


class LivelinessInbox(_StampedBridge[LivelinessEvent]):
    """Bridge of :class:`LivelinessEvent`; pass ``on_appeared``/``on_gone`` to ``watch_liveliness``."""

    def on_appeared(self, key: str) -> None:
        self.push(LivelinessEvent(key, True, self.clock()))

    def on_gone(self, key: str) -> None:
        self.push(LivelinessEvent(key, False, self.clock()))


def _wake(waiters: list[asyncio.Future]) -> None:
    """On the loop: an item was queued; wake every consumer that was waiting for one."""
    for fut in waiters:
        if not fut.done():
            fut.set_result(True)


def _expire(fut: asyncio.Future) -> None:
    """On the loop: a wait's timeout passed."""
    if not fut.done():
        fut.set_result(False)
