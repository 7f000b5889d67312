"""Capped capture of a controller's stdout/stderr: keep the last bytes, count all of them.

A controller can print without end. We read its output on a thread into a ring buffer that keeps
the tail (what a participant needs to see a traceback), count the bytes, and stop reading after a
read cap: from then on the controller blocks on its own writes, which costs only its own budget,
not the worker's CPU or disk (no Docker log driver writes anything).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

TRUNCATION_NOTE = "[... earlier output dropped ...]\n"


class LogBuffer:
    """Thread-safe tail of a byte stream."""

    def __init__(self, tail_bytes: int, read_cap: int) -> None:
        self._tail_bytes = tail_bytes
        self._read_cap = read_cap
        self._chunks = bytearray()
        self._lock = threading.Lock()
        self.total_bytes = 0
        self.eof = threading.Event()

    @property
    def capped(self) -> bool:
        """Whether reading stopped at the read cap (more output may exist)."""
        return self.total_bytes >= self._read_cap

    def feed(self, data: bytes) -> bool:
        """Append ``data``; returns False once the read cap is reached (stop reading)."""
        with self._lock:
            self.total_bytes += len(data)
            self._chunks += data
            if len(self._chunks) > 2 * self._tail_bytes:
                del self._chunks[: len(self._chunks) - self._tail_bytes]
        return self.total_bytes < self._read_cap

    def tail(self) -> str:
        """The last ``tail_bytes`` bytes as text (undecodable bytes replaced)."""
        with self._lock:
            data = bytes(self._chunks[-self._tail_bytes :]) if self._tail_bytes else b""
            dropped = self.total_bytes > len(data)
        text = data.decode("utf-8", errors="replace")
        return (TRUNCATION_NOTE + text) if dropped and text else text

    def pump(self, chunks: Iterable[bytes], on_end: Callable[[], None] | None = None) -> None:
        """Read ``chunks`` until they end or the read cap is hit (run on a daemon thread)."""
        iterator = iter(chunks)
        try:
            while not self.capped:  # check before reading: past the cap, the writer must block
                chunk = next(iterator, None)
                if chunk is None:
                    break
                self.feed(chunk)
        except (OSError, ValueError):
            pass  # the stream was closed under us: the controller is being stopped
        finally:
            if not self.capped:
                self.eof.set()
            if on_end is not None:
                on_end()

    def start_pump(self, chunks: Iterable[bytes], name: str) -> threading.Thread:
        thread = threading.Thread(target=self.pump, args=(chunks,), name=name, daemon=True)
        thread.start()
        return thread
