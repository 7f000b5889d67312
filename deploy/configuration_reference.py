"""Generate docs/configuration.md: every setting of the service and every compose variable.

The service's settings are the pydantic-settings model ``server.settings.Settings`` (environment
variables with the prefix ``LBD_``); the stack's own variables are the ``${NAME}`` interpolations
in docker-compose.yml. Both are read from the source, so the reference cannot drift from the
code: tests/deploy/test_configuration_reference.py fails when the committed file is stale.

    .venv/bin/python deploy/configuration_reference.py --write     # regenerate
"""

from __future__ import annotations

import argparse
import enum
import inspect
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
OUTPUT = ROOT / "docs" / "configuration.md"
COMPOSE = ROOT / "docker-compose.yml"
#: the compose file and its overrides, whose ``${NAME}`` interpolations are documented
COMPOSE_FILES = (COMPOSE, *sorted((ROOT / "deploy").glob("compose.*.yml")))
ENV_EXAMPLE = ROOT / "deploy" / "env.example"
_INTERPOLATION = re.compile(r"\$\{(?P<name>[A-Z][A-Z0-9_]*)(?:(?P<op>:?[-?])(?P<arg>[^}]*))?\}")
_FIELD_LINE = re.compile(r"^    (?P<name>[a-z_][a-z0-9_]*)\s*:")
_GROUP_LINE = re.compile(r"^    # (?P<group>.+)$")


def _type_name(annotation: Any) -> str:
    """A reader's name for a field type: ``embedded | celery``, ``int``, ``path or unset``."""
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return " \\| ".join(str(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        inner = " \\| ".join(_type_name(a) for a in args)
        return f"{inner} (optional)" if len(args) < len(typing.get_args(annotation)) else inner
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return " \\| ".join(str(m.value) for m in annotation)
    if isinstance(annotation, type):
        return {"Path": "path", "str": "string", "int": "integer", "float": "number"}.get(
            annotation.__name__, annotation.__name__
        )
    return str(annotation)


def _default(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    return f"`{value}`"


def _constraints(field: Any) -> str:
    out = []
    for item in field.metadata:
        for attr, symbol in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            bound = getattr(item, attr, None)
            if bound is not None:
                out.append(f"{symbol} {bound}")
    return f" ({', '.join(out)})" if out else ""


def _groups(settings_cls: type) -> dict[str, str]:
    """Field name -> the ``# group`` comment above it in the class source."""
    groups: dict[str, str] = {}
    current = "general"
    for line in inspect.getsource(settings_cls).splitlines():
        if match := _GROUP_LINE.match(line):
            current = match["group"].strip()
        elif match := _FIELD_LINE.match(line):
            groups[match["name"]] = current
    return groups


def settings_table(settings_cls: Any) -> list[str]:
    prefix = settings_cls.model_config.get("env_prefix", "")
    groups = _groups(settings_cls)
    lines: list[str] = []
    last_group = None
    for name, field in settings_cls.model_fields.items():
        group = groups.get(name, "general")
        if group != last_group:
            lines += ["", f"### {group[:1].upper()}{group[1:]}", ""]
            lines += ["| Variable | Type | Default | Meaning |", "|---|---|---|---|"]
            last_group = group
        meaning = (field.description or "").replace("|", "\\|").replace("\n", " ")
        lines.append(
            f"| `{(prefix + name).upper()}` | {_type_name(field.annotation)}"
            f"{_constraints(field)} | {_default(field.default)} | {meaning} |"
        )
    return lines


def compose_variables(text: str) -> dict[str, tuple[str, str]]:
    """Variable -> (kind, argument): ``required`` with its message, or ``default`` with its value."""
    found: dict[str, tuple[str, str]] = {}
    for line in text.splitlines():
        if line.lstrip().startswith("#"):
            continue
        for match in _INTERPOLATION.finditer(line):
            op = match["op"] or ""
            kind = "required" if "?" in op else "default" if "-" in op else "plain"
            previous = found.get(match["name"])
            if previous is None or (previous[0] == "plain" and kind != "plain"):
                found[match["name"]] = (kind, match["arg"] or "")
    return found


def env_example_notes(text: str) -> dict[str, str]:
    """Variable -> the comment block above it in deploy/env.example (the operator's template)."""
    notes: dict[str, str] = {}
    comment: list[str] = []
    for raw in text.splitlines():
        line = raw.strip()
        assignment = re.match(r"^#?([A-Z][A-Z0-9_]*)=", line)
        if assignment:
            notes[assignment[1]] = " ".join(comment)
            comment = []
        elif line.startswith("#"):
            comment.append(line.lstrip("#").strip())
        else:
            comment = []
    return notes


def compose_table(files: dict[str, str], notes: dict[str, str]) -> list[str]:
    """One row per variable of the compose files (name -> text), with the files using it."""
    found: dict[str, tuple[str, str]] = {}
    used_in: dict[str, list[str]] = {}
    for file, text in files.items():
        for name, (kind, arg) in compose_variables(text).items():
            if name not in found or (found[name][0] == "plain" and kind != "plain"):
                found[name] = (kind, arg)
            used_in.setdefault(name, []).append(f"`{file}`")
    lines = ["| Variable | Default | Used in | Notes |", "|---|---|---|---|"]
    for name, (kind, arg) in sorted(found.items()):
        note = notes.get(name, "").replace("|", "\\|")
        where = ", ".join(used_in[name])
        if kind == "required":
            lines.append(f"| `{name}` | **required**, no default | {where} | {arg}. {note} |")
        elif kind == "default":
            lines.append(f"| `{name}` | `{arg}` | {where} | {note} |")
        else:
            lines.append(f"| `{name}` | unset | {where} | {note} |")
    return lines


def render() -> str:
    sys.path.insert(0, str(ROOT))
    from server.settings import Settings

    lines = [
        "# Configuration reference",
        "",
        "<!-- Generated by deploy/configuration_reference.py from server/settings.py and the",
        "     compose files; do not edit. Regenerate: .venv/bin/python"
        " deploy/configuration_reference.py --write -->",
        "",
        "## Service settings",
        "",
        "Every process of the service (`lbd serve`, `lbd worker`, `lbd admin`) reads these",
        "environment variables once, at start. Booleans accept `true`/`false`/`1`/`0`. In the",
        "compose stack they are set in `docker-compose.yml` (`x-app-env`); the database and Redis",
        "URLs there are built from the passwords below.",
        *settings_table(Settings),
        "",
        "## Compose stack variables",
        "",
        "Read by `docker compose` from the environment or from `.env` beside `docker-compose.yml`",
        "(template: `deploy/env.example`) for `docker-compose.yml` and its overrides in `deploy/`.",
        "A required variable that is unset or empty stops `docker compose` with the message shown.",
        "",
        *compose_table(
            {str(f.relative_to(ROOT)): f.read_text() for f in COMPOSE_FILES},
            env_example_notes(ENV_EXAMPLE.read_text()),
        ),
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {OUTPUT.relative_to(ROOT)}")
    args = parser.parse_args(argv)
    text = render()
    if args.write:
        OUTPUT.write_text(text)
        print(OUTPUT)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
