"""Small helpers shared by the service tests (imported by name: this directory is on sys.path)."""

from __future__ import annotations

PROBLEM = "application/problem+json"


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}
