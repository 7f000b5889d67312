"""Capped capture of a controller's stdout/stderr: keep the last bytes, count all of them.

A controller can print without end. We read its output on a thread into a ring buffer that keeps
the tail (what a participant needs to see a traceback), count the bytes, and stop reading after a
read cap: from then on the controller blocks on its own writes, which costs only its own budget,
not the worker's CPU or disk (no Docker log driver writes anything).

The tail is handed out as :func:`printable` text: a controller's output is shown to people (pages,
``lbd status``, ``lbd score``) and stored in text columns, so control characters must not act on
a terminal (clear the screen, recolour or rewrite a line, write the clipboard with OSC 52) and a
NUL byte must not reach PostgreSQL, whose text columns refuse it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

__all__ = ["TRUNCATION_NOTE", "LogBuffer", "printable", "printable_log", "tail_bytes"]

TRUNCATION_NOTE = "[... earlier output dropped ...]\n"


def _printable_table() -> dict[int, str]:
    # ASCII escapes, legible in any font (the Unicode control pictures are missing from most)
    table = {c: f"\\x{c:02x}" for c in (*range(0x20), 0x7F) if c not in (0x09, 0x0A)}
    table[0x0D] = "\\r"
    table.update({c: f"\\x{c:02x}" for c in range(0x80, 0xA0)})  # C1, e.g. the 8-bit CSI
    bidi = (0x061C, 0x200E, 0x200F, *range(0x202A, 0x202F), *range(0x2066, 0x206A))
    table.update({c: f"\\u{c:04x}" for c in bidi})  # reorderings that disguise a line
    return table


_PRINTABLE = _printable_table()


def printable(text: str) -> str:
    """``text`` with every control character shown instead of obeyed, as the escape that names
    it: ESC as ``\\x1b``, NUL as ``\\x00``, a lone CR as ``\\r``, the 8-bit CSI as ``\\x9b``,
    bidi overrides as ``\\u202e``. Newlines and tabs stay; CRLF becomes a newline."""
    return text.replace("\r\n", "\n").translate(_PRINTABLE)


def printable_log(text: str | None) -> str | None:
    """:func:`printable`, passing None through (a log tail that was not kept)."""
    return None if text is None else printable(text)


def tail_bytes(text: str, max_bytes: int) -> str:
    """The end of ``text`` within ``max_bytes`` UTF-8 bytes (a character cut at the start is
    dropped)."""
    encoded = text.encode("utf-8", "replace")
    if len(encoded) <= max_bytes:
        return text
    return encoded[len(encoded) - max_bytes :].decode("utf-8", "ignore")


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
        """The last ``tail_bytes`` bytes as :func:`printable` text (undecodable bytes replaced),
        still at most ``tail_bytes`` bytes of UTF-8 (a shown control takes up to 4)."""
        with self._lock:
            data = bytes(self._chunks[-self._tail_bytes :]) if self._tail_bytes else b""
            dropped = self.total_bytes > len(data)
        text = printable(data.decode("utf-8", errors="replace"))
        shown = tail_bytes(text, self._tail_bytes)
        dropped = dropped or len(shown) < len(text)
        text = shown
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
