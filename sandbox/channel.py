"""The worker's end of the 2021 transport: ZeroMQ over ``ipc://``, never blocking on a receive.

The controller binds a REP socket at ``ipc://socket`` in its working directory. We connect a
DEALER socket and send each request inside an envelope ``[request id, empty, request]``; REP
sockets echo envelopes, so every reply comes back tagged with the request it answers. That is
what lets a late answer be *discarded* rather than mistaken for the answer to the next step: when
a step's budget runs out we simply send the next request, and a stale reply that arrives later is
recognised by its id, timed (how late it was) and dropped. A REQ socket could not do this: after a
timeout its state machine is stuck.

Every wait is a ``zmq.Poller`` call bounded by the remaining budget, in slices of at most 50 ms
between which the controller's liveness is checked; a socket monitor reports a dropped
connection at once. So a dead, silent or hostile controller ends in an exception, never a hang.
"""

from __future__ import annotations

import contextlib
import os
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final

import zmq
from zmq.utils.monitor import recv_monitor_message

from sandbox.runners.base import ControllerHandle, ExitInfo

__all__ = [
    "CancelledError",
    "Channel",
    "ChannelProtocolError",
    "ControllerExitedError",
    "StartupStalledError",
    "StartupTimeoutError",
]

_SLICE_S: Final = 0.05
_ID_BYTES: Final = 8


class ChannelError(Exception):
    """The transport failed; subclasses say how."""


class ControllerExitedError(ChannelError):
    def __init__(self, exit: ExitInfo, *, before_bind: bool = False) -> None:
        self.exit = exit
        self.before_bind = before_bind
        when = "before binding its socket" if before_bind else "while we waited for its answer"
        super().__init__(f"the controller {exit.describe()} {when}")


class StartupTimeoutError(ChannelError):
    pass


class StartupStalledError(ChannelError):
    """The controller did not bind within the wall-clock backstop, though within its budget of
    own time: the machine did not run it (a platform fault)."""


class ChannelProtocolError(ChannelError):
    def __init__(self, rule: str, message: str) -> None:
        self.rule = rule
        self.message = message
        super().__init__(message)


class CancelledError(ChannelError):
    pass


