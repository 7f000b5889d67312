"""Small helpers shared by the service tests (imported by name: this directory is on sys.path)."""

from __future__ import annotations

from typing import Any

PROBLEM = "application/problem+json"


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


# Every operation of the API by who may call it: public, any signed-in user, organizers only
# (test_api_roles checks the API enforces exactly this; a new endpoint must be placed here).
PUBLIC = {
    ("get", "/healthz"),
    ("get", "/metrics"),
    ("get", "/api/v1/competitions"),
    ("get", "/api/v1/competitions/{slug}"),
    ("get", "/api/v1/competitions/{slug}/tracks/{track}/phases/{phase}"),
    ("get", "/api/v1/competitions/{slug}/tracks/{track}/downloads"),
    ("get", "/api/v1/competitions/{slug}/tracks/{track}/downloads/{name}"),
    ("get", "/api/v1/phases/{phase_id}"),
    ("get", "/api/v1/phases/{phase_id}/leaderboard"),
}
SIGNED_IN = {
    ("get", "/api/v1/me"),
    ("post", "/api/v1/phases/{phase_id}/submissions"),
    ("get", "/api/v1/phases/{phase_id}/submissions"),
    ("get", "/api/v1/submissions/{submission_id}"),
    ("get", "/api/v1/submissions/{submission_id}/items"),
    ("get", "/api/v1/submissions/{submission_id}/items/{item}/series"),
    ("post", "/api/v1/submissions/{submission_id}/select"),
}
ORGANIZER = {
    ("post", "/api/v1/competitions"),
    ("get", "/api/v1/teams"),
    ("post", "/api/v1/teams"),
    ("get", "/api/v1/users"),
    ("post", "/api/v1/users"),
    ("get", "/api/v1/users/{user_id}/tokens"),
    ("post", "/api/v1/users/{user_id}/tokens"),
    ("post", "/api/v1/tokens/{token_id}/revoke"),
    ("post", "/api/v1/users/{user_id}/deactivate"),
    ("post", "/api/v1/users/{user_id}/activate"),
    ("patch", "/api/v1/phases/{phase_id}"),
    ("post", "/api/v1/submissions/{submission_id}/cancel"),
    ("post", "/api/v1/submissions/{submission_id}/disqualify"),
    ("get", "/api/v1/admin/queue"),
    ("get", "/api/v1/admin/workers"),
    ("get", "/api/v1/admin/audit"),
    ("post", "/api/v1/phases/{phase_id}/quota-grants"),
    ("get", "/api/v1/phases/{phase_id}/result-sets"),
    ("post", "/api/v1/phases/{phase_id}/reruns"),
    ("get", "/api/v1/result-sets/{result_set_id}"),
    ("get", "/api/v1/result-sets/{result_set_id}/diff"),
    ("post", "/api/v1/result-sets/{result_set_id}/promote"),
    ("post", "/api/v1/phases/{phase_id}/publish"),
}
OPERATIONS = PUBLIC | SIGNED_IN | ORGANIZER


def api_operations(spec: dict[str, Any]) -> set[tuple[str, str]]:
    """The (method, path) operations an OpenAPI document lists under /api/, /healthz, /metrics."""
    return {
        (method, path)
        for path, item in spec["paths"].items()
        for method in item
        if method in {"get", "post", "patch", "put", "delete"}
        and (path.startswith("/api/") or path in {"/healthz", "/metrics"})
    }
