"""The name an upload is stored under, and file names made safe to show.

A client's file name is text the participant chose: it may hold a directory part, NUL (which a
PostgreSQL text column refuses), terminal escapes, bidi overrides that make ``gpj.exe`` read as
``exe.jpg``, or be ``..`` (which, used as a path, is a directory). :func:`upload_filename` is the
one place a client's name becomes the stored one; :func:`shown` is applied wherever a stored name
is shown (API, pages, CLI), so names stored before these rules are neutralised too.
"""

from __future__ import annotations

import unicodedata
from typing import Final

#: what stands in for a character that must not be shown as it is
REPLACEMENT: Final = "?"
#: the stored name when the client gave none that can be used
DEFAULT_NAME: Final = "upload"
#: the longest stored name in UTF-8 bytes (a file name's limit on Linux file systems)
MAX_NAME_BYTES: Final = 255
#: control and format characters (NUL, ESC, DEL, C1, bidi overrides and isolates, zero-width
#: characters), line and paragraph separators, lone surrogates, private use
_UNSHOWN: Final = frozenset({"Cc", "Cf", "Cs", "Co", "Zl", "Zp"})


def shown(name: str) -> str:
    """``name`` with every control or format character replaced by ``?``."""
    if name.isascii() and name.isprintable():
        return name  # the common case, checked in C
    return "".join(REPLACEMENT if unicodedata.category(ch) in _UNSHOWN else ch for ch in name)


def upload_filename(client_name: str | None) -> str:
    """The name an upload is stored under: the client's file name without any directory part
    (``/`` or ``\\``), neutralised (:func:`shown`), at most 255 bytes of UTF-8; ``upload`` when
    nothing usable is left (no name, ``.``, ``..``)."""
    name = shown((client_name or "").replace("\\", "/").rsplit("/", 1)[-1])
    name = name.encode("utf-8")[:MAX_NAME_BYTES].decode("utf-8", "ignore")
    return DEFAULT_NAME if name in ("", ".", "..") else name
