"""``lbd submit`` and ``lbd status``: upload a file to a phase, follow an evaluation.

Both talk to the HTTP API (``LBD_URL``, ``LBD_TOKEN``). ``--json`` prints the submission as the
API returns it (at least ``id``, ``state``, ``verdict``, ``score``) as one JSON object.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from server.cli.api_client import (
    EXIT_CODES_HELP,
    EXIT_VERDICT,
    Api,
    api_command,
    client_options,
    emit,
    make_api,
)
from server.cli.progress import Reading, poll
from server.filenames import shown

FINAL_STATES = ("done", "cancelled")


def describe_submission(sub: dict[str, Any]) -> str:
    """The submission as a few lines for people (scores at full precision)."""
    lines = [
        f"submission {sub['id']}  {sub['track']}/{sub['phase']}  team {sub['team']}  "
        f"{shown(str(sub['filename']))}  sha256 {sub['sha256'][:12]}",
    ]
    state = f"state {sub['state']}"
    progress = sub.get("progress") or {}
    if sub["state"] == "running" and progress.get("total"):
        state += f" ({progress['done']}/{progress['total']})"
    if sub.get("verdict"):
        state += f"  verdict {sub['verdict']}"
    if sub.get("scores_hidden"):
        state += "  score hidden until the organizers publish this phase"
    elif sub.get("score") is not None:
        state += f"  score {sub['score']!r}"
    lines.append(state)
    systems = sub.get("systems") or []
    if systems:
        lines.append("systems: " + ", ".join(f"{s['system']} {s['score']!r}" for s in systems))
    if sub.get("message"):
        lines.append(f"message: {sub['message']}")
    location = {k: v for k, v in (sub.get("location") or {}).items() if v is not None}
    if location:
        lines.append("at: " + ", ".join(f"{k} {v}" for k, v in location.items()))
    for notice in sub.get("notices") or []:
        lines.append(f"notice: {notice}")
    for warning in [*(sub.get("upload_warnings") or []), *(sub.get("warnings") or [])]:
        text = warning.get("message", warning) if isinstance(warning, dict) else warning
        rule = f" [{warning['rule']}]" if isinstance(warning, dict) and warning.get("rule") else ""
        lines.append(f"warning: {text}{rule}")
    if sub.get("log_tail"):
        lines.append("log tail:")
        lines.extend("  " + line for line in str(sub["log_tail"]).splitlines()[-20:])
    return "\n".join(lines)


def watch(api: Api, submission_id: int, interval: float, timeout: float | None) -> dict[str, Any]:
    """Poll the submission until it is done or cancelled, drawing its progress on stderr."""

    def read(sub: dict[str, Any]) -> Reading:
        progress = sub.get("progress") or {}
        done, total = int(progress.get("done", 0)), int(progress.get("total", 0))
        return Reading(done, total, sub["state"], sub["state"] in FINAL_STATES)

    def gave_up(sub: dict[str, Any]) -> str:
        return f"submission {submission_id} still {sub['state']} after {timeout:.0f} s"

    last: dict[str, Any] = poll(
        lambda: api.get(f"/api/v1/submissions/{submission_id}"), read, gave_up, interval, timeout
    )
    return last


def _finish(sub: dict[str, Any], as_json: bool, waited: bool) -> None:
    emit(sub, as_json, describe_submission)
    if waited and (sub["state"] != "done" or sub.get("verdict") != "scored"):
        sys.exit(EXIT_VERDICT)


@click.command(epilog=EXIT_CODES_HELP)
@click.option("--track", required=True, help="chem or robo")
@click.option("--phase", required=True, help="e.g. validation or final")
@click.option("--wait", is_flag=True, help="follow the evaluation until it is done")
@click.option(
    "--interval", type=float, default=1.0, show_default=True, help="seconds between polls"
)
@click.option("--timeout", type=float, default=None, help="give up waiting after this many seconds")
@click.argument("file", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@client_options
@api_command
def submit(
    track: str,
    phase: str,
    wait: bool,
    interval: float,
    timeout: float | None,
    file: Path,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Upload FILE (a CHEM CSV, a ROBO zip or controller.py) to a phase; it is validated at once
    and queued for evaluation."""
    with make_api(url, token, competition) as api:
        found = api.phase(track, phase)
        with file.open("rb") as fh:
            sub: dict[str, Any] = api.post(
                f"/api/v1/phases/{found['id']}/submissions", files={"file": (file.name, fh)}
            )
        if wait:
            if not as_json:
                click.echo(f"submission {sub['id']} accepted; waiting for its evaluation", err=True)
            sub = watch(api, int(sub["id"]), interval, timeout)
        _finish(sub, as_json, wait)


@click.command(epilog=EXIT_CODES_HELP)
@click.argument("submission_id", type=int)
@click.option("--watch", "follow", is_flag=True, help="follow the evaluation until it is done")
@click.option(
    "--interval", type=float, default=1.0, show_default=True, help="seconds between polls"
)
@click.option("--timeout", type=float, default=None, help="give up waiting after this many seconds")
@client_options
@api_command
def status(
    submission_id: int,
    follow: bool,
    interval: float,
    timeout: float | None,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Show a submission: state, progress, verdict, score, per-system results, log tail."""
    with make_api(url, token, competition) as api:
        if follow:
            sub = watch(api, submission_id, interval, timeout)
        else:
            sub = api.get(f"/api/v1/submissions/{submission_id}")
        _finish(sub, as_json, follow)
