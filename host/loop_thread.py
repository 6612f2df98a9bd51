"""A runtime driver whose link runs in an asyncio loop on a thread of its own (the servo link,
the remote-I/O poller): the scan only touches what the loop leaves for it, never the network."""

from __future__ import annotations

import asyncio
import threading

__all__ = ["LoopThread"]


class LoopThread:
    """Subclasses give ``async _run()``, which returns once ``_stop`` is set, and a
    ``thread_name``."""

    thread_name = "link"
    _thread: threading.Thread | None = None
    _loop: asyncio.AbstractEventLoop | None = None
    _stop: asyncio.Event | None = None

    def open(self, image) -> None:
        self._thread = threading.Thread(target=lambda: asyncio.run(self._main()),
                                        name=self.thread_name, daemon=True)
        self._thread.start()

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        await self._run()

    async def _run(self) -> None:
        raise NotImplementedError

    async def _sleep(self, seconds: float) -> None:
        """Wait ``seconds``, or less when the link is being closed."""
        try:
            await asyncio.wait_for(self._stop.wait(), seconds)
        except asyncio.TimeoutError:
            pass

    def close(self) -> None:
        if self._thread is None:
            return                           # never opened, or closed already
        if self._loop is not None and self._stop is not None:
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:
                pass                         # the loop has ended by itself
        self._thread.join(5.0)
        self._thread = None
