"""The HTTP client of the people-facing commands, and how API errors are shown to people.

Every API error is RFC 9457 problem+json with a stable ``code``; :func:`describe_problem` turns
one into a sentence or two (the rule broken, where, the limits involved). Exit codes shared by
the commands (``lbd <command> --help`` repeats them):

* 0: done (a verdict is data: ``lbd status`` of a failed evaluation still exits 0 unless
  ``--watch`` or ``--wait`` was given, see 1);
* 1: waited for an evaluation that ended with a verdict other than ``scored``;
* 2: wrong usage (click), e.g. a missing option or token;
* 3: the API refused the request (4xx problem: invalid upload, quota, not found, forbidden,
  bad token...), its ``code`` is printed;
* 4: the server could not be reached or failed (connection error, timeout, 5xx);
* 5: gave up waiting (``--timeout``) before the evaluation or rerun finished.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import wraps
from typing import Any, NoReturn, TypeVar

import click
import httpx

from sandbox.runners.logs import printable
from server.settings import ClientSettings

EXIT_VERDICT = 1
EXIT_REFUSED = 3
EXIT_UNREACHABLE = 4
EXIT_GAVE_UP = 5

EXIT_CODES_HELP = (
    "Exit status: 0 done; 1 the awaited evaluation's verdict is not 'scored'; 2 usage; "
    "3 the API refused the request (its problem code is printed); 4 server unreachable or "
    "failing; 5 gave up waiting (--timeout)."
)


class ApiError(Exception):
    """A problem+json answer (or any error status) from the API."""

    def __init__(self, status: int, problem: dict[str, Any]) -> None:
        super().__init__(problem.get("detail") or f"HTTP {status}")
        self.status = status
        self.problem = problem

    @property
    def code(self) -> str:
        return str(self.problem.get("code") or f"http_{self.status}")


class Unreachable(Exception):  # noqa: N818 (a condition, reported to people)
    """The server did not answer usefully (connection refused, timeout, a 5xx)."""


class GaveUp(Exception):  # noqa: N818 (a condition, reported to people)
    """Waiting (``--timeout``) ended before the awaited work finished."""


_LOCATION_ORDER = ("file", "row", "column", "trajectory", "step")
_SKIP = {"type", "title", "status", "detail", "code", "instance", "location", "rule", "errors"}


def describe_problem(status: int, problem: dict[str, Any]) -> str:
    """A person-readable rendering of a problem+json body."""
    code = problem.get("code") or f"http_{status}"
    lines = [f"{problem.get('detail') or problem.get('title') or 'request failed'} [{code}]"]
    location = problem.get("location") or {}
    if isinstance(location, dict) and location:
        where = ", ".join(
            f"{key} {location[key]}" for key in _LOCATION_ORDER if location.get(key) is not None
        )
        others = {k: v for k, v in location.items() if k not in _LOCATION_ORDER and v is not None}
        where = ", ".join(p for p in (where, ", ".join(f"{k} {v}" for k, v in others.items())) if p)
        if where:
            lines.append(f"  at {where}")
    for error in problem.get("errors") or []:
        if isinstance(error, dict):
            loc = ".".join(str(p) for p in error.get("loc", []))
            lines.append(f"  {loc}: {error.get('msg', '')}")
    extra = {k: v for k, v in problem.items() if k not in _SKIP and v is not None}
    if extra:
        lines.append("  " + ", ".join(f"{k}: {json.dumps(v)}" for k, v in extra.items()))
    if status == 401:
        lines.append("  (give your API token with --token or LBD_TOKEN)")
    return "\n".join(lines)


@dataclass
class Api:
    """A session with one server; raises :class:`ApiError` or :class:`Unreachable`."""

    settings: ClientSettings

    def __post_init__(self) -> None:
        headers = {"Accept": "application/json"}
        if self.settings.token:
            headers["Authorization"] = f"Bearer {self.settings.token}"
        self.http = httpx.Client(
            base_url=self.settings.url.rstrip("/"),
            headers=headers,
            timeout=self.settings.timeout_seconds,
        )

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> Api:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request(self, method: str, path: str, **kwargs: Any) -> Any:
        try:
            response = self.http.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            raise Unreachable(f"cannot reach {self.settings.url}: {exc}") from exc
        if response.status_code >= 500:
            detail = _problem_of(response).get("detail") or response.reason_phrase
            raise Unreachable(f"the server failed ({response.status_code}): {detail}")
        if response.status_code >= 400:
            raise ApiError(response.status_code, _problem_of(response))
        return response.json() if response.content else None

    def get(self, path: str, **kwargs: Any) -> Any:
        return self.request("GET", path, **kwargs)

    def post(self, path: str, **kwargs: Any) -> Any:
        return self.request("POST", path, **kwargs)

    def competition(self) -> str:
        """The configured competition slug, or the server's only one."""
        if self.settings.competition:
            return self.settings.competition
        found = [c["slug"] for c in self.get("/api/v1/competitions")]
        if len(found) == 1:
            return str(found[0])
        raise click.UsageError(
            f"the server has {len(found)} competitions ({', '.join(found) or 'none'}): "
            "choose one with --competition or LBD_COMPETITION"
        )

    def phase(self, track: str, phase: str) -> dict[str, Any]:
        slug = self.competition()
        found: dict[str, Any] = self.get(
            f"/api/v1/competitions/{slug}/tracks/{track}/phases/{phase}"
        )
        return found


