"""Test- and bench-only code stays out of the production packages.

Two static checks over the source of ``simulators``, ``sandbox``, ``leaderboard``, ``server`` and
``migrations``: no production module imports ``tests`` or ``bench``; and every production module
is used by production, i.e. imported by another production module, named by one in a string
(the CLI's lazy commands ``"server.cli.admin:admin"``, uvicorn's ``"server.api_process:..."``),
named by its file (scripts copied into a container), or an Alembic revision. A module that only
tests or benches import belongs under ``tests/support/`` or ``bench/``.
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PRODUCTION = ("simulators", "sandbox", "leaderboard", "server", "migrations")
OUTSIDE = ("tests", "bench")


@dataclass
class Source:
    module: str
    path: Path
    imports: set[str] = field(default_factory=set)
    strings: set[str] = field(default_factory=set)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(source: Source, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = source.module.split(".")
    if source.path.name != "__init__.py":
        package.pop()
    base = package[: len(package) - node.level + 1]
    return ".".join([*base, node.module] if node.module else base)


def _read(path: Path) -> Source:
    return _parse(Source(_module_name(path), path), path.read_text(encoding="utf-8"))


def _parse(source: Source, text: str) -> Source:
    for node in ast.walk(ast.parse(text, str(source.path))):
        if isinstance(node, ast.Import):
            source.imports.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(source, node)
            source.imports.add(module)
            # ``from package import module`` imports the submodule
            source.imports.update(f"{module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            source.strings.add(node.value)
    return source


def production_sources() -> Iterator[Source]:
    for package in PRODUCTION:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield _read(path)


def _named_in(module: str, path: Path, strings: Collection[str]) -> bool:
    return any(
        s == module or s.startswith(f"{module}:") or s.endswith(f"/{path.name}") or s == path.name
        for s in strings
    )


def entry_points() -> set[str]:
    """The console scripts of ``pyproject.toml`` (``module:function``)."""
    with (ROOT / "pyproject.toml").open("rb") as fh:
        return set(tomllib.load(fh)["project"]["scripts"].values())


def unused_modules(sources: list[Source], entry: Collection[str] = ()) -> list[str]:
    """Modules (not packages) that no production module imports or names, and that are not
    ``entry`` points."""
    unused = []
    for source in sources:
        if source.path.name == "__init__.py" or source.module.startswith("migrations."):
            continue
        others = [s for s in sources if s is not source]
        imported = any(
            imp == source.module or imp.startswith(f"{source.module}.")
            for other in others
            for imp in other.imports
        )
        named = _named_in(source.module, source.path, entry) or any(
            _named_in(source.module, source.path, other.strings) for other in others
        )
        if not (imported or named):
            unused.append(source.module)
    return unused


def test_no_production_module_imports_tests_or_bench() -> None:
    offenders = sorted(
        f"{source.module} imports {imp}"
        for source in production_sources()
        for imp in source.imports
        if imp.split(".")[0] in OUTSIDE
    )
    assert offenders == []


def test_every_production_module_is_used_by_production() -> None:
    assert unused_modules(list(production_sources()), entry_points()) == []


def test_the_check_finds_a_module_only_tests_use(tmp_path: Path) -> None:
    """The check itself: a module nobody in production imports is reported, one that another
    imports, names lazily or by file is not."""

    def source(module: str, text: str) -> Source:
        return _parse(Source(module, ROOT / Path(*module.split(".")).with_suffix(".py")), text)

    sources = [
        source("server.cli.main", 'COMMANDS = {"admin": "server.cli.admin:admin"}\n'),
        source("server.cli.admin", "from server.db import engine\n"),
        source("server.db.engine", "X = 1\n"),
        source("server.wrapper", 'SCRIPT = "run/lbd_wrap.py"\n'),
        source("server.lbd_wrap", "print()\n"),
        source("server.db.scratch", "Y = 2\n"),
    ]
    assert unused_modules(sources) == ["server.cli.main", "server.wrapper", "server.db.scratch"]
    assert unused_modules(sources, {"server.cli.main:main"}) == [
        "server.wrapper",
        "server.db.scratch",
    ]
