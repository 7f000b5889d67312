"""``lbd leaderboard``: a phase's leaderboard from the API (public; hidden phases show no rows)."""

from __future__ import annotations

from typing import Any

import click

from server.cli.api_client import EXIT_CODES_HELP, api_command, client_options, emit, make_api


def describe_board(board: dict[str, Any], limit: int | None) -> str:
    title = (
        f"{board['competition']} {board['track']}/{board['phase']}  "
        f"(result set {board['result_set_id']}, counting {board['counting_rule']})"
    )
    lines = [title]
    if board["hidden"]:
        lines.append("scores are hidden until the organizers publish this phase")
        return "\n".join(lines)
    rows = board["rows"][:limit] if limit else board["rows"]
    table = [("rank", "team", "score", "submissions", "counted submission")]
    for r in rows:
        score = "-" if r["score"] is None else repr(r["score"])
        table.append(
            (str(r["rank"]), r["team"], score, str(r["submission_count"]),
             f"{r['submission_id']} at {r['submitted_at']}")
        )  # fmt: skip
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    for row in table:
        lines.append("  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)).rstrip())
    if not board["rows"]:
        lines.append("(no scored submission yet)")
    elif limit and len(board["rows"]) > limit:
        lines.append(f"... {len(board['rows']) - limit} more (--limit)")
    if board.get("active"):
        lines.append(f"{board['active']} evaluations still queued or running")
    return "\n".join(lines)


@click.command(epilog=EXIT_CODES_HELP)
@click.option("--track", required=True, help="chem or robo")
@click.option("--phase", required=True, help="e.g. validation or final")
@click.option("--limit", type=int, default=None, help="show only the first N rows")
@click.option(
    "--result-set", type=int, default=None, help="organizers: another result set of the phase"
)
@client_options
@api_command
def leaderboard(
    track: str,
    phase: str,
    limit: int | None,
    result_set: int | None,
    url: str | None,
    token: str | None,
    competition: str | None,
    as_json: bool,
) -> None:
    """Show a phase's leaderboard: rank, team, score (full precision), submission count."""
    with make_api(url, token, competition) as api:
        found = api.phase(track, phase)
        params = {"result_set": result_set} if result_set is not None else None
        board = api.get(f"/api/v1/phases/{found['id']}/leaderboard", params=params)
        emit(board, as_json, lambda board: describe_board(board, limit))
