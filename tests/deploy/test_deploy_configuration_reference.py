"""docs/configuration.md is generated from the settings model and the compose file, and current."""

from __future__ import annotations

import importlib.util
from types import ModuleType

from deploy_support import REPO

from server.settings import Settings


def _generator() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "configuration_reference", REPO / "deploy/configuration_reference.py"
    )
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_committed_reference_is_current() -> None:
    committed = (REPO / "docs/configuration.md").read_text()
    assert committed == _generator().render(), (
        "docs/configuration.md is stale: .venv/bin/python deploy/configuration_reference.py --write"
    )


def test_every_setting_is_documented_with_its_variable() -> None:
    text = _generator().render()
    for name in Settings.model_fields:
        assert f"| `LBD_{name.upper()}` |" in text, name


def test_compose_interpolations_are_classified() -> None:
    found = _generator().compose_variables(
        "a: ${A:?say A}\nb: ${B:-x}\n# c: ${C:?ignored in comments}\nd: ${D}\ne: ${B}\n"
    )
    assert found == {"A": ("required", "say A"), "B": ("default", "x"), "D": ("plain", "")}


def test_env_example_comments_become_notes() -> None:
    notes = _generator().env_example_notes("# first\n# line\nA=\n\n# other\n#B=1\nC=2\n")
    assert notes == {"A": "first line", "B": "other", "C": ""}


def test_operations_guide_explains_every_verdict() -> None:
    from sandbox.verdicts import Verdict

    guide = (REPO / "docs/operations.md").read_text()
    table = guide[guide.index("## Verdicts") :]
    table = table[: table.index("\n## ", 1)]
    rows = {
        line.split("|")[1].strip().strip("`")
        for line in table.splitlines()
        if line.startswith("| `")
    }
    assert rows == {v.value for v in Verdict}


def test_operations_guide_names_only_files_that_exist() -> None:
    import re

    guide = (REPO / "docs/operations.md").read_text()
    paths = set(re.findall(r"`((?:deploy|scripts|docs|tests)/[\w./-]+?)(?:::\w+)?`", guide))
    assert paths
    missing = sorted(p for p in paths if not (REPO / p).exists())
    assert missing == []
