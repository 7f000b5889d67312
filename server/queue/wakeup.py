"""Wake-ups from API processes to the embedded executor of ``lbd serve --api-processes N``.

With several API processes, only the supervising process owns the embedded worker processes
(and the janitor). API processes reach it through a Unix datagram socket in Linux's abstract
namespace, named after the data directory (no path-length limit, nothing left on disk): one
datagram per dispatch, ``track:id,id,...``, never waited for. A lost datagram costs at most
``poll_seconds`` (idle workers poll the database) -- delivery is a hint here as everywhere, and a
stray datagram from another local process can only make idle workers look for work early.
"""

from __future__ import annotations

import hashlib
import logging
import socket
import threading
from collections.abc import Sequence
from pathlib import Path

from server.queue.dispatch import Dispatcher

log = logging.getLogger(__name__)

MAX_DATAGRAM = 60_000


def socket_address(data_dir: Path) -> str:
    """The abstract socket name of the deployment whose data directory is ``data_dir``."""
    digest = hashlib.sha256(str(data_dir.resolve()).encode()).hexdigest()[:24]
    return f"\0lbd-dispatch-{digest}"


def encode(evaluation_ids: Sequence[int], track: str | None) -> list[bytes]:
    """Datagrams for ``evaluation_ids`` (split so that none is too large)."""
    out, chunk = [], []
    for eid in evaluation_ids:
        chunk.append(str(int(eid)))
        if len(chunk) >= 5000:
            out.append(f"{track or ''}:{','.join(chunk)}".encode())
            chunk = []
    if chunk:
        out.append(f"{track or ''}:{','.join(chunk)}".encode())
    return out


def decode(datagram: bytes) -> tuple[list[int], str | None]:
    track, _, ids = datagram.decode("ascii").partition(":")
    return [int(i) for i in ids.split(",") if i], (track or None)


class WakeupDispatcher:
    """The dispatcher of an API process: sends datagrams to the supervisor, never blocks."""

    def __init__(self, address: str) -> None:
        self.address = address
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.setblocking(False)

    def dispatch(self, evaluation_ids: Sequence[int], track: str | None = None) -> None:
        for datagram in encode(evaluation_ids, track):
            try:
                self._sock.sendto(datagram, self.address)
            except OSError as exc:  # supervisor busy or gone: workers poll anyway
                log.debug("wake-up not delivered: %s", exc)

    def close(self) -> None:
        self._sock.close()


class WakeupListener:
    """In the supervisor: receives datagrams and hands them to the real dispatcher."""

    def __init__(self, address: str, target: Dispatcher) -> None:
        self.address = address
        self.target = target
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.bind(address)  # OSError "address in use": another lbd serve on this data dir
        self._sock.settimeout(0.5)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lbd-wakeups", daemon=True)

    def start(self) -> WakeupListener:
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                datagram = self._sock.recv(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            try:
                ids, track = decode(datagram)
                self.target.dispatch(ids, track)
            except Exception:
                log.exception("bad wake-up datagram %r", datagram[:100])

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._sock.close()
