"""A runtime driver whose link runs in an asyncio loop on a thread of its own (the servo link,
the remote-I/O poller): the scan only touches what the loop leaves for it, never the network."""

from __future__ import annotations

import asyncio
import threading

__all__ = ["LoopThread"]


class LoopThread:
    """Subclasses give ``async _run()``, which returns once ``_stop`` is set, and a
    ``thread_name``. ``close()`` may come at any time after ``open()``, even before the loop
    has started: the link then stops as soon as it starts."""

    thread_name = "link"
    _thread: threading.Thread | None = None
    _loop: asyncio.AbstractEventLoop | None = None
    _stop: asyncio.Event | None = None

    def open(self, image) -> None:
        self._closing = threading.Event()       # close() asked for it
        self._ready = threading.Event()         # the loop and its stop event exist
        self._thread = threading.Thread(target=self._thread_main, name=self.thread_name,
                                        daemon=True)
        self._thread.start()

    def _thread_main(self) -> None:
        try:
            asyncio.run(self._main())
        finally:
            self._ready.set()                   # close() never waits on a thread that ended

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._wakes: dict[str, asyncio.Event] = {}
        self._ready.set()
        if self._closing.is_set():              # closed before the loop was running
            self._stop.set()
        await self._run()

    async def _run(self) -> None:
        raise NotImplementedError

    async def _sleep(self, seconds: float, channel: str = "") -> None:
        """Wait ``seconds``, or less when the link is being closed or ``wake(channel)`` was
        called (since the last sleep of that channel ended: a call while the loop was busy
        ends the next sleep at once, so none is lost). A link with several loops (one per
        remote module) gives each its own channel."""
        if self._stop.is_set():
            return
        ev = self._wake_event(channel)
        try:
            await asyncio.wait_for(ev.wait(), seconds)
        except asyncio.TimeoutError:
            pass
        if not self._stop.is_set():          # (closing: every sleep ends at once from now)
            ev.clear()

    def _wake_event(self, channel: str) -> asyncio.Event:
        """``channel``'s wake-up event (made in the loop on first use)."""
        ev = self._wakes.get(channel)
        if ev is None:
            ev = self._wakes[channel] = asyncio.Event()
        return ev

    def wake(self, channel: str = "") -> None:
        """From any thread: end the current (or next) ``_sleep`` of ``channel`` now, to send
        what the scan has just queued without waiting for the next poll."""
        loop = self._loop
        if loop is not None:
            try:
                loop.call_soon_threadsafe(self._wake_in_loop, channel)
            except RuntimeError:
                pass                         # the loop has ended

    def _wake_in_loop(self, channel: str | None) -> None:
        """In the loop: set ``channel``'s event (every channel's, and the ones made from now
        on, once ``_stop`` is set)."""
        if self._stop.is_set():
            for ev in self._wakes.values():
                ev.set()
            return
        self._wake_event(channel).set()

    def close(self) -> None:
        if self._thread is None:
            return                           # never opened, or closed already
        self._closing.set()
        # the loop may not be running yet: wait until it is (or its thread has ended)
        while not self._ready.wait(0.05) and self._thread.is_alive():
            pass
        if self._loop is not None and self._stop is not None:
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
                self._loop.call_soon_threadsafe(self._wake_in_loop, None)
            except RuntimeError:
                pass                         # the loop has ended by itself
        self._thread.join(5.0)
        self._thread = None
