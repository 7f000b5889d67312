"""The HTTP/1.1 connection ``lbd serve`` runs: uvicorn's httptools protocol with deadlines.

uvicorn bounds only the idle time between requests (keep-alive). A client that opens a
connection and sends nothing, sends its headers a byte at a time, or stops in the middle of a
body would hold the connection (and whatever the request had buffered) for ever; a few of them
exhaust a process. :class:`LimitedHttpToolsProtocol` adds:

* a header deadline: from the first byte of a request (or the connection's opening) to the end
  of its headers, at most ``http_header_timeout_seconds``; then 408 and the connection closes;
* a header size cap (``http_max_header_bytes``): 431 and close;
* a body idle deadline: while a request body is being received, no more than
  ``http_body_idle_seconds`` without a byte (time the server itself stopped reading, its buffer
  full, does not count); then the connection closes and the route sees a disconnect.

A connection closed while its client is still sending (a request refused before its body was
read, a 408 or 431 in the middle of headers) is closed the lingering way (RFC 9112, 9.6): the
response is sent, the write side shut, and what still arrives is read and dropped for at most
:data:`LINGER_SECONDS` or until the client closes. Closing at once would make the kernel answer
the unread bytes with a reset, which discards the response before the client has read it.

The connection count per process is uvicorn's ``limit_concurrency`` (``http_max_connections``;
beyond it, 503). The limits come from :func:`configure`, called with the settings in every
process that serves (``lbd serve`` and each of its API processes) before uvicorn starts.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Any, Final

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from server.settings import Settings


def _plain(status: bytes, text: bytes) -> bytes:
    """A complete response that ends the connection."""
    return (
        b"HTTP/1.1 " + status + b"\r\ncontent-type: text/plain; charset=utf-8\r\n"
        b"content-length: " + str(len(text)).encode() + b"\r\nconnection: close\r\n\r\n" + text
    )


#: the longest a closing connection keeps reading (and dropping) what its client still sends
LINGER_SECONDS: Final = 2.0

_408: Final = _plain(b"408 Request Timeout", b"the request headers took too long")
_431: Final = _plain(b"431 Request Header Fields Too Large", b"the request headers are too large")


@dataclass(frozen=True)
class HttpLimits:
    header_timeout: float = 10.0
    body_idle: float = 30.0
    max_header_bytes: int = 64 * 1024

    @classmethod
    def of(cls, settings: Settings) -> HttpLimits:
        return cls(
            header_timeout=settings.http_header_timeout_seconds,
            body_idle=settings.http_body_idle_seconds,
            max_header_bytes=settings.http_max_header_bytes,
        )


_limits = HttpLimits()


def configure(settings: Settings) -> None:
    """Use ``settings``' limits for the connections this process accepts from now on."""
    global _limits
    _limits = HttpLimits.of(settings)


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """The keyword arguments of ``uvicorn.run`` that apply these limits."""
    return {
        "http": f"{__name__}:LimitedHttpToolsProtocol",
        "limit_concurrency": settings.http_max_connections,
    }


class _LingeringTransport:
    """The connection's transport, whose ``close`` lingers while the client is still sending.

    uvicorn's protocol and its request cycles close the transport themselves; handing them this
    wrapper is what lets every one of those closes linger.
    """

    def __init__(self, transport: asyncio.Transport, protocol: LimitedHttpToolsProtocol) -> None:
        self._transport = transport
        self._protocol = protocol
        self._closing = False
        self._timer: asyncio.TimerHandle | None = None

    def __getattr__(self, name: str) -> Any:
        return getattr(self._transport, name)

    def is_closing(self) -> bool:
        return self._closing or self._transport.is_closing()

    def close(self) -> None:
        if self._closing:
            return
        self._closing = True
        if not self._protocol.client_still_sending() or not self._transport.can_write_eof():
            self._transport.close()
            return
        self._protocol.lingering = True
        self._transport.write_eof()  # the response already written is sent first
        self._transport.resume_reading()
        self._timer = self._protocol.loop.call_later(LINGER_SECONDS, self._transport.close)

    def abort(self) -> None:
        self._closing = True
        self._transport.abort()

    def connection_lost(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None


class LimitedHttpToolsProtocol(HttpToolsProtocol):
    """uvicorn's protocol with the header and body deadlines of :class:`HttpLimits`."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._limits = _limits
        self._in_headers = True  # between requests, or reading a request's headers
        self._header_bytes = 0
        self._header_timer: asyncio.TimerHandle | None = None
        self._body_timer: asyncio.TimerHandle | None = None
        self._body_seen = 0.0
        #: the connection is closing: what arrives is dropped (see :class:`_LingeringTransport`)
        self.lingering = False

    # -- headers
    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        self._lingering_transport = _LingeringTransport(transport, self)
        super().connection_made(self._lingering_transport)  # type: ignore[arg-type]
        self._arm_header_timer()

    def client_still_sending(self) -> bool:
        """Whether a request's headers or body are only partly received."""
        return not self._in_headers or self._header_bytes > 0

    def data_received(self, data: bytes) -> None:
        if self.lingering:
            return
        if self._in_headers:
            end = data.find(b"\r\n\r\n")  # what follows the headers is body
            self._header_bytes += len(data) if end < 0 else end
            if self._header_bytes > self._limits.max_header_bytes:
                self._refuse(_431)
                return
            if self._header_timer is None:
                self._arm_header_timer()
        else:
            self._body_seen = self.loop.time()
        super().data_received(data)

    def on_headers_complete(self) -> None:
        self._in_headers = False
        self._header_bytes = 0
        self._cancel_header_timer()
        self._body_seen = self.loop.time()
        self._body_timer = self.loop.call_later(self._limits.body_idle, self._body_idle_check)
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._cancel_body_timer()
        self._in_headers = True  # the next request's headers, if any
        super().on_message_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._lingering_transport.connection_lost()
        self._cancel_header_timer()
        self._cancel_body_timer()
        super().connection_lost(exc)

    def _arm_header_timer(self) -> None:
        self._cancel_header_timer()
        self._header_timer = self.loop.call_later(
            self._limits.header_timeout, self._header_timed_out
        )

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _header_timed_out(self) -> None:
        self._header_timer = None
        if not self._in_headers or self.transport.is_closing():
            return
        if self.cycle is None or self.cycle.response_complete:
            self._refuse(_408)
        else:  # a response is still being sent: it ends the connection when done
            self.cycle.keep_alive = False

    def _refuse(self, response: bytes) -> None:
        self._cancel_header_timer()
        if not self.transport.is_closing():
            self.transport.write(response)
            self.transport.close()

    # -- body
    def _cancel_body_timer(self) -> None:
        if self._body_timer is not None:
            self._body_timer.cancel()
            self._body_timer = None

    def _body_idle_check(self) -> None:
        self._body_timer = None
        if self._in_headers or self.transport.is_closing():
            return
        now = self.loop.time()
        idle = now - self._body_seen
        if self.flow.read_paused:  # our own buffer is full: the client is not the one waiting
            self._body_seen = now
            idle = 0.0
        if idle < self._limits.body_idle:
            self._body_timer = self.loop.call_later(
                self._limits.body_idle - idle, self._body_idle_check
            )
            return
        self.logger.info("closing a connection whose request body stalled for %.0f s", idle)
        self.transport.close()
