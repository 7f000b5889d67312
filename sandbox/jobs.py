"""Worker processes for parallel episodes: ``python -m sandbox.jobs`` runs one job of the harness.

The simulator is Python code, so parallel episodes need processes, not threads. We start them
ourselves rather than with ``multiprocessing``: its ``spawn`` start method re-imports the parent's
``__main__`` (which fails for scripts without a main guard and for some task-queue workers), and
``fork`` is unsafe in a process with zmq and Docker client threads.

Protocol: the parent writes one length-prefixed pickle ``(sys.path, payload)`` to the child's
stdin; the payload is ``(function, args, kwargs)``. The child calls ``function(*args,
emit=emit, should_stop=stopped, **kwargs)`` where ``emit(obj)`` sends a length-prefixed pickle to
the parent on a dedicated pipe and ``stopped()`` turns true once the parent writes any byte to
stdin (or closes it). Only the platform's own code runs in these processes; the controller runs
in its container.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from typing import IO, Any, Final

__all__ = ["JobProcess", "events"]

_LENGTH: Final = struct.Struct(">Q")


def _write_frame(stream: IO[bytes], obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_LENGTH.pack(len(data)) + data)
    stream.flush()


def _read_exact(fd: int, n: int) -> bytes | None:
    chunks = []
    while n:
        chunk = os.read(fd, min(n, 1 << 20))
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


class JobProcess:
    """One child process running ``function``; its emitted objects are read with :func:`events`."""

    def __init__(self, function: Callable[..., Any], *args: Any, **kwargs: Any) -> None:
        read_fd, write_fd = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "sandbox.jobs", str(write_fd)],
            stdin=subprocess.PIPE,
            pass_fds=(write_fd,),
            close_fds=True,
        )
        os.close(write_fd)
        self.fd = read_fd
        self.finished = False
        assert self.proc.stdin is not None
        payload = pickle.dumps((function, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
        _write_frame(self.proc.stdin, (list(sys.path), payload))

    def stop(self) -> None:
        """Ask the child to stop at its next check (it then emits what it has and exits)."""
        if self.proc.stdin is not None and not self.proc.stdin.closed:
            try:
                self.proc.stdin.write(b"S")
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                pass

    def read_event(self) -> tuple[bool, Any]:
        """One emitted object, ``(False, None)`` at the end of the stream."""
        header = _read_exact(self.fd, _LENGTH.size)
        if header is None:
            self.finished = True
            return False, None
        (size,) = _LENGTH.unpack(header)
        body = _read_exact(self.fd, size)
        if body is None:
            self.finished = True
            return False, None
        return True, pickle.loads(body)

    def close(self, timeout: float = 30.0) -> int | None:
        self.stop()
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5)
        os.close(self.fd)
        return self.proc.returncode


def events(processes: list[JobProcess], timeout: float) -> Iterator[tuple[int, Any]]:
    """``(index, object)`` for every object the processes emit within ``timeout`` seconds."""
    live = {p.fd: i for i, p in enumerate(processes) if not p.finished}
    if not live:
        return
    ready, _, _ = select.select(list(live), [], [], timeout)
    for fd in ready:
        index = live[fd]
        ok, obj = processes[index].read_event()
        if ok:
            yield index, obj


def _child(write_fd: int) -> int:
    stdin = sys.stdin.fileno()  # raw reads only: a buffered reader could swallow the stop byte
    header = _read_exact(stdin, _LENGTH.size)
    body = None if header is None else _read_exact(stdin, _LENGTH.unpack(header)[0])
    if body is None:
        return 2
    path, payload = pickle.loads(body)
    sys.path[:] = path
    function, args, kwargs = pickle.loads(payload)
    out = os.fdopen(write_fd, "wb")
    stop = threading.Event()

    def watch_stdin() -> None:
        try:
            os.read(stdin, 1)  # any byte, or EOF when the parent goes away
        finally:
            stop.set()

    threading.Thread(target=watch_stdin, name="stop-watch", daemon=True).start()
    lock = threading.Lock()

    def emit(obj: Any) -> None:
        with lock:
            _write_frame(out, obj)

    function(*args, emit=emit, should_stop=stop.is_set, **kwargs)
    out.close()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # do not wait for the stdin watcher


if __name__ == "__main__":
    sys.exit(_child(int(sys.argv[1])))
