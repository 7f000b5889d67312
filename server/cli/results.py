"""``lbd rerun``, ``lbd promote`` and ``lbd publish``: the organizer's result-set commands.

A rerun evaluates a phase's submissions (or chosen ones) again into a NEW result set; the official
one is untouched. ``lbd rerun`` follows it with a progress bar, then prints the diff against the
official set (ranks and scores that changed; an empty diff means the rerun reproduced it).
"""

from __future__ import annotations

from typing import Any

import click

from server.cli.api_client import (
    EXIT_CODES_HELP,
    Api,
    api_command,
    client_options,
    emit,
    emit_json,
    make_api,
)
from server.cli.progress import Reading, poll


def _finished(rs: dict[str, Any]) -> tuple[int, int]:
    counts = rs.get("counts") or {}
    total = sum(int(n) for n in counts.values())
    return int(counts.get("done", 0)) + int(counts.get("cancelled", 0)), total


def follow_result_set(
    api: Api, result_set_id: int, interval: float, timeout: float | None
) -> dict[str, Any]:
    def read(rs: dict[str, Any]) -> Reading:
        done, total = _finished(rs)
        states = ", ".join(f"{k} {v}" for k, v in sorted(rs["counts"].items()) if v)
        return Reading(done, total, states or "empty", done >= total)

    def gave_up(rs: dict[str, Any]) -> str:
        done, total = _finished(rs)
        return f"result set {result_set_id}: {done}/{total} after {timeout:.0f} s"

    last: dict[str, Any] = poll(
        lambda: api.get(f"/api/v1/result-sets/{result_set_id}"), read, gave_up, interval, timeout
    )
    return last


def _membership(diff: dict[str, Any]) -> list[str]:
    """Lines on the uploads a rerun took in while it ran, and the submissions it lacks."""
    lines = []
    if diff.get("joined"):
        ids = ", ".join(str(i) for i in diff["joined"])
        lines.append(f"  uploaded after the rerun began, evaluated into it too: {ids}")
    if diff.get("missing"):
        ids = ", ".join(str(i) for i in diff["missing"])
        lines.append(f"  not in result set {diff['after']} (lbd promote queues them first): {ids}")
    return lines


def describe_diff(diff: dict[str, Any]) -> str:
    head = f"diff of result set {diff['after']} against {diff['before']}"
    if not diff["ranks"] and not diff["submissions"]:
        first = f"{head}: no rank or score changed" + (
            f" ({diff['pending']} evaluations still pending)" if diff.get("pending") else ""
        )
        return "\n".join([first, *_membership(diff)])
    lines = [f"{head}:"]
    for r in diff["ranks"]:
        lines.append(
            f"  team {r['team']}: rank {r['rank_before']} -> {r['rank_after']}, "
            f"score {r['score_before']!r} -> {r['score_after']!r}"
        )
    for s in diff["submissions"]:
        lines.append(
            f"  submission {s['submission_id']} ({s['team']}): "
            f"{s['verdict_before']} {s['score_before']!r} -> {s['verdict_after']} {s['score_after']!r}"
        )
    if diff.get("pending"):
        lines.append(f"  ({diff['pending']} evaluations still pending)")
    lines.extend(_membership(diff))
    return "\n".join(lines)


@click.command(epilog=EXIT_CODES_HELP)
@click.option("--track", required=True, help="chem or robo")
@click.option("--phase", required=True, help="e.g. final")
@click.option(
    "--submission",
    "submissions",
    type=int,
    multiple=True,
    help="rerun only this submission (repeatable); default: every submission of the phase",
)
@click.option("--name", default=None, help="name of the new result set")
@click.option("--note", default="", help="why (kept with the result set and in the audit log)")
@click.option("--no-wait", is_flag=True, help="create the rerun and return at once")
@click.option(
    "--interval", type=float, default=2.0, show_default=True, help="seconds between polls"
)
@click.option("--timeout", type=float, default=None, help="give up waiting after this many seconds")
@client_options
@api_command
def rerun(
    track: str,
    phase: str,
    submissions: tuple[int, ...],
    name: str | None,
    note: str,
    no_wait: bool,
    interval: float,
    timeout: float | None,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Rerun a phase into a new result set, follow it, and print the diff (organizers)."""
    with make_api(url, token, competition) as api:
        found = api.phase(track, phase)
        body = {"submissions": list(submissions) or None, "name": name, "note": note}
        rs: dict[str, Any] = api.post(f"/api/v1/phases/{found['id']}/reruns", json=body)
        if not as_json:
            click.echo(f"result set {rs['id']} ({rs['name']}) created", err=True)
        diff = None
        if not no_wait:
            rs = follow_result_set(api, int(rs["id"]), interval, timeout)
            diff = api.get(f"/api/v1/result-sets/{rs['id']}/diff")
        if as_json:
            emit_json({"result_set": rs, "diff": diff})
            return
        done, total = _finished(rs)
        click.echo(f"result set {rs['id']} ({rs['name']}): {done}/{total} evaluations finished")
        if diff is not None:
            click.echo(describe_diff(diff))
            click.echo(f"promote it with: lbd promote {rs['id']}")


@click.command(epilog=EXIT_CODES_HELP)
@click.option("--track", required=True, help="chem or robo")
@click.option("--phase", required=True, help="e.g. final")
@click.option("--withdraw", is_flag=True, help="hide the phase's scores from participants again")
@client_options
@api_command
def publish(
    track: str,
    phase: str,
    withdraw: bool,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Publish a phase's official results to participants (organizers)."""
    verb = "withdrawn" if withdraw else "published"
    with make_api(url, token, competition) as api:
        found = api.phase(track, phase)
        rs = api.post(
            f"/api/v1/phases/{found['id']}/publish",
            params={"published": "false" if withdraw else "true"},
        )
        emit(
            rs, as_json, lambda rs: f"{track}/{phase}: result set {rs['id']} ({rs['name']}) {verb}"
        )


@click.command(epilog=EXIT_CODES_HELP)
@click.argument("result_set_id", type=int)
@client_options
@api_command
def promote(
    result_set_id: int,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Make a finished result set its phase's official one (organizers): the leaderboard shows it."""
    with make_api(url, token, competition) as api:
        rs = api.post(f"/api/v1/result-sets/{result_set_id}/promote")
        emit(
            rs,
            as_json,
            lambda rs: (
                f"result set {rs['id']} ({rs['name']}) is now official"
                + (" and published (the phase was)" if rs.get("published") else "")
            ),
        )
