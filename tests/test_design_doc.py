"""docs/DESIGN.md describes the code as built: every file it names exists, and every
``path.py: Name`` it cites defines that name (issue 15: the design names only modules that exist)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / "docs" / "DESIGN.md"
TOP = (
    "server",
    "sandbox",
    "simulators",
    "leaderboard",
    "tests",
    "bench",
    "docs",
    "scripts",
    "deploy",
    "migrations",
    "bundles",
    "requirements",
    ".ci",
)
# `path` or `path: Name` (a name defined in that module), in backticks
CITATION = re.compile(r"`((?:\.ci|[a-z_]+)/[\w./-]*)(?::\s*([A-Za-z_]\w*))?`")


def citations(text: str) -> list[tuple[str, str | None]]:
    return [
        (path.rstrip("/"), name or None)
        for path, name in CITATION.findall(text)
        if path.split("/")[0] in TOP
    ]


def defines(source: str, name: str) -> bool:
    return (
        re.search(rf"^\s*(?:class|def|async def)\s+{name}\b|^\s*{name}\s*[:=]", source, re.M)
        is not None
    )


def test_design_names_only_files_that_exist() -> None:
    found = citations(DESIGN.read_text(encoding="utf-8"))
    assert len(found) > 30, "the design should cite the modules it describes"
    missing = [path for path, _ in found if not (ROOT / path).exists()]
    assert missing == [], f"docs/DESIGN.md names files that do not exist: {missing}"


def test_each_cited_name_is_defined_in_its_module() -> None:
    wrong = [
        f"{path}: {name}"
        for path, name in citations(DESIGN.read_text(encoding="utf-8"))
        if name is not None
        and path.endswith(".py")
        and not defines((ROOT / path).read_text(encoding="utf-8"), name)
    ]
    assert wrong == [], f"docs/DESIGN.md cites names its modules do not define: {wrong}"


def test_the_check_sees_a_missing_module_and_a_missing_name() -> None:
    text = "see `server/no_such_module.py` and `sandbox/scratch.py: NoSuchThing`"
    found = citations(text)
    assert found == [("server/no_such_module.py", None), ("sandbox/scratch.py", "NoSuchThing")]
    assert not (ROOT / found[0][0]).exists()
    assert not defines((ROOT / found[1][0]).read_text(encoding="utf-8"), "NoSuchThing")
