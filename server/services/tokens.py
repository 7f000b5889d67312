"""API tokens: random, shown once, stored as sha256 (they carry 256 bits, so no slow hash needed)."""

from __future__ import annotations

import hashlib
import secrets

TOKEN_PREFIX = "lbd_"


def new_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def display_prefix(token: str) -> str:
    """The first characters, enough to tell a person's tokens apart, useless to an attacker."""
    return token[: len(TOKEN_PREFIX) + 6]
