"""docs/operations.md names only commands, options and endpoints that exist.

An operator copies these commands during a competition; a renamed option or route must fail here,
not on the day. Every ``lbd ...`` command of the guide (code blocks and inline code) is resolved
against the real click command tree, and every HTTP call (``curl`` lines, ``GET /path`` mentions)
against the routes of the FastAPI routers the app mounts.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator

import click
from deploy_support import REPO

GUIDE = REPO / "docs/operations.md"
PLACEHOLDER = "[^/]+"


def _code_blocks(text: str) -> Iterator[str]:
    """Shell commands of the fenced blocks, continuation lines joined."""
    for block in re.findall(r"```(?:sh|bash|shell)?\n(.*?)```", text, re.S):
        yield from block.replace("\\\n", " ").splitlines()


def _inline_code(text: str) -> Iterator[str]:
    outside = re.sub(r"```.*?```", "", text, flags=re.S)
    yield from re.findall(r"`([^`\n]+)`", outside)


def _lbd_invocations(line: str) -> Iterator[list[str]]:
    """The arguments after ``lbd`` in each simple command of a shell line."""
    for segment in re.split(r"&&|\|\||[;|]", line):
        try:
            tokens = shlex.split(segment, comments=True)
        except ValueError:
            continue
        for i, token in enumerate(tokens):
            # (`pg_dump -U lbd -d lbd`: there it is an option's value, the role and database)
            after_option = i > 0 and tokens[i - 1].startswith("-")
            if (token == "lbd" or token.endswith("/bin/lbd")) and not after_option:
                yield tokens[i + 1 :]
                break


def lbd_problems(args: list[str], *, complete: bool) -> list[str]:
    """What is wrong with ``lbd ARGS`` (unknown subcommands or options); ``complete``: a whole
    command line, so it must end at a command, not a group."""
    from server.cli.main import cli

    command: click.Command = cli
    path, i = ["lbd"], 0
    ctx = click.Context(cli)
    while isinstance(command, click.Group) and i < len(args) and not args[i].startswith("-"):
        sub = command.get_command(ctx, args[i])
        if sub is None:
            return [f"`{' '.join(path)}` has no subcommand {args[i]!r}"]
        command, path, i = sub, [*path, args[i]], i + 1
    if complete and isinstance(command, click.Group):
        return [f"`{' '.join(path)}` is a group: which of its commands?"]
    names = {"--help", "-h"} | {o for p in command.params for o in (*p.opts, *p.secondary_opts)}
    return [
        f"`{' '.join(path)}` has no option {arg.split('=')[0]}"
        for arg in args[i:]
        if arg.startswith("-") and arg.split("=")[0] not in names and not arg.startswith("-[")
    ]


def test_lbd_commands_of_the_guide_exist_with_their_options() -> None:
    text = GUIDE.read_text()
    invocations = [
        (args, True) for line in _code_blocks(text) for args in _lbd_invocations(line)
    ] + [
        # inline synopses like `lbd images build [app|postgres|redis] [--force]`
        (re.sub(r"[\[\]]", " ", code).split()[1:], False)
        for code in _inline_code(text)
        if code.startswith("lbd ")
    ]
    assert len(invocations) >= 10, "the guide's lbd commands were not found"
    problems = [p for args, complete in invocations for p in lbd_problems(args, complete=complete)]
    assert problems == []


def test_the_checker_finds_wrong_commands_and_options() -> None:
    assert lbd_problems(["images", "build", "--force", "--json"], complete=True) == []
    assert lbd_problems(["rerun", "--track", "robo", "--phase", "final"], complete=True) == []
    assert lbd_problems(["images", "push"], complete=True) == [
        "`lbd images` has no subcommand 'push'"
    ]
    assert lbd_problems(["publish", "--final"], complete=True) == [
        "`lbd publish` has no option --final"
    ]
    assert lbd_problems(["images"], complete=True) == [
        "`lbd images` is a group: which of its commands?"
    ]
    assert lbd_problems(["images"], complete=False) == []


def _routes() -> set[tuple[str, str]]:
    """(method, path template) of every route the app mounts (server/app.py's routers)."""
    import server.web.routes
    from server.api.routes import (
        accounts,
        competitions,
        leaderboards,
        organizer,
        submissions,
        system,
    )

    routers = (system, accounts, competitions, submissions, leaderboards, organizer)
    out = set()
    for router in (*(m.router for m in routers), server.web.routes.router):
        for route in router.routes:
            for method in getattr(route, "methods", None) or ():
                out.add((method, route.path))
    return out


def _http_calls(text: str) -> Iterator[tuple[str, str]]:
    """(method, path) of the guide's curl lines and `METHOD /path` mentions."""
    for line in _code_blocks(text):
        for segment in re.split(r"&&|;", line):
            tokens = shlex.split(segment, comments=True)
            if "curl" not in tokens:
                continue
            method = tokens[tokens.index("-X") + 1] if "-X" in tokens else "GET"
            for token in tokens:
                match = re.match(r"(?:https?://[^/\s]+|\$API)(/\S*)", token)
                if match:
                    prefix = "/api/v1" if token.startswith("$API") else ""
                    yield method, prefix + match.group(1)
    for code in _inline_code(text):
        match = re.fullmatch(r"(GET|POST|PUT|PATCH|DELETE) (/\S+)", code)
        if match:
            yield match.group(1), match.group(2)


def unknown_routes(calls: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The (method, path) calls no mounted route answers (placeholders match any segment)."""
    routes = [
        (method, re.compile(re.sub(r"\{[^}]+\}", PLACEHOLDER, path) + "$"))
        for method, path in _routes()
    ]
    return [
        (method, path)
        for method, path in calls
        if not any(m == method and pattern.match(path.split("?")[0]) for m, pattern in routes)
    ]


def test_http_calls_of_the_guide_name_real_routes() -> None:
    calls = sorted(set(_http_calls(GUIDE.read_text())))
    assert len(calls) >= 10, "the guide's HTTP calls were not found"
    assert unknown_routes(calls) == []


def test_the_route_check_finds_wrong_methods_and_paths() -> None:
    good = ("POST", "/api/v1/result-sets/NEW_ID/promote")
    assert unknown_routes([good]) == []
    wrong = [("GET", good[1]), ("POST", "/api/v1/result-sets/NEW_ID/publish"), ("GET", "/health")]
    assert unknown_routes(wrong) == wrong