def _problem_of(response: httpx.Response) -> dict[str, Any]:
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict):
        return body
    return {"status": response.status_code, "detail": response.text[:500] or None}


# ------------------------------------------------------------------------------ command plumbing

F = TypeVar("F", bound=Callable[..., Any])
T = TypeVar("T")


def client_options(fn: F) -> F:
    """--url, --token, --competition and --json, shared by every people-facing command."""
    options = [
        click.option("--url", default=None, help="server URL [LBD_URL, http://127.0.0.1:8000]"),
        click.option("--token", default=None, help="API token [LBD_TOKEN]"),
        click.option(
            "--competition", default=None, help="competition slug [LBD_COMPETITION, the only one]"
        ),
        click.option(
            "--json", "as_json", is_flag=True, help="print one JSON object (errors too) on stdout"
        ),
    ]
    for option in reversed(options):
        fn = option(fn)
    return fn


def make_api(url: str | None, token: str | None, competition: str | None) -> Api:
    overrides: dict[str, Any] = {"url": url, "token": token, "competition": competition}
    return Api(ClientSettings(**{k: v for k, v in overrides.items() if v is not None}))


def emit_json(value: Any) -> None:
    click.echo(json.dumps(value, indent=None, sort_keys=False, default=str))


def emit(value: T, as_json: bool, describe: Callable[[T], str]) -> None:
    """A command's result on stdout: one JSON object with ``--json``, else lines for people.

    The lines quote what participants and their controllers wrote (file names, messages, log
    tails): control characters are shown, never obeyed (no clear screen, recoloured or rewritten
    line, clipboard write). JSON escapes them by itself.
    """
    if as_json:
        emit_json(value)
    else:
        click.echo(printable(describe(value)))


def fail(as_json: bool, exit_code: int, message: str, body: dict[str, Any]) -> NoReturn:
    if as_json:
        emit_json({"error": body})
    click.echo(printable(f"error: {message}"), err=True)
    sys.exit(exit_code)


def api_command(fn: F) -> F:
    """Run a command body, turning API errors into a readable message and an exit code."""

    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        as_json = bool(kwargs.get("as_json"))
        try:
            return fn(*args, **kwargs)
        except ApiError as exc:
            fail(as_json, EXIT_REFUSED, describe_problem(exc.status, exc.problem), exc.problem)
        except Unreachable as exc:
            fail(as_json, EXIT_UNREACHABLE, str(exc), {"code": "unreachable", "detail": str(exc)})
        except GaveUp as exc:
            fail(as_json, EXIT_GAVE_UP, str(exc), {"code": "gave_up", "detail": str(exc)})

    return wrapper  # type: ignore[return-value]
