"""One-shot messages after a form action (post, redirect, get): what happened, shown once by the
next page, as a confirmation or as an error.

The message travels in a short-lived cookie signed with the browser's session cookie, never in the
URL: a link anyone can craft cannot make a page announce something the server did not say, and a
message made for one session is ignored by every other.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
from dataclasses import dataclass
from typing import Literal

from fastapi import Request, Response

from server.web import session as web_session

COOKIE = "lbd_flash"
MAX_AGE_S = 120
MAX_TEXT = 600
Kind = Literal["ok", "error"]


@dataclass(frozen=True)
class Flash:
    """``ok``: the action was done; ``error``: it was refused (``text`` says why)."""

    kind: Kind
    text: str

    @property
    def is_error(self) -> bool:
        return self.kind == "error"


def _signature(session_token: str, payload: str) -> str:
    key = b"lbd-flash\0" + session_token.encode("utf-8")
    return hmac.new(key, payload.encode("ascii"), hashlib.sha256).hexdigest()


def attach(response: Response, request: Request, kind: Kind, text: str) -> None:
    """Send ``text`` with ``response`` for the next page this browser opens."""
    session_token = request.cookies.get(web_session.COOKIE, "")
    raw = json.dumps([kind, text[:MAX_TEXT]], ensure_ascii=True).encode("ascii")
    payload = base64.urlsafe_b64encode(raw).decode("ascii").rstrip("=")
    response.set_cookie(
        COOKIE,
        f"{payload}.{_signature(session_token, payload)}",
        max_age=MAX_AGE_S,
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
        path="/",
    )


def take(request: Request) -> Flash | None:
    """The message waiting for this browser, if it carries one signed for its session."""
    value = request.cookies.get(COOKIE)
    if not value or "." not in value:
        return None
    payload, _, signature = value.rpartition(".")
    expected = _signature(request.cookies.get(web_session.COOKIE, ""), payload)
    if not hmac.compare_digest(expected, signature):
        return None
    try:
        kind, text = json.loads(base64.urlsafe_b64decode(payload + "=" * (-len(payload) % 4)))
    except (ValueError, TypeError):
        return None
    if kind not in ("ok", "error") or not isinstance(text, str):
        return None
    return Flash(kind, text)


def pending(request: Request) -> bool:
    """Whether the request carries a message cookie (to be cleared by the response)."""
    return COOKIE in request.cookies


def clear(response: Response) -> None:
    response.delete_cookie(COOKIE, path="/")