@dataclass
class Channel:
    """A DEALER connected to one controller's REP socket."""

    handle: ControllerHandle
    #: libzmq disconnects a peer that sends a bigger message, before we buffer it
    max_message_bytes: int
    #: request id -> send time, for requests whose answer has not arrived
    outstanding: dict[int, float] = field(default_factory=dict)
    #: request id -> seconds after sending at which its (discarded) late answer arrived
    stale: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.context = zmq.Context(io_threads=1)
        self.socket = self.context.socket(zmq.DEALER)
        self.socket.setsockopt(zmq.LINGER, 0)
        self.socket.setsockopt(zmq.RECONNECT_IVL, 10)
        self.socket.setsockopt(zmq.RECONNECT_IVL_MAX, 200)
        self.socket.setsockopt(zmq.MAXMSGSIZE, self.max_message_bytes)
        self.socket.setsockopt(zmq.RCVHWM, 64)
        self.monitor = self.socket.get_monitor_socket(zmq.EVENT_DISCONNECTED)
        self.poller = zmq.Poller()
        self.poller.register(self.socket, zmq.POLLIN)
        self.poller.register(self.monitor, zmq.POLLIN)
        self._next_id = 1
        self.connected = False
        #: when the last poll returned (``perf_counter``): the harness's own work since then
        #: may have kept an answer that arrived meanwhile waiting
        self.poll_returned_at = 0.0

    # ------------------------------------------------------------------------------------
    def wait_bound(
        self,
        timeout_s: float,
        should_stop: Callable[[], bool],
        *,
        own_time: Callable[[float], float] | None = None,
        backstop_s: float | None = None,
    ) -> float:
        """Wait until the controller's socket exists, then connect; returns the seconds waited.

        ``own_time(waited)`` gives the controller's own time in ``waited`` seconds of wall time
        (default: all of it); past ``timeout_s`` of own time the startup timed out, past
        ``backstop_s`` of wall time with the controller within its budget, it stalled."""
        path = self.handle.socket_path
        start = time.monotonic()
        while True:
            try:
                st = os.lstat(path)
            except FileNotFoundError:
                st = None
            if st is not None:
                if stat.S_ISLNK(st.st_mode):
                    raise ChannelProtocolError(
                        "socket_symlink",
                        "the controller put a symbolic link where its ipc socket belongs",
                    )
                if not stat.S_ISSOCK(st.st_mode):
                    raise ChannelProtocolError(
                        "socket_not_socket",
                        "the controller put something other than a socket at ipc://socket",
                    )
                self.socket.connect(self.handle.endpoint)
                self.connected = True
                return time.monotonic() - start
            exit = self.handle.poll_exit()
            if exit is not None:
                raise ControllerExitedError(exit, before_bind=True)
            waited = time.monotonic() - start
            own = own_time(waited) if own_time is not None else waited
            if own > timeout_s:
                raise StartupTimeoutError(
                    f"the controller did not bind ipc://socket within {timeout_s:g} s"
                )
            if backstop_s is not None and waited > backstop_s:
                raise StartupStalledError(
                    f"the controller had not bound ipc://socket after {waited:.1f} s, of which "
                    f"only {own:.1f} s were its own time: the machine did not run it"
                )
            if should_stop():
                raise CancelledError("the evaluation was cancelled")
            time.sleep(0.005)

    @property
    def next_id(self) -> int:
        """The id the next request will carry."""
        return self._next_id

    def send(self, request: bytes, give_up_s: float) -> tuple[int, float]:
        """Send ``request``; returns its id and when it was sent (``perf_counter``). While there
        is no connection (reconnecting after a drop) sending is retried for ``give_up_s``; a
        request still unsent then is never answered (:meth:`wait` times out)."""
        rid = self._next_id
        self._next_id += 1
        frames = [rid.to_bytes(_ID_BYTES, "big"), b"", request]
        sent = time.perf_counter()
        while True:
            try:
                self.socket.send_multipart(frames, flags=zmq.NOBLOCK, copy=True)
                break
            except zmq.Again:
                self._check_alive()
                if time.perf_counter() - sent >= give_up_s:
                    return rid, sent
                time.sleep(0.002)
        self.outstanding[rid] = sent
        return rid, sent

    def wait(
        self, rid: int, timeout_s: float, before_poll: Callable[[], None] | None = None
    ) -> bytes | None:
        """The answer to request ``rid`` if it arrives within ``timeout_s``, else None (the
        request stays outstanding: a later :meth:`wait` may still get it, or it goes stale).
        ``before_poll`` is called before each poll (the harness times its own waits by it)."""
        deadline = time.perf_counter() + timeout_s
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return None
            if before_poll is not None:
                before_poll()
            timeout_ms = max(1, min(int(remaining * 1000) + 1, int(_SLICE_S * 1000)))
            events = dict(self.poller.poll(timeout_ms))
            self.poll_returned_at = time.perf_counter()
            if self.socket in events:
                reply = self._receive(rid)
                if reply is not None:
                    return reply
            if self.monitor in events:
                self._drain_monitor()
            if not events or self.monitor in events:
                self._check_alive()

    def _receive(self, rid: int) -> bytes | None:
        """Read every queued message: the answer to ``rid`` if it is there; stale ones are timed."""
        while True:
            try:
                frames = self.socket.recv_multipart(flags=zmq.NOBLOCK, copy=True)
            except zmq.Again:
                return None
            arrived = time.perf_counter()
            if len(frames) != 3 or len(frames[0]) != _ID_BYTES or frames[1] != b"":
                raise ChannelProtocolError(
                    "reply_not_json",
                    f"the controller sent a message of {len(frames)} parts; a reply is one JSON "
                    "message sent on a REP socket",
                )
            got = int.from_bytes(frames[0], "big")
            sent = self.outstanding.pop(got, None)
            if sent is None:
                raise ChannelProtocolError(
                    "reply_not_json", "the controller answered a request it was never sent"
                )
            if got == rid:
                reply: bytes = frames[2]
                return reply
            self.stale[got] = arrived - sent

    def _drain_monitor(self) -> None:
        while True:
            try:
                event = recv_monitor_message(self.monitor, flags=zmq.NOBLOCK)
            except zmq.Again:
                return
            if event["event"] == zmq.EVENT_DISCONNECTED:
                self._on_disconnect()

    def _on_disconnect(self) -> None:
        exit = self.handle.wait_exit(1.0)
        if exit is not None:
            raise ControllerExitedError(exit)
        try:
            st = os.lstat(self.handle.socket_path)
            replaced = stat.S_ISLNK(st.st_mode)
        except FileNotFoundError:
            replaced = False
        if replaced:
            raise ChannelProtocolError(
                "socket_symlink",
                "the controller replaced its ipc socket with a symbolic link "
                "(the worker does not follow it)",
            )
        raise ChannelProtocolError(
            "connection_dropped",
            f"the controller's connection dropped while we waited for its answer: a message "
            f"over {self.max_message_bytes} bytes, or its socket was closed",
        )

    def _check_alive(self) -> None:
        exit = self.handle.poll_exit()
        if exit is not None:
            raise ControllerExitedError(exit)

    def close(self) -> None:
        with contextlib.suppress(zmq.ZMQError):
            self.socket.disable_monitor()
        self.monitor.close(linger=0)
        self.socket.close(linger=0)
        self.context.term()
